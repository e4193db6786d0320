"""Geofence and rally points (issue 4, Build 4; issue 16: real areas).

- one inclusion polygon: the grid rectangle grown by the fence margin (default 50 m), or, for a
  scenario with an ``[area] boundary``, the area's own polygon (grown by the margin, default 0),
  joined by a corridor (:data:`CORRIDOR_HALF_WIDTH_M` each side) to every launch or landing point
  outside it, and its parts joined to one polygon (ArduPilot intersects several inclusion fences);
- one exclusion zone per tall building (X^R, height >= H) and per blocking ``[[nofly]]`` zone: a
  circle for a cylinder or a circular zone, a polygon otherwise, grown by a safety margin. The
  margin is cut down to what the flown path leaves free (less a slack), so the fence never trips
  on the planned path; a zone the path passes closer than the slack gets no fence and a warning
  instead (the plan's no-fly rule is on cell centres, spec: Scenario, so a diagonal may clip a
  footprint corner);
- when the zones do not fit the autopilot's fence storage, :mod:`.fence_fit` merges and
  simplifies exclusion zones (growing them, never shrinking) until they do, and says what it did;
- rally points: each vehicle's end cell at the search altitude.

Items are MAV_CMD_NAV_FENCE_* (mission_type FENCE) and MAV_CMD_NAV_RALLY_POINT
(mission_type RALLY); fence items use MAV_FRAME_GLOBAL, rally points
MAV_FRAME_GLOBAL_RELATIVE_ALT, autocontinue 0, as QGroundControl and MAVSDK send them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from missionplan.core.scenario import Building, Scenario
from missionplan.core.shapes import NoFlyZone
from missionplan.world.geodesy import LocalFrame
from missionplan.world.geometry import area_polygon_m
from sitl.mavlink.protocol import CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_RALLY_POINT, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY, MissionItem

CLEARANCE_SLACK_M = 2.0
"""Room kept between the flown path and an exclusion zone (cross-track error of a real flight)."""

SAMPLE_SPACING_M = 0.5
"""Spacing of the points a path is sampled at when measuring its clearance from buildings."""

CORRIDOR_HALF_WIDTH_M = 25.0
"""Half width of the inclusion fence's corridor to a launch or landing point outside the area."""

BOX_FENCE_MARGIN_M = 50.0
"""Default inclusion margin around the grid's box (a scenario without an area boundary)."""


@dataclass(frozen=True)
class FenceZone:
    """One fence zone in local metres: a polygon (``vertices_m`` (n, 2), CCW) or a circle.

    ``building`` is the index of the tall building it fences (None otherwise), ``sources`` names
    what it fences (``building[3]``, ``nofly[0]``, several after a merge).
    """

    kind: str  # "polygon" | "circle"
    inclusion: bool
    vertices_m: np.ndarray | None = None
    center_m: tuple[float, float] | None = None
    radius_m: float | None = None
    building: int | None = None
    margin_m: float = 0.0
    sources: tuple[str, ...] = ()

    def geometry(self):
        """The zone as a shapely geometry (a circle as a 64-gon through its rim)."""
        if self.kind == "circle":
            return shapely.Point(self.center_m).buffer(self.radius_m, quad_segs=16)
        return shapely.Polygon(self.vertices_m)


