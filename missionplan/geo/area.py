"""The search area: polygons from the team's files, checked, and the grid that covers them.

:func:`area_polygon` unions the polygons of every ``--area`` input (GeoJSON, KML/KMZ, a QGC
``.plan``'s inclusion fence or Survey polygon, or a typed ``LAT,LON,RADIUS_M`` circle) into one
WGS84 (Multi)Polygon, refusing an empty or self-crossing one with the file and the feature named.
:class:`AreaGrid` is the contract's grid over it: the origin is the south-west corner of the
area's bounding box in the local azimuthal-equidistant frame of
:class:`~missionplan.world.geodesy.LocalFrame` (found by a few fixed-point steps, because the
frame is centred on the origin it defines), ``cells`` cover the box, and ``mask`` marks the
cells whose centre lies inside the area (the contract's ``[area] mask``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from missionplan.core.errors import InputError
from missionplan.core.scenario import Origin
from missionplan.geo.sources import Feature, read_features
from missionplan.world.geodesy import LocalFrame

CIRCLE_SEGMENTS = 64
"""Vertices of the polygon a typed or QGC circle becomes when it is a search area."""
MAX_CELLS = 4_000_000
"""The contract's largest grid (core.scenario)."""


def circle_polygon_ll(lat: float, lon: float, radius_m: float, segments: int = CIRCLE_SEGMENTS) -> Any:
    """A circle of ``radius_m`` around (lat, lon) as a WGS84 polygon (vertices on the circle)."""
    frame = LocalFrame(Origin(lat, lon, 0.0))
    ang = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    la, lo = frame.to_geodetic(radius_m * np.cos(ang), radius_m * np.sin(ang))
    return shapely.Polygon(np.column_stack([lo, la]))


def feature_polygons(f: Feature) -> list[Any]:
    """The polygons of a feature (circles made polygons), each checked: not empty, not self-crossing."""
    g = f.geometry
    if f.radius_m is not None and g.geom_type == "Point":
        return [circle_polygon_ll(g.y, g.x, f.radius_m)]
    parts = [p for p in getattr(g, "geoms", [g])]
    out = []
    for p in parts:
        if p.geom_type == "Polygon":
            out.append(p)
        elif p.geom_type == "MultiPolygon":
            out.extend(p.geoms)
    for p in out:
        if p.is_empty or p.area <= 0:
            raise f.fail("geometry", "the polygon is empty (no area)")
        if not p.is_valid:
            raise f.fail("geometry", f"the polygon is not simple ({shapely.is_valid_reason(p)}); redraw it "
                                     "without crossing edges")
    return out


def area_polygon(specs: list[str]) -> Any:
    """The union of the area inputs' polygons (WGS84 lon/lat)."""
    polys, used = [], []
    for spec in specs:
        features = read_features(spec)
        found = []
        for f in features:
            if f.inclusion is False:
                continue  # a QGC exclusion zone is not search area
            parts = feature_polygons(f)
            found.extend(parts)
            if parts:
                used.append(f)
        if not found:
            f0 = features[0]
            raise InputError(f0.path, None if f0.path else spec,
                             "holds no polygon for the area (a Polygon, a closed LineString, a QGC inclusion fence "
                             "or Survey polygon, or LAT,LON,RADIUS_M)")
        polys.extend(found)
    geom = shapely.union_all(polys)
    if geom.is_empty or geom.area <= 0:
        raise InputError(used[0].path if used else None, "--area", "the area is empty")
    return geom


@dataclass(frozen=True)
class AreaGrid:
    """The contract's grid over an area: origin, cell size, cells, mask, and the area in both frames."""

    origin: Origin
    cell_size_m: float
    cells: tuple[int, int]
    polygon_ll: Any = field(repr=False)
    polygon_m: Any = field(repr=False)
    mask: np.ndarray = field(repr=False)
    frame: LocalFrame = field(repr=False, compare=False)

    @property
    def centres_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres (x, y), each (Lx, Ly)."""
        lx, ly = self.cells
        ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
        return (ix + 0.5) * self.cell_size_m, (iy + 0.5) * self.cell_size_m

    def to_local(self, geom_ll: Any) -> Any:
        """A WGS84 (lon, lat) shapely geometry in the grid's local metres."""
        def fwd(xy):
            x, y = self.frame.to_local(xy[:, 1], xy[:, 0])
            return np.column_stack([x, y])
        return shapely.transform(geom_ll, fwd)

    def boundary_rings(self) -> list[list[list[float]]]:
        """The area's outer rings as ``[[lon, lat], ...]`` (open), the contract's ``[area] boundary``."""
        parts = getattr(self.polygon_ll, "geoms", [self.polygon_ll])
        return [[[round(x, 9), round(y, 9)] for x, y in list(shapely.get_coordinates(p.exterior))[:-1]] for p in parts]


def area_grid(polygon_ll: Any, cell_size_m: float, alt_amsl_m: float = 0.0) -> AreaGrid:
    """The grid whose south-west corner is the area's south-west bounding-box corner (module doc)."""
    if not (cell_size_m > 0 and math.isfinite(cell_size_m)):
        raise InputError(None, "--cell-size", f"must be a positive number of metres, got {cell_size_m!r}")
    c = polygon_ll.centroid
    origin = Origin(float(c.y), float(c.x), float(alt_amsl_m))
    for _ in range(6):
        frame = LocalFrame(origin)
        x0, y0, _, _ = _bounds_m(frame, polygon_ll)
        if abs(x0) < 1e-4 and abs(y0) < 1e-4:
            break
        lat, lon = frame.to_geodetic(x0, y0)
        origin = Origin(float(lat), float(lon), float(alt_amsl_m))
    frame = LocalFrame(origin)
    x0, y0, x1, y1 = _bounds_m(frame, polygon_ll)
    lx = max(1, int(math.ceil((x1 - min(x0, 0.0)) / cell_size_m - 1e-9)))
    ly = max(1, int(math.ceil((y1 - min(y0, 0.0)) / cell_size_m - 1e-9)))
    if lx * ly > MAX_CELLS:
        raise InputError(None, "--cell-size", f"{cell_size_m:g} m cells make a {lx}x{ly} grid over the area, more "
                                              f"than {MAX_CELLS:,} cells; use larger cells")
    grid = AreaGrid(origin, float(cell_size_m), (lx, ly), polygon_ll, None, None, frame)
    poly_m = grid.to_local(polygon_ll)
    shapely.prepare(poly_m)
    cx, cy = grid.centres_m
    mask = shapely.intersects_xy(poly_m, cx, cy)
    if not mask.any():
        raise InputError(None, "--cell-size", f"no {cell_size_m:g} m cell has its centre inside the area; use "
                                              "smaller cells")
    object.__setattr__(grid, "polygon_m", poly_m)
    object.__setattr__(grid, "mask", mask)
    return grid


def _bounds_m(frame: LocalFrame, polygon_ll: Any) -> tuple[float, float, float, float]:
    xy = shapely.get_coordinates(polygon_ll)
    x, y = frame.to_local(xy[:, 1], xy[:, 0])
    return float(x.min()), float(y.min()), float(x.max()), float(y.max())
