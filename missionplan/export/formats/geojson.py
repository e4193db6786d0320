"""One GeoJSON FeatureCollection of a mission set for GIS tools (issue 4, Build 5; RFC 7946).

Coordinates are [lon, lat] (RFC 7946 axis order), 7 decimals. Features carry
``properties.kind``:

- ``area``: the grid rectangle; ``search-area``: the ``[area] boundary``'s
  rings; ``nofly``: the ``[[nofly]]`` zones (``blocks`` at the flight
  altitude); ``building``: every footprint (``tall`` true for no-fly zones,
  X^R); ``fence``: inclusion/exclusion zones (circles as 64-gons with
  ``radius_m``, ``sources``: what each fences);
- ``search-path``: a vehicle's planned cells (LineString of cell centres);
  ``mission-route``: its positional mission items in order (``seqs`` and the
  predicted ``timeline_s`` of each vertex); ``rally``: rally points;
- ``subregion``: the planner's subregions, when the plan carries
  ``extra["subregions"]`` as a list of objects with ``cells`` ([[ix, iy], ...]),
  or ``mean_m``, ``semi_axes_m`` and ``angle_deg`` (the planner's 3-sigma
  ellipse, Eq. 24), or ``mean_m`` and ``cov_m2``; ``vehicle_ids`` from
  ``extra["allocation"]["routes"]`` (indices into the subregion list).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from missionplan.core.fileio import atomic_write_json
from missionplan.core.plan import Plan
from missionplan.core.scenario import Scenario
from missionplan.export.fence import FenceZone
from missionplan.world.geodesy import LocalFrame
from missionplan.export.mission import VehicleMission
from missionplan.export.formats._frames import GLOBAL_FRAMES

CIRCLE_SEGMENTS = 64


def _ring(frame: LocalFrame, pts_m: np.ndarray) -> list[list[float]]:
    pts = np.asarray(pts_m, dtype=float).reshape(-1, 2)
    lat, lon = frame.to_geodetic(pts[:, 0], pts[:, 1])
    ring = np.column_stack([np.round(lon, 7), np.round(lat, 7)]).tolist()
    return ring + ring[:1]


def _line(frame: LocalFrame, pts_m: np.ndarray) -> list[list[float]]:
    pts = np.asarray(pts_m, dtype=float).reshape(-1, 2)
    lat, lon = frame.to_geodetic(pts[:, 0], pts[:, 1])
    return np.column_stack([np.round(lon, 7), np.round(lat, 7)]).tolist()


def _feature(geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": props}


def _circle(center: tuple[float, float], radius: float) -> np.ndarray:
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_SEGMENTS, endpoint=False)
    return np.column_stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)])


def _ellipse(mean: np.ndarray, semi: np.ndarray, angle_deg: float) -> np.ndarray:
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_SEGMENTS, endpoint=False)
    t = math.radians(angle_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return mean + (np.column_stack([semi[0] * np.cos(a), semi[1] * np.sin(a)]) @ rot.T)


def _subregions(plan: Plan, scenario: Scenario, frame: LocalFrame) -> list[dict[str, Any]]:
    """Subregion features from ``plan.extra['subregions']``; entries it cannot draw are skipped."""
    subs = plan.extra.get("subregions") if isinstance(plan.extra, dict) else None
    out: list[dict[str, Any]] = []
    if not isinstance(subs, list):
        return out
    routes = (plan.extra.get("allocation") or {}).get("routes") if isinstance(plan.extra.get("allocation"), dict) \
        else None
    owner: dict[int, list[int]] = {}
    if isinstance(routes, list):
        for vp, route in zip(plan.vehicles, routes):
            for k in route if isinstance(route, list) else []:
                owner.setdefault(int(k), []).append(int(vp.id))
    cs = scenario.area.cell_size_m
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float) * cs
    for i, s in enumerate(subs):
        if not isinstance(s, dict):
            continue
        props = {k: v for k, v in s.items() if isinstance(v, (int, float, str, bool)) and
                 not (isinstance(v, float) and not math.isfinite(v))}
        props.update(kind="subregion", index=i, vehicle_ids=owner.get(i, []))
        try:
            cells = s.get("cells")
            if isinstance(cells, list) and cells:
                c = np.asarray(cells, dtype=float).reshape(-1, 2)
                geom = {"type": "MultiPolygon", "coordinates": [[_ring(frame, x * cs + sq)] for x in c]}
            elif "mean_m" in s and "semi_axes_m" in s:  # missionplan.planning.stages.decompose: the 3-sigma ellipse (Eq. 24)
                pts = _ellipse(np.asarray(s["mean_m"], float).reshape(2), np.asarray(s["semi_axes_m"], float).reshape(2),
                               float(s.get("angle_deg", 0.0)))
                geom = {"type": "Polygon", "coordinates": [_ring(frame, pts)]}
            elif "mean_m" in s and "cov_m2" in s:  # a GMM component: its 3-sigma ellipse
                w, v = np.linalg.eigh(np.asarray(s["cov_m2"], dtype=float).reshape(2, 2))
                ang = math.degrees(math.atan2(v[1, 1], v[0, 1]))
                pts = _ellipse(np.asarray(s["mean_m"], float).reshape(2),
                               3.0 * np.sqrt(np.maximum(w[::-1], 0.0)), ang)
                geom = {"type": "Polygon", "coordinates": [_ring(frame, pts)]}
            else:
                continue
        except (TypeError, ValueError):
            continue
        out.append(_feature(geom, **props))
    return out


def mission_set_geojson(plan: Plan, scenario: Scenario, missions: list[VehicleMission], zones: list[FenceZone],
                        frame: LocalFrame | None = None) -> dict[str, Any]:
    """The FeatureCollection of paths, zones and subregions (module doc)."""
    frame = frame or LocalFrame(scenario.area.origin)
    w, h = scenario.area.extent_m
    feats = [_feature({"type": "Polygon", "coordinates": [_ring(frame, [[0, 0], [w, 0], [w, h], [0, h]])]},
                      kind="area", name=scenario.name, cells=list(scenario.area.cells),
                      cell_size_m=scenario.area.cell_size_m)]
    for ring in scenario.area.boundary or ():
        feats.append(_feature({"type": "Polygon", "coordinates": [[list(v) for v in ring] + [list(ring[0])]]},
                              kind="search-area", name=scenario.name))
    for j, z in enumerate(scenario.nofly):
        feats.append(_feature({"type": "Polygon", "coordinates": [_ring(frame, z.polygon_m(CIRCLE_SEGMENTS))]},
                              kind="nofly", index=j, name=z.name, floor_m=z.floor_m, ceiling_m=z.ceiling_m,
                              blocks=z.blocks(scenario.flight.altitude_m)))
    for i, b in enumerate(scenario.buildings):
        feats.append(_feature({"type": "Polygon", "coordinates": [_ring(frame, b.polygon_m(CIRCLE_SEGMENTS))]},
                              kind="building", index=i, shape=b.shape, height_m=b.height_m, tall=scenario.tall(b)))
    for z in zones:
        pts = z.vertices_m if z.kind == "polygon" else _circle(z.center_m, z.radius_m)
        props = {"kind": "fence", "inclusion": z.inclusion, "shape": z.kind, "margin_m": round(z.margin_m, 3)}
        if z.building is not None:
            props["building"] = z.building
        if z.sources:
            props["sources"] = list(z.sources)
        if z.kind == "circle":
            props["radius_m"] = round(z.radius_m, 3)
        feats.append(_feature({"type": "Polygon", "coordinates": [_ring(frame, pts)]}, **props))
    for vp in plan.vehicles:
        centres = scenario.area.cell_centre_m(vp.cells)
        feats.append(_feature({"type": "LineString", "coordinates": _line(frame, centres)}, kind="search-path",
                              vehicle_id=vp.id, steps=int(vp.steps)))
    for vm in missions:
        seqs = [s for s, it in enumerate(vm.mission) if it.frame in GLOBAL_FRAMES and (it.x or it.y)]
        route = [[round(vm.mission[s].y / 1e7, 7), round(vm.mission[s].x / 1e7, 7)] for s in seqs]
        times = [None if s >= len(vm.timeline_s) or vm.timeline_s[s] is None else round(vm.timeline_s[s], 3)
                 for s in seqs]
        feats.append(_feature({"type": "LineString", "coordinates": route}, kind="mission-route",
                              vehicle_id=vm.vehicle_id, items=len(vm.mission), seqs=seqs, timeline_s=times))
        for r in vm.rally:
            feats.append(_feature({"type": "Point", "coordinates": [round(r.y / 1e7, 7), round(r.x / 1e7, 7)]},
                                  kind="rally", vehicle_id=vm.vehicle_id, alt_m=r.z))
    feats.extend(_subregions(plan, scenario, frame))
    return {"type": "FeatureCollection", "features": feats}


def write_geojson(doc: dict[str, Any], path: str | Path) -> Path:
    """Write a GeoJSON document atomically."""
    return atomic_write_json(path, doc, indent=None)