def footprint_distance(b: Building | NoFlyZone, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points to a footprint: > 0 outside, <= 0 inside."""
    if isinstance(b, NoFlyZone):
        b = b.footprint
    if b.shape == "polygon":
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        d = shapely.distance(b.geometry.exterior, shapely.points(x, y))
        return np.where(shapely.intersects_xy(b.geometry, x, y), -d, d)
    dx = np.asarray(x, dtype=float) - b.center_m[0]
    dy = np.asarray(y, dtype=float) - b.center_m[1]
    if b.shape == "cylinder":
        return np.hypot(dx, dy) - b.radius_m
    yaw = math.radians(b.yaw_deg)
    u = np.abs(dx * math.cos(yaw) + dy * math.sin(yaw)) - b.size_m[0] / 2
    v = np.abs(-dx * math.sin(yaw) + dy * math.cos(yaw)) - b.size_m[1] / 2
    outside = np.hypot(np.maximum(u, 0.0), np.maximum(v, 0.0))
    inside = np.minimum(np.maximum(u, v), 0.0)
    return outside + inside


def sample_polyline(points_m: np.ndarray, spacing_m: float = SAMPLE_SPACING_M,
                    return_segment: bool = False):
    """Points along a polyline (n, 2) at most ``spacing_m`` apart, vertices included.

    With ``return_segment`` also the index of the segment each point lies on
    (the last vertex counts to the last segment).
    """
    p = np.asarray(points_m, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return (p, np.zeros(len(p), dtype=np.int64)) if return_segment else p
    seg = np.diff(p, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing_m).astype(int), 1)
    owner = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    pts = np.vstack([p[owner] + seg[owner] * frac[:, None], p[-1:]])
    if return_segment:
        return pts, np.concatenate([owner, [len(seg) - 1]])
    return pts


def _grown_polygon(b: Building | NoFlyZone, margin: float) -> np.ndarray:
    """A polygon footprint grown by ``margin`` (cuboids exactly; polygons by a mitred buffer), CCW."""
    fp = b.footprint if isinstance(b, NoFlyZone) else b
    if fp.shape == "cuboid":
        grown = Building(fp.shape, fp.center_m, fp.height_m, size_m=(fp.size_m[0] + 2 * margin, fp.size_m[1] + 2 * margin),
                         yaw_deg=fp.yaw_deg)
        return grown.polygon_m()
    if fp.shape == "polygon":
        g = fp.geometry if margin <= 0 else fp.geometry.buffer(margin, join_style="mitre", mitre_limit=2.0)
        g = shapely.orient_polygons(shapely.Polygon(g.exterior))
        return shapely.get_coordinates(g.exterior)[:-1]
    raise ValueError("only cuboids and polygons become polygons")


def default_fence_margin_m(scenario: Scenario) -> float:
    """The inclusion margin when none is asked for: 0 on an area boundary, else :data:`BOX_FENCE_MARGIN_M`."""
    return 0.0 if scenario.area.boundary is not None else BOX_FENCE_MARGIN_M


def inclusion_zone(scenario: Scenario, paths_m: list[np.ndarray], margin_m: float, frame: LocalFrame) -> FenceZone:
    """The inclusion polygon (module doc): the grid's box, or the area joined to the points outside it."""
    m = float(margin_m)
    area = area_polygon_m(scenario.area, frame)
    if area is None:
        w, h = scenario.area.extent_m
        return FenceZone("polygon", True, vertices_m=np.array([[-m, -m], [w + m, -m], [w + m, h + m], [-m, h + m]]),
                         margin_m=m)
    geom = area if m <= 0 else area.buffer(m, join_style="mitre", mitre_limit=2.0)
    legs: dict[tuple[float, float], list] = {}  # the transits from a launch point and to a landing point, by point
    for p in paths_m:
        for point, leg in ((p[0], p[:2]), (p[-1], p[-2:])):
            if len(leg) == 2 and not geom.covers(shapely.LineString(leg)):
                legs.setdefault((round(float(point[0]), 1), round(float(point[1]), 1)), []).append(leg)
    corridors = [shapely.union_all([shapely.LineString(leg).buffer(CORRIDOR_HALF_WIDTH_M, cap_style="square",
                                                                   join_style="mitre") for leg in group]).convex_hull
                 for group in legs.values()]
    geom = shapely.union_all([geom] + corridors)
    parts = sorted(getattr(geom, "geoms", [geom]), key=lambda g: -g.area)
    joined = parts[0]
    for other in parts[1:]:  # ArduPilot intersects several inclusion fences: join them into one
        link = shapely.shortest_line(joined, other)
        joined = shapely.union_all([joined, other, link.buffer(CORRIDOR_HALF_WIDTH_M, cap_style="square")])
    poly = shapely.orient_polygons(shapely.Polygon(joined.exterior))
    return FenceZone("polygon", True, vertices_m=shapely.get_coordinates(poly.exterior)[:-1], margin_m=m,
                     sources=("area",))


def fence_zones(scenario: Scenario, paths_m: list[np.ndarray], margin_m: float | None, building_margin_m: float,
                describe=None, frame: LocalFrame | None = None) -> tuple[list[FenceZone], list[str]]:
    """The inclusion polygon and the exclusion zones of tall buildings and no-fly zones, plus warnings.

    ``describe(path_index, segment_index) -> str`` names where a path comes
    closest to a building in the warnings (default: "path i, segment k").
    """
    frame = frame or LocalFrame(scenario.area.origin)
    margin = default_fence_margin_m(scenario) if margin_m is None else float(margin_m)
    zones = [inclusion_zone(scenario, paths_m, margin, frame)]
    warnings: list[str] = []
    describe = describe or (lambda j, k: f"path {j}, segment {k}")
    sampled = [sample_polyline(p, return_segment=True) for p in paths_m]
    pts = np.vstack([q for q, _ in sampled]) if sampled else np.zeros((0, 2))
    which = np.concatenate([np.full(len(q), j) for j, (q, _) in enumerate(sampled)]) if sampled else np.zeros(0, int)
    segs = np.concatenate([k for _, k in sampled]) if sampled else np.zeros(0, int)
    if scenario.area.boundary is not None and len(pts):
        d = shapely.distance(shapely.Polygon(zones[0].vertices_m).exterior, shapely.points(pts))
        at = int(np.argmin(d))
        if d[at] < CLEARANCE_SLACK_M:
            warnings.append(f"{describe(int(which[at]), int(segs[at]))} passes {d[at]:.1f} m from the inclusion fence "
                            f"(the area's boundary); --fence-margin M keeps more room")
    obstacles = [(f"building[{i}]", i, b) for i, b in enumerate(scenario.buildings) if scenario.tall(b)]
    obstacles += [(f"nofly[{j}]", None, z) for j, z in enumerate(scenario.nofly) if z in scenario.blocking_nofly()]
    for name, index, b in obstacles:
        zone, note = _exclusion(name, index, b, pts, which, segs, building_margin_m, describe,
                                b.height_m if isinstance(b, Building) else None)
        warnings.extend(note)
        if zone is not None:
            zones.append(zone)
    return zones, warnings


def _exclusion(name: str, index: int | None, b, pts: np.ndarray, which: np.ndarray, segs: np.ndarray,
               building_margin_m: float, describe, height: float | None) -> tuple[FenceZone | None, list[str]]:
    """One obstacle's exclusion zone, its margin cut to the path's clearance, or None and a warning."""
    what = f"tall {name} (height {height:g} m" if height is not None else f"no-fly zone {name} ("
    dist = footprint_distance(b, pts[:, 0], pts[:, 1]) if len(pts) else np.full(1, math.inf)
    at = int(np.argmin(dist))
    clearance = float(dist[at])
    margin = min(float(building_margin_m), clearance - CLEARANCE_SLACK_M)
    if margin < 0:
        where = describe(int(which[at]), int(segs[at]))
        if clearance < 0:
            inside = dist < 0
            n = len(set(zip(which[inside].tolist(), segs[inside].tolist())))
            more = f"; {n} segments in all enter it" if n > 1 else ""
            return None, [f"UNSAFE: {where} flies {-clearance:.1f} m into {what}"
                          f"{', ' if height is not None else ''}cell centres outside it{more}); no exclusion zone for it"]
        label = name if height is None else f"tall {name}"
        return None, [f"{where} passes {clearance:.1f} m from {label} (closer than {CLEARANCE_SLACK_M:g} m): no "
                      "exclusion zone for it"]
    notes = []
    if margin < building_margin_m:
        notes.append(f"exclusion margin of {name} cut to {margin:.1f} m "
                     f"(the path passes {clearance:.1f} m from it)")
    fp = b.footprint if isinstance(b, NoFlyZone) else b
    if fp.shape == "cylinder":
        return FenceZone("circle", False, center_m=tuple(fp.center_m), radius_m=fp.radius_m + margin, building=index,
                         margin_m=margin, sources=(name,)), notes
    return FenceZone("polygon", False, vertices_m=_grown_polygon(b, margin), building=index, margin_m=margin,
                     sources=(name,)), notes


def fence_items(zones: list[FenceZone], frame: LocalFrame) -> tuple[MissionItem, ...]:
    """MAV_CMD_NAV_FENCE_* items (mission_type FENCE): polygons first (vertices carry their count), then circles.

    Polygons before circles is the order QGroundControl's .plan keeps them in,
    so the items survive a .plan round trip unchanged.
    """
    items: list[MissionItem] = []
    for z in [z for z in zones if z.kind == "polygon"]:
        lat, lon = frame.to_int(z.vertices_m[:, 0], z.vertices_m[:, 1])
        cmd = CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if z.inclusion else CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        n = float(len(lat))
        items.extend(MissionItem(cmd, FRAME_GLOBAL, param1=n, x=int(a), y=int(o), autocontinue=0, mission_type=MISSION_TYPE_FENCE)
                     for a, o in zip(lat, lon))
    for z in [z for z in zones if z.kind == "circle"]:
        lat, lon = frame.to_int(z.center_m[0], z.center_m[1])
        cmd = CMD_NAV_FENCE_CIRCLE_INCLUSION if z.inclusion else CMD_NAV_FENCE_CIRCLE_EXCLUSION
        items.append(MissionItem(cmd, FRAME_GLOBAL, param1=round(float(z.radius_m), 3), x=int(lat), y=int(lon),
                                 autocontinue=0, mission_type=MISSION_TYPE_FENCE))
    return tuple(items)


def rally_items(points_m: np.ndarray, frame: LocalFrame, alt_m: float) -> tuple[MissionItem, ...]:
    """MAV_CMD_NAV_RALLY_POINT items (mission_type RALLY) at ``alt_m`` above home."""
    p = np.asarray(points_m, dtype=float).reshape(-1, 2)
    lat, lon = frame.to_int(p[:, 0], p[:, 1])
    return tuple(MissionItem(CMD_NAV_RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, x=int(a), y=int(o), z=float(alt_m),
                             autocontinue=0, mission_type=MISSION_TYPE_RALLY) for a, o in zip(lat, lon))
