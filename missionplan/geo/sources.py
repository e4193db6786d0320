"""Read the files a search team has into features: WGS84 geometries with a name and properties.

One entry point, :func:`read_features`, for every input of ``missionplan import``:

- GeoJSON (RFC 7946, ``[lon, lat]`` positions with optional elevation and, as CalTopo/SARTopo
  write them, a fourth number, the time): a FeatureCollection, a Feature or a bare geometry;
  a legacy ``crs`` member naming another CRS is honoured (pyproj), positions that are not degrees
  without one are refused;
- KML / KMZ (Google Earth; the KMZ's ``doc.kml``, or its first ``.kml``), read with fastkml:
  Placemarks with Polygons, LineStrings (a closed one is an area), Points, MultiGeometry;
- QGroundControl ``.plan``: geofence polygons and circles (``[lat, lon]`` as QGC writes them),
  Survey (complex item) polygons, rally points;
- GPX 1.0/1.1 (gpxpy): waypoints, and routes and tracks as lines;
- a typed ``LAT,LON`` point or ``LAT,LON,RADIUS_M`` circle.

``FILE#NAME`` keeps only the features whose title or name is NAME (case-insensitive). Every
problem is an :class:`~missionplan.core.errors.InputError` naming the file, the feature and the
field, and saying what is wrong.
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import shapely
from shapely.geometry import shape as shapely_shape

from missionplan.core.errors import InputError

FORMATS = "GeoJSON, KML/KMZ, QGroundControl .plan or GPX"
_TYPED = re.compile(r"^\s*(-?\d+(?:\.\d*)?)\s*,\s*(-?\d+(?:\.\d*)?)\s*(?:,\s*(\d+(?:\.\d*)?)\s*)?$")


@dataclass(frozen=True)
class Feature:
    """One input feature: a shapely geometry in (lon, lat) degrees, a name, its properties.

    ``radius_m`` makes a Point a circle (QGC fence circles, typed ``LAT,LON,R``, GeoJSON points
    with a ``radius`` property). ``label`` names the feature in messages (``features[3]
    "Sector A"``); ``path`` is the file it came from (None for a typed value).
    """

    geometry: Any
    name: str
    label: str
    path: str | None
    properties: dict[str, Any] = field(default_factory=dict, compare=False)
    radius_m: float | None = None
    inclusion: bool | None = None  # QGC fence polygons and circles: inclusion or exclusion

    def fail(self, field_name: str | None, message: str) -> InputError:
        """An InputError naming this feature's file, the feature and ``field_name``."""
        where = self.label + (f".{field_name}" if field_name else "")
        return InputError(self.path, where, message)


def parse_typed(text: str) -> Feature | None:
    """``LAT,LON`` or ``LAT,LON,RADIUS_M`` typed on the command line (None when ``text`` is not one)."""
    m = _TYPED.match(text)
    if not m:
        return None
    lat, lon = float(m.group(1)), float(m.group(2))
    _check_lat_lon(None, text, lat, lon, "LAT,LON")
    radius = float(m.group(3)) if m.group(3) else None
    if radius is not None and radius <= 0:
        raise InputError(None, text, "the circle's radius must be > 0 m")
    return Feature(shapely.Point(lon, lat), text, text, None, radius_m=radius)


def read_features(spec: str) -> list[Feature]:
    """The features of ``FILE``, ``FILE#NAME`` or a typed ``LAT,LON[,RADIUS_M]`` (module doc)."""
    typed = parse_typed(spec)
    if typed is not None:
        return [typed]
    path_text, _, name = spec.partition("#")
    path = Path(path_text)
    if not path.is_file():
        raise InputError(path, None, "file not found (expected a file or LAT,LON[,RADIUS_M])")
    data = path.read_bytes()
    features = _read_file(path, data)
    if name:
        picked = [f for f in features if f.name.strip().lower() == name.strip().lower()]
        if not picked:
            names = sorted({f.name for f in features if f.name})
            raise InputError(path, f"#{name}", "no feature of that title or name" +
                             (f" (there are: {', '.join(names[:8])}{', ...' if len(names) > 8 else ''})" if names
                              else " (its features have no names)"))
        features = picked
    if not features:
        raise InputError(path, None, "holds no features")
    return features


