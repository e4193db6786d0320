"""The target prior p(m) on the grid, from what a search team has (Eq. 1: sums to 1 inside the area).

Components, each normalised inside the area and then mixed by their weights:

- **segments** (``--prior-segments FILE --poa-field NAME``): each segment's POA is spread over
  the cells by exact area overlap (shapely intersections of the cell squares with the polygon),
  so a segment's mass is kept whatever the cell size; the segments' POA values are normalised
  over the segments (a "rest of the world" share is outside the area by definition);
- **rings** (``--prior-point LAT,LON --rings r25,r50,r75,r95``): the ring model of lost-person
  statistics: :data:`RING_SPLIT` of the mass in the disc and rings the four distances bound
  (uniform by area inside each), the last share beyond the outermost ring over the rest of the
  area; every band is clipped to the area and the whole renormalised. The distances are the
  user's input (from the subject's category), never a table of ours;
- **raster** (``--prior-raster FILE.tif``): any CRS, reprojected onto the grid with GDAL's
  ``sum`` resampling (rasterio), which conserves the mass; nodata (and NaN) cells count as 0;
  pixels much finer than the cells are first summed in blocks (exact in mass) to half a cell;
- **uniform** over the area when no component is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from missionplan.core.errors import InputError
from missionplan.geo.area import AreaGrid, feature_polygons
from missionplan.geo.sources import read_features
from missionplan.geo.values import parse_poa

RING_SPLIT = (0.25, 0.25, 0.25, 0.20, 0.05)
"""Share of the subjects found within the 25 %, 50 %, 75 %, 95 % distances, and beyond."""
CIRCLE_QUAD_SEGS = 64
"""Circle vertices per quarter for the rings (area error ~1e-4 relative)."""


@dataclass(frozen=True)
class PriorSpec:
    """One prior component as given on the command line (``weight`` from ``--weight``)."""

    kind: str
    source: str
    weight: float = 1.0
    poa_field: str | None = None
    rings_m: tuple[float, ...] | None = None


def overlap_areas(grid: AreaGrid, polygon_m) -> np.ndarray:
    """(Lx, Ly) area in m^2 of each cell square inside ``polygon_m`` (local metres; exact)."""
    lx, ly = grid.cells
    cs = grid.cell_size_m
    out = np.zeros((lx, ly))
    if polygon_m.is_empty:
        return out
    x0, y0, x1, y1 = polygon_m.bounds
    ax, bx = max(0, int(math.floor(x0 / cs))), min(lx, int(math.ceil(x1 / cs)))
    ay, by = max(0, int(math.floor(y0 / cs))), min(ly, int(math.ceil(y1 / cs)))
    if ax >= bx or ay >= by:
        return out
    ix, iy = np.meshgrid(np.arange(ax, bx), np.arange(ay, by), indexing="ij")
    boxes = shapely.box(ix * cs, iy * cs, (ix + 1) * cs, (iy + 1) * cs)
    shapely.prepare(polygon_m)
    inside = shapely.contains(polygon_m, boxes)
    area = np.where(inside, cs * cs, 0.0)
    edge = ~inside & shapely.intersects(polygon_m, boxes)
    area[edge] = shapely.area(shapely.intersection(boxes[edge], polygon_m))
    out[ax:bx, ay:by] = area
    return out


def segments_prior(spec: PriorSpec, grid: AreaGrid) -> tuple[np.ndarray, list[str]]:
    """Each segment's POA spread over its cells by area overlap (module doc)."""
    field_name = spec.poa_field
    if not field_name:
        raise InputError(None, "--poa-field", f"needed with --prior-segments {spec.source}: the property that "
                                              "holds each segment's POA")
    features = [f for f in read_features(spec.source) if feature_polygons(f)]
    if not features:
        raise InputError(spec.source.partition("#")[0], None, "holds no segment polygons")
    mass = np.zeros(grid.cells)
    total_poa = 0.0
    for f in features:
        if field_name not in f.properties:
            names = ", ".join(sorted(f.properties)[:10])
            raise f.fail(f"properties.{field_name}", f"missing (the feature has: {names or 'no properties'})")
        poa = parse_poa(f.properties[field_name])
        if poa is None:
            raise f.fail(f"properties.{field_name}", f"{f.properties[field_name]!r} is not a number")
        if poa < 0:
            raise f.fail(f"properties.{field_name}", f"POA {poa:g} is negative")
        if poa == 0:
            continue
        seg_m = grid.to_local(shapely.union_all(feature_polygons(f)))
        mass += poa * overlap_areas(grid, seg_m) / seg_m.area
        total_poa += poa
    if total_poa <= 0:
        raise InputError(features[0].path, f"properties.{field_name}", "every segment's POA is 0")
    return mass, [f"{len(features)} segments from {features[0].path}, POA total {total_poa:g} (normalised)"]


