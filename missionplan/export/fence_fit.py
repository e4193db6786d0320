"""Make a fence fit the autopilot's fence storage, growing zones and never shrinking them.

Thousands of buildings must not become thousands of fence items: ArduPilot keeps the whole fence
in a few hundred bytes (:data:`sitl.mavlink.ardupilot_profile.FENCE_STORAGE_BYTES`, 560 on an
ArduCopter with 16 KB of storage: 4 + 1 bytes of framing, 2 + 8 n per polygon of n vertices, 13
per circle; at most 255 vertices a polygon). :func:`fit_fence` makes a set of zones fit:

1. an inclusion polygon with too many vertices is simplified outwards (a mitred buffer by t,
   then Douglas-Peucker by less than t, checked to cover the original);
2. exclusion zones closer than d to each other are merged (a morphological closing of their union
   by d/2: the gaps between them filled, holes too, their outline not moved) and simplified
   outwards by d/4, for d = 1, 2, 5, ... :data:`MERGE_STEPS_M`, until the fence fits. A merged zone must stay :data:`~missionplan.export.fence.CLEARANCE_SLACK_M`
   clear of every flown path (``keepout``); where it would not, its members stay as they were;
3. if the fence still does not fit, the smallest exclusion zones are left out: the plan avoids
   them (the grid's no-fly cells), but the autopilot does not know them.

Every zone of the result covers the zones it replaces (shapely ``covers``), and each step is said
in one warning.
"""

from __future__ import annotations

import numpy as np
import shapely

from missionplan.export.fence import FenceZone
from sitl.mavlink.ardupilot_profile import FENCE_MAX_POLYGON_VERTICES, fence_max_items, fence_storage_bytes

MERGE_STEPS_M = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0)
"""Merge distances tried in turn (metres)."""
SIMPLIFY_SHARE = 0.9
"""Douglas-Peucker tolerance as a share of the outward buffer, so the simplified outline still covers."""


def storage_of(zones: list[FenceZone]) -> tuple[int, int]:
    """(bytes, items) the zones take in ArduPilot's fence storage."""
    polys = [len(z.vertices_m) for z in zones if z.kind == "polygon"]
    circles = sum(1 for z in zones if z.kind == "circle")
    return fence_storage_bytes(polys, circles), sum(polys) + circles


def fits(zones: list[FenceZone], storage_bytes: int) -> bool:
    """Whether the zones fit ``storage_bytes`` of fence storage (bytes, items, vertices per polygon)."""
    size, items = storage_of(zones)
    return (size <= storage_bytes and items <= fence_max_items(storage_bytes)
            and all(len(z.vertices_m) <= FENCE_MAX_POLYGON_VERTICES for z in zones if z.kind == "polygon"))


def grow_simplify(poly, tolerance_m: float):
    """A polygon covering ``poly`` with fewer vertices: buffered out by ``tolerance_m``, holes filled, simplified."""
    if tolerance_m <= 0:
        return shapely.Polygon(poly.exterior)
    grown = poly.buffer(tolerance_m, join_style="mitre", mitre_limit=2.0)
    grown = shapely.Polygon(max(getattr(grown, "geoms", [grown]), key=lambda g: g.area).exterior)
    out = grown.simplify(SIMPLIFY_SHARE * tolerance_m, preserve_topology=True)
    if out.geom_type != "Polygon" or not out.covers(poly):
        out = grown if grown.covers(poly) else poly.convex_hull
    return shapely.orient_polygons(out)


def _polygon_zone(geom, inclusion: bool, sources: tuple[str, ...], margin_m: float = 0.0) -> FenceZone:
    return FenceZone("polygon", inclusion, vertices_m=shapely.get_coordinates(geom.exterior)[:-1], margin_m=margin_m,
                     sources=sources)