def _read_file(path: Path, data: bytes) -> list[Feature]:
    suffix = path.suffix.lower()
    if suffix == ".kmz" or data[:2] == b"PK":
        return _read_kmz(path, data)
    head = data.lstrip(b"\xef\xbb\xbf \t\r\n")[:1]
    if head == b"{":
        doc = _json(path, data)
        if isinstance(doc, dict) and doc.get("fileType") == "Plan":
            return _read_qgc_plan(path, doc)
        return _read_geojson(path, doc)
    if head == b"<":
        text = data.decode("utf-8", errors="replace")
        if re.search(r"<gpx[\s>]", text[:2000]):
            return _read_gpx(path, text)
        if re.search(r"<kml[\s>]", text[:2000]):
            return _read_kml(path, data)
    raise InputError(path, None, f"not a {FORMATS} file")


def _json(path: Path, data: bytes) -> Any:
    try:
        return json.loads(data.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise InputError(path, None, "not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, None, f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None


def _check_lat_lon(path, label: str, lat: float, lon: float, order: str) -> None:
    if not (math.isfinite(lat) and math.isfinite(lon)):
        raise InputError(path, label, "coordinates must be finite numbers")
    if abs(lat) > 90.0:
        hint = " (swapped? this format writes " + order + ")" if abs(lon) <= 90.0 else ""
        raise InputError(path, label, f"latitude {lat:g} is out of range [-90, 90]{hint}")
    if abs(lon) > 180.0:
        raise InputError(path, label, f"longitude {lon:g} is out of range [-180, 180]")


# ------------------------------------------------------------------ GeoJSON


def _strip_positions(coords: Any, path: Path, label: str) -> Any:
    """Positions cut to (x, y): CalTopo writes [lon, lat, elevation, time]."""
    if isinstance(coords, (list, tuple)) and coords and isinstance(coords[0], (int, float)):
        if len(coords) < 2 or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in coords[:2]):
            raise InputError(path, f"{label}.geometry.coordinates", f"bad position {coords!r:.60}")
        return [float(coords[0]), float(coords[1])]
    if isinstance(coords, (list, tuple)):
        return [_strip_positions(c, path, label) for c in coords]
    raise InputError(path, f"{label}.geometry.coordinates", f"bad coordinates {coords!r:.60}")


def _geojson_crs(path: Path, doc: dict):
    """A pyproj Transformer to WGS84 for a legacy ``crs`` member naming another CRS (None: WGS84)."""
    crs = doc.get("crs")
    if not crs:
        return None
    name = str((crs.get("properties") or {}).get("name", "")) if isinstance(crs, dict) else ""
    if not name or re.search(r"CRS84$|EPSG:{1,2}4326$", name):
        return None
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError

    try:
        return Transformer.from_crs(CRS.from_user_input(name), "EPSG:4326", always_xy=True)
    except CRSError:
        raise InputError(path, "crs", f"unknown CRS {name!r}") from None


def _read_geojson(path: Path, doc: Any) -> list[Feature]:
    if not isinstance(doc, dict) or "type" not in doc:
        raise InputError(path, None, f"not a {FORMATS} file (JSON without a GeoJSON 'type')")
    to_wgs84 = _geojson_crs(path, doc)
    kind = doc["type"]
    if kind == "FeatureCollection":
        raw = doc.get("features")
        if not isinstance(raw, list):
            raise InputError(path, "features", "must be a list")
        items = [(f"features[{i}]", f) for i, f in enumerate(raw)]
    elif kind == "Feature":
        items = [("feature", doc)]
    else:
        items = [("geometry", {"type": "Feature", "geometry": doc, "properties": {}})]
    out = []
    for label, f in items:
        if not isinstance(f, dict) or f.get("type") != "Feature":
            raise InputError(path, label, "must be a GeoJSON Feature")
        props = f.get("properties") or {}
        if not isinstance(props, dict):
            raise InputError(path, f"{label}.properties", "must be an object")
        name = str(props.get("title") or props.get("name") or "")
        label = f'{label} "{name}"' if name else label
        geom = f.get("geometry")
        if geom is None:  # CalTopo folders have no geometry
            continue
        if not isinstance(geom, dict) or "coordinates" not in geom and geom.get("type") != "GeometryCollection":
            raise InputError(path, f"{label}.geometry", "must be a GeoJSON geometry")
        geom = dict(geom)
        if "coordinates" in geom:
            geom["coordinates"] = _strip_positions(geom["coordinates"], path, label)
        try:
            g = shapely_shape(geom)
        except (ValueError, TypeError, AttributeError, shapely.errors.GEOSException) as exc:
            raise InputError(path, f"{label}.geometry", f"not a valid {geom.get('type')}: {exc}") from None
        if to_wgs84 is not None:
            g = shapely.transform(g, lambda xy: _transform_xy(to_wgs84, xy))
        _check_degrees(path, label, g, "[lon, lat]")
        radius = _number(props.get("radius_m", props.get("radius")))
        out.append(Feature(g, name, label, str(path), props, radius_m=radius if radius and radius > 0 else None))
    return out


def _transform_xy(transformer, xy):
    import numpy as np

    x, y = transformer.transform(xy[:, 0], xy[:, 1])
    return np.column_stack([x, y])


def _check_degrees(path, label: str, g, order: str) -> None:
    if g.is_empty:
        return
    import numpy as np

    xy = shapely.get_coordinates(g)
    bad_lat = np.flatnonzero(np.abs(xy[:, 1]) > 90.0)
    bad_lon = np.flatnonzero(np.abs(xy[:, 0]) > 180.0)
    if bad_lat.size or bad_lon.size:
        k = int(bad_lat[0] if bad_lat.size else bad_lon[0])
        lon, lat = xy[k]
        if abs(lon) > 180.0 or abs(lat) > 180.0:
            raise InputError(path, f"{label}.geometry", f"position {k} ({lon:g}, {lat:g}) is not longitude/latitude "
                                                        "in degrees (projected coordinates without a CRS?)")
        _check_lat_lon(path, f"{label}.geometry (position {k})", lat, lon, order)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, (int, float)):
        return float(value) if math.isfinite(value) else None
    try:
        return float(str(value).strip())
    except ValueError:
        return None


