"""Footprints in the grid's local metres: buildings (spec: ``[[buildings]]``) and no-fly zones (``[[nofly]]``).

A :class:`Building` is a cylinder, a cuboid or (extension for real searches) a polygon
footprint, with a height; a :class:`NoFlyZone` is a polygon or a circle of airspace with an
optional floor and ceiling. Both answer the same questions, with the boundary counting as
inside: whether points lie in the footprint (:meth:`contains`), whether straight segments meet
it (:meth:`segment_hits`, exact), its outline (:meth:`polygon_m`) and its bounding box
(:attr:`bounds_m`). Cylinders and cuboids keep their closed-form tests; polygons use shapely 2's
vectorised predicates (``intersects_xy``, ``intersects``) on a prepared geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

SHAPES = ("cylinder", "cuboid", "polygon")
NOFLY_SHAPES = ("polygon", "circle")


def _polygon_geometry(vertices_m) -> Any:
    geom = shapely.Polygon(np.asarray(vertices_m, dtype=float))
    shapely.prepare(geom)
    return geom


def _polygon_segment_hits(geom: Any, x0, y0, x1, y1) -> np.ndarray:
    a = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x0, y0, x1, y1)))
    coords = np.stack([np.stack([a[0], a[1]], axis=-1), np.stack([a[2], a[3]], axis=-1)], axis=-2)
    lines = shapely.linestrings(coords.reshape(-1, 2, 2))
    return shapely.intersects(geom, lines).reshape(a[0].shape)


@dataclass(frozen=True)
class Building:
    """A cylinder (``radius_m``), a cuboid (``size_m``, ``yaw_deg``) or a polygon (``vertices_m``) with a height.

    For a polygon, ``vertices_m`` is the open ring in local metres and ``center_m`` its centroid.
    """

    shape: str
    center_m: tuple[float, float]
    height_m: float
    radius_m: float | None = None
    size_m: tuple[float, float] | None = None
    yaw_deg: float = 0.0
    vertices_m: tuple[tuple[float, float], ...] | None = None
    geometry: Any = field(default=None, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.shape == "polygon":
            object.__setattr__(self, "geometry", _polygon_geometry(self.vertices_m))

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether points (metres, any shape) lie inside the footprint (boundary counts)."""
        if self.shape == "polygon":
            return shapely.intersects_xy(self.geometry, np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        dx = np.asarray(x, dtype=float) - self.center_m[0]
        dy = np.asarray(y, dtype=float) - self.center_m[1]
        if self.shape == "cylinder":
            return dx * dx + dy * dy <= self.radius_m * self.radius_m
        yaw = math.radians(self.yaw_deg)
        u = dx * math.cos(yaw) + dy * math.sin(yaw)
        v = -dx * math.sin(yaw) + dy * math.cos(yaw)
        return (np.abs(u) <= self.size_m[0] / 2) & (np.abs(v) <= self.size_m[1] / 2)

    def segment_hits(self, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
        """Whether the straight segments (x0, y0)-(x1, y1) (metres, broadcast) meet the footprint (exact)."""
        if self.shape == "polygon":
            return _polygon_segment_hits(self.geometry, x0, y0, x1, y1)
        ax = np.asarray(x0, dtype=float) - self.center_m[0]
        ay = np.asarray(y0, dtype=float) - self.center_m[1]
        dx = np.asarray(x1, dtype=float) - self.center_m[0] - ax
        dy = np.asarray(y1, dtype=float) - self.center_m[1] - ay
        if self.shape == "cylinder":
            # closest point of the segment to the centre
            len2 = dx * dx + dy * dy
            with np.errstate(invalid="ignore", divide="ignore"):
                s = np.clip(np.where(len2 > 0, -(ax * dx + ay * dy) / len2, 0.0), 0.0, 1.0)
            px, py = ax + s * dx, ay + s * dy
            return px * px + py * py <= self.radius_m * self.radius_m
        yaw = math.radians(self.yaw_deg)
        cos, sin = math.cos(yaw), math.sin(yaw)
        lo, hi = np.zeros(np.broadcast(ax, dx).shape), np.ones(np.broadcast(ax, dx).shape)
        hit = np.ones(lo.shape, dtype=bool)
        for p0, d, half in ((ax * cos + ay * sin, dx * cos + dy * sin, self.size_m[0] / 2),
                            (-ax * sin + ay * cos, -dx * sin + dy * cos, self.size_m[1] / 2)):
            # slab test (Liang-Barsky): parameters where the segment is inside |coord| <= half
            flat = np.abs(d) < 1e-12
            with np.errstate(invalid="ignore", divide="ignore"):
                t1 = np.where(flat, -np.inf, (-half - p0) / np.where(flat, 1.0, d))
                t2 = np.where(flat, np.inf, (half - p0) / np.where(flat, 1.0, d))
            hit &= ~(flat & (np.abs(p0) > half))
            lo = np.maximum(lo, np.minimum(t1, t2))
            hi = np.minimum(hi, np.maximum(t1, t2))
        return hit & (lo <= hi)

    def polygon_m(self, segments: int = 36) -> np.ndarray:
        """Footprint outline in metres, ``(n, 2)``, counter-clockwise, not closed."""
        cx, cy = self.center_m
        if self.shape == "polygon":
            return np.asarray(self.vertices_m, dtype=float)
        if self.shape == "cylinder":
            ang = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
            return np.column_stack([cx + self.radius_m * np.cos(ang), cy + self.radius_m * np.sin(ang)])
        hx, hy = self.size_m[0] / 2, self.size_m[1] / 2
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        yaw = math.radians(self.yaw_deg)
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        return local @ rot.T + np.array([cx, cy])

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the footprint in metres (a cylinder's or cuboid's enclosing circle's box)."""
        cx, cy = self.center_m
        if self.shape == "polygon":
            return tuple(float(v) for v in shapely.bounds(self.geometry))
        r = self.radius_m if self.shape == "cylinder" else 0.5 * math.hypot(*self.size_m)
        return cx - r, cy - r, cx + r, cy + r


@dataclass(frozen=True)
class NoFlyZone:
    """Airspace that is not a building (extension ``[[nofly]]``): a polygon (``vertices_m``) or a circle.

    ``floor_m`` and ``ceiling_m`` (None: unlimited) are heights above the ground; a zone blocks a
    flight at altitude H when ``floor_m <= H <= ceiling_m`` (a ceiling below H, or a floor above
    it, leaves the flight free). A zone blocks flight only: it does not hide the ground from a look.
    """

    shape: str
    vertices_m: tuple[tuple[float, float], ...] | None = None
    center_m: tuple[float, float] | None = None
    radius_m: float | None = None
    floor_m: float = 0.0
    ceiling_m: float | None = None
    name: str = ""
    footprint: Building = field(default=None, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.shape == "circle":
            fp = Building("cylinder", tuple(self.center_m), math.inf, radius_m=self.radius_m)
        else:
            centre = shapely.centroid(shapely.Polygon(self.vertices_m))
            fp = Building("polygon", (float(centre.x), float(centre.y)), math.inf, vertices_m=self.vertices_m)
        object.__setattr__(self, "footprint", fp)

    def blocks(self, altitude_m: float) -> bool:
        """Whether the zone is closed to a flight at ``altitude_m`` above the ground."""
        return self.floor_m <= altitude_m and (self.ceiling_m is None or altitude_m <= self.ceiling_m)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether points (metres) lie inside the zone's footprint (boundary counts)."""
        return self.footprint.contains(x, y)

    def segment_hits(self, x0, y0, x1, y1) -> np.ndarray:
        """Whether straight segments meet the zone's footprint (exact)."""
        return self.footprint.segment_hits(x0, y0, x1, y1)

    def polygon_m(self, segments: int = 36) -> np.ndarray:
        """Outline in metres, ``(n, 2)``, not closed."""
        return self.footprint.polygon_m(segments)

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        return self.footprint.bounds_m
