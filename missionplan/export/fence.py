"""Geofence and rally points (issue 4, Build 4).

- one inclusion polygon: the grid rectangle grown by ``margin_m``;
- one exclusion zone per tall building (X^R, height >= H): a circle for a
  cylinder, a polygon for a cuboid, grown by a safety margin. The margin is
  cut down to what the flown path leaves free (less a slack), so the fence
  never trips on the planned path; a building the path passes closer than the
  slack gets no zone and a warning instead (the plan's no-fly rule is on cell
  centres, spec: Scenario, so a diagonal may clip a footprint corner);
- rally points: each vehicle's end cell at the search altitude.

Items are MAV_CMD_NAV_FENCE_* (mission_type FENCE) and MAV_CMD_NAV_RALLY_POINT
(mission_type RALLY); fence items use MAV_FRAME_GLOBAL, rally points
MAV_FRAME_GLOBAL_RELATIVE_ALT, autocontinue 0, as QGroundControl and MAVSDK send them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missionplan.core.scenario import Building, Scenario
from missionplan.world.geodesy import LocalFrame
from sitl.mavlink.protocol import CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_RALLY_POINT, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY, MissionItem

CLEARANCE_SLACK_M = 2.0
"""Room kept between the flown path and an exclusion zone (cross-track error of a real flight)."""

SAMPLE_SPACING_M = 0.5
"""Spacing of the points a path is sampled at when measuring its clearance from buildings."""


@dataclass(frozen=True)
class FenceZone:
    """One fence zone in local metres: a polygon (``vertices_m`` (n, 2), CCW) or a circle."""

    kind: str  # "polygon" | "circle"
    inclusion: bool
    vertices_m: np.ndarray | None = None
    center_m: tuple[float, float] | None = None
    radius_m: float | None = None
    building: int | None = None
    margin_m: float = 0.0


def footprint_distance(b: Building, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points to a building footprint: > 0 outside, <= 0 inside."""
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


def _grown_polygon(b: Building, margin: float) -> np.ndarray:
    if b.shape == "cuboid":
        grown = Building(b.shape, b.center_m, b.height_m, size_m=(b.size_m[0] + 2 * margin, b.size_m[1] + 2 * margin),
                         yaw_deg=b.yaw_deg)
        return grown.polygon_m()
    raise ValueError("only cuboids become polygons")


def fence_zones(scenario: Scenario, paths_m: list[np.ndarray], margin_m: float, building_margin_m: float,
                describe=None) -> tuple[list[FenceZone], list[str]]:
    """The inclusion polygon and the tall-building exclusion zones, plus warnings (module doc).

    ``describe(path_index, segment_index) -> str`` names where a path comes
    closest to a building in the warnings (default: "path i, segment k").
    """
    w, h = scenario.area.extent_m
    m = float(margin_m)
    zones = [FenceZone("polygon", True, vertices_m=np.array([[-m, -m], [w + m, -m], [w + m, h + m], [-m, h + m]]),
                       margin_m=m)]
    warnings: list[str] = []
    describe = describe or (lambda j, k: f"path {j}, segment {k}")
    sampled = [sample_polyline(p, return_segment=True) for p in paths_m]
    pts = np.vstack([q for q, _ in sampled]) if sampled else np.zeros((0, 2))
    which = np.concatenate([np.full(len(q), j) for j, (q, _) in enumerate(sampled)]) if sampled else np.zeros(0, int)
    segs = np.concatenate([k for _, k in sampled]) if sampled else np.zeros(0, int)
    for i, b in enumerate(scenario.buildings):
        if not scenario.tall(b):
            continue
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
                warnings.append(f"UNSAFE: {where} flies {-clearance:.1f} m into tall building[{i}] "
                                f"(height {b.height_m:g} m, cell centres outside it{more}); no exclusion zone for it")
            else:
                warnings.append(f"{where} passes {clearance:.1f} m from tall building[{i}] (closer than "
                                f"{CLEARANCE_SLACK_M:g} m): no exclusion zone for it")
            continue
        if margin < building_margin_m:
            warnings.append(f"exclusion margin of building[{i}] cut to {margin:.1f} m "
                            f"(the path passes {clearance:.1f} m from it)")
        if b.shape == "cylinder":
            zones.append(FenceZone("circle", False, center_m=tuple(b.center_m), radius_m=b.radius_m + margin,
                                   building=i, margin_m=margin))
        else:
            zones.append(FenceZone("polygon", False, vertices_m=_grown_polygon(b, margin), building=i,
                                   margin_m=margin))
    return zones, warnings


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