# ------------------------------------------------------------------ KML / KMZ


def _read_kmz(path: Path, data: bytes) -> list[Feature]:
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            names = z.namelist()
            inner = "doc.kml" if "doc.kml" in names else next((n for n in names if n.lower().endswith(".kml")), None)
            if inner is None:
                raise InputError(path, None, "KMZ holds no .kml file")
            return _read_kml(path, z.read(inner))
    except zipfile.BadZipFile:
        raise InputError(path, None, "not a valid KMZ (zip) file") from None


def _read_kml(path: Path, data: bytes) -> list[Feature]:
    from fastkml import kml
    from lxml import etree

    try:
        doc = kml.KML.from_string(data)
    except (etree.XMLSyntaxError, ValueError, TypeError, AttributeError) as exc:
        raise InputError(path, None, f"not valid KML: {exc}") from None
    out: list[Feature] = []

    def walk(node, trail: str) -> None:
        for i, f in enumerate(getattr(node, "features", None) or []):
            name = (f.name or "").strip()
            kind = type(f).__name__
            label = f"{trail}{kind}[{i}]" + (f' "{name}"' if name else "")
            if kind == "Placemark":
                geom = getattr(f, "geometry", None)
                if geom is None:
                    continue
                try:
                    g = _closed_lines_as_polygons(shapely_shape(geom.__geo_interface__))
                except (ValueError, TypeError, shapely.errors.GEOSException) as exc:
                    raise InputError(path, f"{label}.geometry", f"not a valid geometry (an area needs 3 distinct "
                                                                f"vertices or more): {exc}") from None
                g = shapely.force_2d(g)
                _check_degrees(path, label, g, "lon,lat")
                out.append(Feature(g, name, label, str(path), _kml_data(f)))
            walk(f, f"{label}/" if kind in ("Folder", "Document") else trail)

    walk(doc, "")
    return out


def _kml_data(placemark) -> dict[str, Any]:
    """A Placemark's ExtendedData as a dict (``<Data name><value>`` and ``<SimpleData name>``)."""
    props: dict[str, Any] = {}
    ext = getattr(placemark, "extended_data", None)
    for el in getattr(ext, "elements", None) or []:
        if getattr(el, "name", None) is not None and hasattr(el, "value"):
            props[el.name] = el.value
        for sd in getattr(el, "data", None) or []:
            props[sd.name] = sd.value
    return props


