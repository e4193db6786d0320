"""Vectorised geometry for the extensions of real searches: polygon buildings, no-fly zones, the area.

A real search imports thousands of polygon footprints; testing every cell (or every sample point
of every line of sight) against every polygon one by one would take minutes. Here one shapely 2
``STRtree`` of the footprints answers all the points of a query at once (``query(points,
predicate="intersects")``: the boundary counts as inside, as for the contract's other shapes),
after a cheap filter that keeps only the points in cells some footprint's bounding box touches.
The answers are those of :meth:`missionplan.core.shapes.Building.contains` and
:meth:`~missionplan.core.shapes.Building.segment_hits`, point for point.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from missionplan.core.scenario import Area, Building
from missionplan.world.geodesy import LocalFrame


class PolygonFootprints:
    """The polygon buildings of a scenario, indexed once: occupancy, occlusion and segment tests.

    ``PolygonFootprints(buildings, cell_size_m, cells)`` keeps ``heights_`` (m) and ``tree_`` (an
    STRtree of the footprints, in the order given) and ``near_`` (Lx, Ly): cells whose square meets
    some footprint's bounding box (only points in those cells can be inside a footprint).
    """

    def __init__(self, buildings: list[Building], cell_size_m: float, cells: tuple[int, int]):
        self.buildings = list(buildings)
        self.cell_size_m = float(cell_size_m)
        self.cells = tuple(cells)
        self.heights_ = np.array([b.height_m for b in self.buildings], dtype=float)
        self.tree_ = shapely.STRtree([b.geometry for b in self.buildings])
        self.near_ = self._near(range(len(self.buildings)))

    def _near(self, which) -> np.ndarray:
        lx, ly = self.cells
        cs = self.cell_size_m
        near = np.zeros((lx, ly), dtype=bool)
        for i in which:
            x0, y0, x1, y1 = self.buildings[i].bounds_m
            ax, bx = max(0, int(math.floor(x0 / cs))), min(lx, int(math.floor(x1 / cs)) + 1)
            ay, by = max(0, int(math.floor(y0 / cs))), min(ly, int(math.floor(y1 / cs)) + 1)
            if ax < bx and ay < by:
                near[ax:bx, ay:by] = True
        return near

    def _candidates(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Indices (into the flattened x, y) of the points lying in a ``near_`` cell."""
        lx, ly = self.cells
        cs = self.cell_size_m
        ix = np.floor(x / cs).astype(np.int64)
        iy = np.floor(y / cs).astype(np.int64)
        inside = (ix >= 0) & (ix < lx) & (iy >= 0) & (iy < ly)
        keep = np.zeros(x.shape, dtype=bool)
        keep[inside] = self.near_[ix[inside], iy[inside]]
        return np.flatnonzero(keep)

    def hits(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point index, building index) of every point (flattened x, y) inside a footprint."""
        x = np.asarray(x, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        cand = self._candidates(x, y)
        if cand.size == 0 or not self.buildings:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        pi, bi = self.tree_.query(shapely.points(x[cand], y[cand]), predicate="intersects")
        return cand[pi], bi

    def occupancy(self, cx: np.ndarray, cy: np.ndarray, altitude_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(tall, low): cells whose centre lies in a footprint at least ``altitude_m`` high, or a lower one."""
        pi, bi = self.hits(cx, cy)
        tall = np.zeros(cx.size, dtype=bool)
        low = np.zeros(cx.size, dtype=bool)
        is_tall = self.heights_[bi] >= altitude_m
        tall[pi[is_tall]] = True
        low[pi[~is_tall]] = True
        return tall.reshape(cx.shape), low.reshape(cx.shape)

    def occluded(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Whether each point (x, y at height z, any shape) lies inside a footprint taller than z."""
        pi, bi = self.hits(x, y)
        out = np.zeros(np.size(x), dtype=bool)
        below = np.asarray(z, dtype=float).ravel()[pi] < self.heights_[bi]
        out[pi[below]] = True
        return out.reshape(np.shape(x))

    def segments_hit(self, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray,
                     which: np.ndarray) -> np.ndarray:
        """Whether each straight segment (arrays of one shape) meets one of the footprints ``which`` (indices)."""
        shape = np.shape(x0)
        out = np.zeros(int(np.prod(shape)), dtype=bool)
        if len(which) == 0 or out.size == 0:
            return out.reshape(shape)
        coords = np.stack([np.stack([np.ravel(x0), np.ravel(y0)], -1), np.stack([np.ravel(x1), np.ravel(y1)], -1)], -2)
        tree = shapely.STRtree([self.buildings[i].geometry for i in which])
        li, _ = tree.query(shapely.linestrings(coords), predicate="intersects")
        out[li] = True
        return out.reshape(shape)


def area_polygon_m(area: Area, frame: LocalFrame | None = None):
    """The ``[area] boundary`` as a shapely (Multi)Polygon in the grid's local metres (None without one).

    Vertices are projected exactly; edges stay straight in the local frame (over a few kilometres
    they differ from the geodesic by well under a centimetre).
    """
    if area.boundary is None:
        return None
    frame = frame or LocalFrame(area.origin)
    polys = []
    for ring in area.boundary:
        lon, lat = np.asarray(ring, dtype=float).T
        x, y = frame.to_local(lat, lon)
        polys.append(shapely.Polygon(np.column_stack([x, y])))
    geom = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
    shapely.prepare(geom)
    return geom