def _fit_inclusion(zone: FenceZone, storage_bytes: int) -> tuple[FenceZone, list[str]]:
    """The inclusion polygon, simplified outwards until it takes at most half of the storage."""
    cap = min(FENCE_MAX_POLYGON_VERTICES, (storage_bytes // 2 - 7) // 8)
    n = len(zone.vertices_m)
    if n <= cap:
        return zone, []
    poly = zone.geometry()
    tol = 0.5
    while True:
        out = grow_simplify(poly, tol)
        if len(out.exterior.coords) - 1 <= cap:
            break
        tol *= 2.0
    fitted = _polygon_zone(out, True, zone.sources, zone.margin_m)
    return fitted, [f"fence: the inclusion polygon's {n} vertices do not fit the autopilot's fence storage: "
                    f"simplified to {len(fitted.vertices_m)} vertices, up to {tol:g} m outside the area's boundary"]


def _merge_step(zones: list[FenceZone], d: float, keepout) -> list[FenceZone]:
    """Zones closer than ``d`` merged (a morphological closing: the gaps filled, the outline not moved) and
    simplified outwards by ``d`` / 4, wherever the result keeps clear of ``keepout``."""
    geoms = [z.geometry() for z in zones]
    grown = [g.buffer(d / 2.0, join_style="mitre", mitre_limit=2.0) for g in geoms]
    tree = shapely.STRtree(grown)
    out: list[FenceZone] = []
    for part in getattr(shapely.union_all(grown), "geoms", [shapely.union_all(grown)]):
        idx = sorted(int(i) for i in tree.query(part, predicate="intersects"))
        members = [zones[i] for i in idx]
        if len(members) == 1 and members[0].kind == "circle":
            out.append(members[0])
            continue
        cover = shapely.union_all([geoms[i] for i in idx])
        closed = part.buffer(-d / 2.0, join_style="mitre", mitre_limit=2.0) if len(members) > 1 else cover
        closed = shapely.Polygon(max(getattr(closed, "geoms", [closed]), key=lambda g: g.area).exterior)
        merged = None
        for candidate in (grow_simplify(closed, d / 4.0), closed):
            if candidate.covers(cover) and (keepout is None or not candidate.intersects(keepout)):
                merged = candidate
                break
        if merged is None or (len(members) == 1 and len(merged.exterior.coords) - 1 >= len(members[0].vertices_m)):
            out.extend(members)
        else:
            out.append(_polygon_zone(merged, False, tuple(s for z in members for s in z.sources)))
    return out


def fit_fence(zones: list[FenceZone], storage_bytes: int, keepout=None) -> tuple[list[FenceZone], list[str]]:
    """Zones that fit ``storage_bytes`` (module doc): ``zones[0]`` the inclusion polygon, the rest exclusions.

    ``keepout`` (shapely, local metres): where no merged zone may reach (the paths grown by the slack).
    """
    if fits(zones, storage_bytes):
        return zones, []
    before_bytes, _ = storage_of(zones)
    inclusion, warnings = _fit_inclusion(zones[0], storage_bytes)
    exclusions = list(zones[1:])
    n0 = len(exclusions)
    reached = 0.0
    for d in MERGE_STEPS_M:
        if fits([inclusion] + exclusions, storage_bytes) or not exclusions:
            break
        exclusions = _merge_step(exclusions, d, keepout)
        reached = d
    if n0 and len(exclusions) != n0 or reached:
        merged = [z for z in exclusions if len(z.sources) > 1]
        names = "; ".join("+".join(z.sources[:6]) + ("+..." if len(z.sources) > 6 else "") for z in merged[:4])
        warnings.append(f"fence: {n0} exclusion zones ({before_bytes} bytes with the inclusion polygon) do not fit "
                        f"the autopilot's {storage_bytes}-byte fence storage: merged into {len(exclusions)} zones, "
                        f"filling gaps under {reached:g} m and growing outlines by up to {reached / 4:g} m, never "
                        "shrinking them" + (f": {names}{'; ...' if len(merged) > 4 else ''}" if merged else ""))
    dropped = []
    if not fits([inclusion] + exclusions, storage_bytes):
        order = list(np.argsort([z.geometry().area for z in exclusions]))
        while order and not fits([inclusion] + [exclusions[i] for i in sorted(order)], storage_bytes):
            dropped.extend(exclusions[order.pop(0)].sources)
        exclusions = [exclusions[i] for i in sorted(order)]
    if dropped:
        warnings.append(f"fence: still too large: no exclusion fence for the {len(dropped)} smallest zones "
                        f"({', '.join(dropped[:8])}{', ...' if len(dropped) > 8 else ''}); the plan avoids them, "
                        "the autopilot does not know them")
    return [inclusion] + exclusions, warnings