def rings_prior(spec: PriorSpec, grid: AreaGrid) -> tuple[np.ndarray, list[str]]:
    """The ring model around a point (module doc)."""
    rings = spec.rings_m
    if not rings or len(rings) != 4:
        raise InputError(None, "--rings", f"needed with --prior-point {spec.source}: the four distances holding "
                                          "25/50/75/95 % of found subjects, e.g. --rings 0.6,1.8,3.2,7.0km")
    points = [f for f in read_features(spec.source) if f.geometry.geom_type == "Point"]
    if len(points) != 1:
        raise InputError(spec.source.partition("#")[0], None, f"--prior-point needs exactly one point, found "
                                                              f"{len(points)} (pick one with FILE#NAME)")
    p = points[0].geometry
    x, y = grid.frame.to_local(p.y, p.x)
    centre = shapely.Point(float(x), float(y))
    discs = [centre.buffer(r, quad_segs=CIRCLE_QUAD_SEGS) for r in rings]
    bands = [discs[0]] + [shapely.difference(b, a) for a, b in zip(discs, discs[1:])]
    beyond = shapely.difference(grid.polygon_m, discs[-1])
    mass = np.zeros(grid.cells)
    kept = []
    for share, band in zip(RING_SPLIT, bands + [beyond]):
        if band.area <= 0:
            kept.append(0.0)
            continue
        cells = overlap_areas(grid, band)
        mass += share * cells / band.area
        kept.append(float((cells * grid.mask).sum() / band.area))
    info = (f"ring model around {p.y:.6f}, {p.x:.6f}: " + ", ".join(f"{k:.0%}" for k in kept[:4]) +
            " of the 25/50/75/95 % rings inside the area")
    return mass, [info]


def raster_prior(spec: PriorSpec, grid: AreaGrid) -> tuple[np.ndarray, list[str]]:
    """A probability raster in any CRS onto the grid, mass-conserving (GDAL ``sum`` resampling)."""
    import rasterio
    from rasterio.errors import RasterioIOError
    from rasterio.transform import from_origin
    from rasterio.warp import Resampling, reproject

    path = spec.source
    try:
        src = rasterio.open(path)
    except RasterioIOError as exc:
        raise InputError(path, None, f"not a raster rasterio can read: {exc}") from None
    with src:
        if src.crs is None:
            raise InputError(path, "crs", "the raster has no CRS (georeference it, e.g. gdal_edit.py -a_srs)")
        band = src.read(1, masked=True).astype(float)
        values = np.where(np.ma.getmaskarray(band) | ~np.isfinite(band.filled(0.0)), 0.0, band.filled(0.0))
        if (values < 0).any():
            raise InputError(path, "band 1", f"{int((values < 0).sum())} negative values (a prior is >= 0)")
        total = float(values.sum())
        if total <= 0:
            raise InputError(path, "band 1", "no positive value (all zero or nodata)")
        lx, ly = grid.cells
        values, transform = _pool(values, src.transform, _pixel_m(src, grid), grid.cell_size_m)
        out = np.zeros((ly, lx))
        reproject(values, out, src_transform=transform, src_crs=src.crs, src_nodata=None,
                  dst_transform=from_origin(0.0, ly * grid.cell_size_m, grid.cell_size_m, grid.cell_size_m),
                  dst_crs=grid.frame.crs, resampling=Resampling.sum)
    mass = np.flipud(out).T.copy()
    inside = float((mass * grid.mask).sum())
    if inside <= 0:
        raise InputError(path, None, "the raster does not overlap the search area")
    return mass, [f"raster {path}: {inside / total:.1%} of its mass inside the area"]


def _pixel_m(src, grid: AreaGrid) -> float:
    """The raster's pixel size in metres, near the area (its bounds measured in the local frame)."""
    from rasterio.warp import transform_bounds

    x0, y0, x1, y1 = transform_bounds(src.crs, grid.frame.crs, *src.bounds)
    return min((x1 - x0) / src.width, (y1 - y0) / src.height)


def _pool(values: np.ndarray, transform, pixel_m: float, cell_m: float):
    """Sum k x k blocks of pixels (exact in mass) so that pixels stay under half a cell: GDAL's ``sum``
    resampling then has a few pixels, not hundreds, to spread over each cell."""
    from rasterio import Affine

    k = int(cell_m / (2.0 * pixel_m)) if pixel_m > 0 else 1
    if k < 2 or transform.b != 0 or transform.d != 0:
        return values, transform
    rows, cols = -(-values.shape[0] // k) * k, -(-values.shape[1] // k) * k
    padded = np.zeros((rows, cols))
    padded[:values.shape[0], :values.shape[1]] = values
    pooled = padded.reshape(rows // k, k, cols // k, k).sum(axis=(1, 3))
    return pooled, transform * Affine.scale(k, k)


def uniform_prior(grid: AreaGrid) -> tuple[np.ndarray, list[str]]:
    return grid.mask.astype(float), ["uniform over the area"]


READERS = {"segments": segments_prior, "point": rings_prior, "raster": raster_prior}


def build_prior(specs: list[PriorSpec], grid: AreaGrid) -> tuple[np.ndarray, list[str]]:
    """The mixed prior (Lx, Ly), zero outside the area, summing to 1 inside it; and one line per component."""
    if not specs:
        mass, info = uniform_prior(grid)
        return mass / mass.sum(), info
    weights = np.array([s.weight for s in specs], dtype=float)
    if (weights < 0).any() or not np.isfinite(weights).all() or weights.sum() <= 0:
        raise InputError(None, "--weight", f"weights must be >= 0 and not all 0, got {weights.tolist()}")
    out = np.zeros(grid.cells)
    lines = []
    for s, w in zip(specs, weights / weights.sum()):
        mass, info = READERS[s.kind](s, grid)
        inside = np.where(grid.mask, mass, 0.0)
        if inside.sum() <= 0:
            raise InputError(s.source, None, "puts no probability inside the search area")
        out += w * inside / inside.sum()
        lines.extend(f"{line} (weight {w:.2f})" for line in info)
    return out / out.sum(), lines