def _closed_lines_as_polygons(g):
    """A closed LineString (first vertex repeated at the end, 4+ vertices) drawn as an area is a Polygon."""
    if g.geom_type == "LineString" and len(g.coords) >= 4 and g.coords[0][:2] == g.coords[-1][:2]:
        return shapely.Polygon(g.coords)
    if g.geom_type in ("MultiLineString", "GeometryCollection"):
        parts = [_closed_lines_as_polygons(p) for p in g.geoms]
        return shapely.GeometryCollection(parts)
    return g


# ------------------------------------------------------------------ QGroundControl .plan


def _qgc_ring(path: Path, label: str, raw: Any):
    if not isinstance(raw, list) or len(raw) < 3:
        raise InputError(path, label, "needs at least 3 [lat, lon] vertices")
    pts = []
    for k, v in enumerate(raw):
        if not (isinstance(v, list) and len(v) >= 2 and all(isinstance(c, (int, float)) for c in v[:2])):
            raise InputError(path, f"{label}[{k}]", f"must be [lat, lon], got {v!r:.40}")
        lat, lon = float(v[0]), float(v[1])
        _check_lat_lon(path, f"{label}[{k}]", lat, lon, "[lat, lon]")
        pts.append((lon, lat))
    return shapely.Polygon(pts)


def _read_qgc_plan(path: Path, doc: dict) -> list[Feature]:
    out: list[Feature] = []
    fence = doc.get("geoFence") or {}
    for i, p in enumerate(fence.get("polygons") or []):
        label = f"geoFence.polygons[{i}]"
        g = _qgc_ring(path, f"{label}.polygon", (p or {}).get("polygon"))
        out.append(Feature(g, "", label, str(path), dict(p), inclusion=bool(p.get("inclusion", True))))
    for i, c in enumerate(fence.get("circles") or []):
        label = f"geoFence.circles[{i}]"
        circle = (c or {}).get("circle") or {}
        centre, radius = circle.get("center"), _number(circle.get("radius"))
        if not (isinstance(centre, list) and len(centre) >= 2) or not radius or radius <= 0:
            raise InputError(path, f"{label}.circle", "needs center [lat, lon] and radius > 0")
        _check_lat_lon(path, f"{label}.circle.center", float(centre[0]), float(centre[1]), "[lat, lon]")
        out.append(Feature(shapely.Point(float(centre[1]), float(centre[0])), "", label, str(path), dict(c),
                           radius_m=radius, inclusion=bool(c.get("inclusion", True))))
    for i, item in enumerate(((doc.get("mission") or {}).get("items")) or []):
        if isinstance(item, dict) and item.get("type") == "ComplexItem" and "polygon" in item:
            label = f"mission.items[{i}] ({item.get('complexItemType', 'complex item')})"
            out.append(Feature(_qgc_ring(path, f"{label}.polygon", item["polygon"]), "", label, str(path),
                               {"complexItemType": item.get("complexItemType")}))
    for i, p in enumerate(((doc.get("rallyPoints") or {}).get("points")) or []):
        label = f"rallyPoints.points[{i}]"
        if isinstance(p, list) and len(p) >= 2:
            _check_lat_lon(path, label, float(p[0]), float(p[1]), "[lat, lon]")
            out.append(Feature(shapely.Point(float(p[1]), float(p[0])), "", label, str(path)))
    return out


# ------------------------------------------------------------------ GPX


def _read_gpx(path: Path, text: str) -> list[Feature]:
    import gpxpy
    import gpxpy.gpx

    try:
        gpx = gpxpy.parse(text)
    except (gpxpy.gpx.GPXException, ValueError) as exc:
        raise InputError(path, None, f"not valid GPX: {exc}") from None
    out = []
    for i, w in enumerate(gpx.waypoints):
        label = f"wpt[{i}]" + (f' "{w.name}"' if w.name else "")
        _check_lat_lon(path, label, w.latitude, w.longitude, "lat/lon attributes")
        out.append(Feature(shapely.Point(w.longitude, w.latitude), w.name or "", label, str(path)))
    lines = [(f"rte[{i}]", r.name, [(p.longitude, p.latitude) for p in r.points]) for i, r in enumerate(gpx.routes)]
    lines += [(f"trk[{i}]", t.name, [(p.longitude, p.latitude) for s in t.segments for p in s.points])
              for i, t in enumerate(gpx.tracks)]
    for label, name, pts in lines:
        if len(pts) >= 2:
            label = label + (f' "{name}"' if name else "")
            out.append(Feature(_closed_lines_as_polygons(shapely.LineString(pts)), name or "", label, str(path)))
    return out
