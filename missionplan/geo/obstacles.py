"""Buildings (OpenStreetMap footprints) and no-fly zones, from the team's files to contract tables.

Buildings become the contract's ``[[buildings]] shape = "polygon"`` tables: every polygon of a
``--buildings`` file (overpass-turbo or JOSM GeoJSON, KML, ...) in local metres, counter-clockwise,
holes dropped (a courtyard is not a place to fly into), with its height from the OSM ``height``
tag (``12``, ``12 m``, ``40 ft``), else ``building:levels`` x :data:`LEVEL_HEIGHT_M`, else the
default height; one warning counts each kind of assumption. Only buildings that can matter are
kept: those meeting the grid or the corridor to a launch point outside it.

No-fly zones become ``[[nofly]]`` tables: polygons and circles (QGC exclusion fences, typed
``LAT,LON,RADIUS_M``, GeoJSON points with a ``radius``), with a floor and a ceiling read from the
usual property names in any length unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from missionplan.core.errors import InputError
from missionplan.geo.area import AreaGrid, feature_polygons
from missionplan.geo.sources import Feature, read_features
from missionplan.geo.values import parse_length_m

LEVEL_HEIGHT_M = 3.0
"""Height of one storey (``building:levels``), the usual OSM convention."""
DEFAULT_BUILDING_HEIGHT_M = 10.0
COORD_DECIMALS = 2
"""Local vertices are written to the centimetre."""
FLOOR_KEYS = ("floor_m", "floor", "lower", "lower_limit", "min_alt", "minalt", "min_altitude")
CEILING_KEYS = ("ceiling_m", "ceiling", "upper", "upper_limit", "max_alt", "maxalt", "max_altitude")


def _local_ring(grid: AreaGrid, polygon_ll: Any) -> list[list[float]]:
    """The exterior of a WGS84 polygon in local metres, counter-clockwise, open, to the centimetre."""
    p = shapely.orient_polygons(grid.to_local(shapely.Polygon(polygon_ll.exterior)))
    xy = np.round(shapely.get_coordinates(p.exterior)[:-1], COORD_DECIMALS)
    return xy.tolist()


@dataclass(frozen=True)
class ImportedBuildings:
    """``tables`` (contract ``[[buildings]]``), how each height was found, what was skipped, warnings."""

    tables: list[dict] = field(default_factory=list)
    height_from: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


def building_height(props: dict[str, Any], default_m: float) -> tuple[float, str]:
    """(height in metres, how it was found: "height", "levels" or "default") from OSM tags."""
    h = parse_length_m(props.get("height"))
    if h is not None and h > 0:
        return h, "height"
    levels = parse_length_m(props.get("building:levels"))
    if levels is not None and levels > 0:
        return levels * LEVEL_HEIGHT_M, "levels"
    return float(default_m), "default"


def import_buildings(specs: list[str], grid: AreaGrid, default_height_m: float, keep_region_m: Any
                     ) -> ImportedBuildings:
    """Every building polygon of ``specs`` meeting ``keep_region_m`` (local metres), as contract tables."""
    out = ImportedBuildings()
    for spec in specs:
        counts = {"height": 0, "levels": 0, "default": 0}
        skipped = {"not a polygon": 0, "outside the grid": 0}
        features = read_features(spec)
        for f in features:
            polys = _building_polygons(f)
            if not polys:
                skipped["not a polygon"] += 1
                continue
            height, how = building_height(f.properties, default_height_m)
            for p in polys:
                ring = _local_ring(grid, p)
                if len(ring) < 3 or not shapely.Polygon(ring).intersects(keep_region_m):
                    skipped["outside the grid"] += 1
                    continue
                out.tables.append({"shape": "polygon", "vertices_m": ring, "height_m": round(height, 2)})
                counts[how] += 1
        for k, v in counts.items():
            out.height_from[k] = out.height_from.get(k, 0) + v
        for k, v in skipped.items():
            out.skipped[k] = out.skipped.get(k, 0) + v
        out.warnings.extend(_height_warning(features[0].path or spec, counts, skipped, default_height_m))
    return out


def _building_polygons(f: Feature) -> list[Any]:
    """The footprint polygons of a feature; an OSM polygon that is not simple is repaired (make_valid)."""
    g = f.geometry
    if g.geom_type not in ("Polygon", "MultiPolygon", "GeometryCollection"):
        return []
    if not g.is_valid:
        g = shapely.make_valid(g)
    return [p for p in getattr(g, "geoms", [g]) if p.geom_type == "Polygon" and p.area > 0] + \
        [q for p in getattr(g, "geoms", [g]) if p.geom_type == "MultiPolygon" for q in p.geoms]


def _height_warning(path: str, counts: dict[str, int], skipped: dict[str, int], default_m: float) -> list[str]:
    n = sum(counts.values())
    assumed = counts["levels"] + counts["default"]
    lost = {k: v for k, v in skipped.items() if v}
    if not assumed and not lost:
        return []
    text = (f"{path}: {n} buildings: {counts['height']} with a height tag, {counts['levels']} from "
            f"building:levels x {LEVEL_HEIGHT_M:g} m, {counts['default']} at the default {default_m:g} m "
            "(no height or levels)")
    if lost:
        text += "; skipped " + ", ".join(f"{v} {k}" for k, v in lost.items())
    return [text]


def _limit(props: dict[str, Any], keys: tuple[str, ...], f: Feature) -> float | None:
    lower = {k.lower(): v for k, v in props.items()}
    for k in keys:
        if k in lower and lower[k] not in (None, ""):
            v = parse_length_m(lower[k])
            if v is None or v < 0:
                raise f.fail(f"properties.{k}", f"{lower[k]!r} is not a height (e.g. 120, 120 m, 400 ft)")
            return v
    return None


def import_nofly(specs: list[str], grid: AreaGrid, altitude_m: float) -> tuple[list[dict], list[str]]:
    """``[[nofly]]`` tables from ``specs`` (polygons and circles), and warnings for zones that do not block."""
    tables, warnings = [], []
    for spec in specs:
        features = [f for f in read_features(spec) if f.inclusion is not True]
        before = len(tables)
        for f in features:
            zones = _zone_tables(f, grid)
            if not zones:
                continue
            tables.extend(zones)
            floor, ceiling = zones[0].get("floor_m", 0.0), zones[0].get("ceiling_m")
            if ceiling is not None and ceiling < altitude_m:
                warnings.append(f"{f.path or spec}: {f.label}: its ceiling {ceiling:g} m lies below the flight "
                                f"altitude {altitude_m:g} m: the zone does not block the flight")
            elif floor > altitude_m:
                warnings.append(f"{f.path or spec}: {f.label}: its floor {floor:g} m lies above the flight altitude "
                                f"{altitude_m:g} m: the zone does not block the flight")
        if len(tables) == before:
            raise InputError(spec.partition("#")[0] if not features or features[0].path else None, None,
                             "holds no no-fly zone (a polygon, a circle, or a QGC exclusion fence)")
    return tables, warnings


def _zone_tables(f: Feature, grid: AreaGrid) -> list[dict]:
    """The ``[[nofly]]`` tables of one feature (none when it is neither a polygon nor a circle)."""
    floor = _limit(f.properties, FLOOR_KEYS, f)
    ceiling = _limit(f.properties, CEILING_KEYS, f)
    if floor is not None and ceiling is not None and ceiling <= floor:
        raise f.fail("properties", f"ceiling {ceiling:g} m is not above floor {floor:g} m")
    limits = {k: round(v, 2) for k, v in (("floor_m", floor), ("ceiling_m", ceiling)) if v is not None}
    name = f.name or f.label
    if f.radius_m is not None and f.geometry.geom_type == "Point":
        x, y = grid.frame.to_local(f.geometry.y, f.geometry.x)
        return [{"center_m": [round(float(x), 2), round(float(y), 2)], "radius_m": f.radius_m, **limits,
                 "name": name}]
    return [{"vertices_m": _local_ring(grid, p), **limits, "name": name} for p in feature_polygons(f)]
