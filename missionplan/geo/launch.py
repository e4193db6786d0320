"""Launch and landing points: read, given to the vehicles, snapped to the cells they start and end in.

``--launch`` and ``--land`` take placemarks (KML), GPX waypoints, GeoJSON points, QGC rally points
or typed ``LAT,LON``, each option several times. With as many points as vehicles each vehicle gets
its own; otherwise the points are dealt out in turn (one point: every vehicle launches there).
A vehicle's start cell is the nearest flyable cell to its point with room to move away (at least
:data:`MIN_FREE_NEIGHBOURS` free neighbours), kept :data:`SPACING_CELLS` cells (Chebyshev) from
the other vehicles' start cells when there is room, so vehicles sharing one point start at
distinct cells around it (the contract's no-shared-cell rule); the same for end cells. A point in
a blocked cell or outside the area gets a warning saying where its vehicle starts instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missionplan.core.errors import InputError
from missionplan.geo.area import AreaGrid
from missionplan.geo.sources import read_features
from missionplan.world.geodesy import geodesic_distance_m

SPACING_CELLS = 2
MIN_FREE_NEIGHBOURS = 3
SWAPPED_DISTANCE_M = 200_000.0
"""A launch or landing point this far from the area is taken for swapped coordinates."""


@dataclass(frozen=True)
class Point:
    """A launch or landing point: WGS84 degrees and a label for messages."""

    lat: float
    lon: float
    label: str


def read_points(specs: list[str], option: str, grid: AreaGrid) -> list[Point]:
    """The points of every spec, in order; refuses a spec with no point and a point far from the area."""
    out = []
    for spec in specs:
        pts = [f for f in read_features(spec) if f.geometry.geom_type == "Point" and f.radius_m is None]
        if not pts:
            raise InputError(spec.partition("#")[0], option, "holds no point (a placemark, waypoint or LAT,LON)")
        for f in pts:
            p = Point(float(f.geometry.y), float(f.geometry.x), f"{f.path}: {f.label}" if f.path else f.label)
            c = grid.polygon_ll.centroid
            d = float(geodesic_distance_m(p.lat, p.lon, c.y, c.x))
            if d > SWAPPED_DISTANCE_M:
                raise InputError(f.path, f.label if f.path else option,
                                 f"{option} point ({p.lat:g}, {p.lon:g}) lies {d / 1000:,.0f} km from the search "
                                 "area: are latitude and longitude swapped in it or in the area?")
            out.append(p)
    return out


def deal(points: list[Point], vehicles: int) -> list[Point]:
    """One point per vehicle: its own when there are as many, else in turn."""
    return [points[k % len(points)] for k in range(vehicles)]


def _room(free: np.ndarray) -> np.ndarray:
    """Number of free 8-neighbours of every cell."""
    pad = np.pad(free, 1)
    lx, ly = free.shape
    return sum(pad[1 + dx:1 + dx + lx, 1 + dy:1 + dy + ly].astype(int)
               for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy)


def snap_cells(points: list[Point], grid: AreaGrid, blocked: np.ndarray, what: str
               ) -> tuple[list[tuple[int, int]], list[str]]:
    """A distinct flyable cell per point (module doc) and the warnings of points that had to move."""
    free = ~blocked & grid.mask
    if not free.any():
        raise InputError(None, "--area", "no flyable cell in the area (every cell is blocked)")
    ok = free & (_room(free) >= MIN_FREE_NEIGHBOURS)
    ok = ok if ok.any() else free
    cand = np.argwhere(ok)
    centres = (cand + 0.5) * grid.cell_size_m
    cells: list[tuple[int, int]] = []
    moved: dict[tuple[str, str], list[tuple[int, tuple[int, int], float]]] = {}
    for k, p in enumerate(points):
        x, y = grid.frame.to_local(p.lat, p.lon)
        d = np.hypot(centres[:, 0] - float(x), centres[:, 1] - float(y))
        chosen = None
        for spacing in (SPACING_CELLS, 1):
            far = np.ones(len(cand), dtype=bool)
            for c in cells:
                far &= np.max(np.abs(cand - np.asarray(c)), axis=1) >= spacing
            if far.any():
                chosen = int(np.flatnonzero(far)[np.argmin(d[far])])
                break
        if chosen is None:
            raise InputError(None, f"--{what}", f"no free cell left for vehicle {k + 1}")
        cell = (int(cand[chosen, 0]), int(cand[chosen, 1]))
        cells.append(cell)
        why = _where(float(x), float(y), grid, blocked)
        if why:
            moved.setdefault((p.label, why), []).append((k + 1, cell, float(d[chosen])))
    return cells, [_moved_note(what, label, why, got) for (label, why), got in moved.items()]


def _where(x: float, y: float, grid: AreaGrid, blocked: np.ndarray) -> str | None:
    """Why a point is not its vehicle's cell: it lies in a blocked cell or outside the area (None: neither)."""
    lx, ly = grid.cells
    ix, iy = int(math.floor(x / grid.cell_size_m)), int(math.floor(y / grid.cell_size_m))
    if not (0 <= ix < lx and 0 <= iy < ly) or not grid.mask[ix, iy]:
        return "outside"
    return "blocked" if blocked[ix, iy] else None


def _moved_note(what: str, label: str, why: str, got: list[tuple[int, tuple[int, int], float]]) -> str:
    ids = ", ".join(str(v) for v, _, _ in got)
    cells = ", ".join(str(list(c)) for _, c, _ in got)
    lo, hi = min(d for _, _, d in got), max(d for _, _, d in got)
    dist = f"{lo:.0f} m" if hi - lo < 1 else f"{lo:.0f}-{hi:.0f} m"
    verb = "start" if what == "launch" else "end"
    who = f"vehicle{'s' if len(got) > 1 else ''} {ids}"
    if why == "blocked":
        return (f"{what} point {label} lies in a blocked cell (tall building or no-fly zone): {who} {verb} at "
                f"cell{'s' if len(got) > 1 else ''} {cells}, {dist} away")
    return (f"{what} point {label} lies outside the search area: {who} fl{'y' if len(got) > 1 else 'ies'} {dist} "
            f"between it and cell{'s' if len(got) > 1 else ''} {cells} (the exported fence takes in a corridor)")
