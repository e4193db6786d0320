"""Input files in the exact shape the real tools write them (issue 16), for the importer's tests.

- CalTopo/SARTopo GeoJSON export: a FeatureCollection whose features carry ``class`` ("Folder"
  with a null geometry, "Shape", "Assignment", "Marker"), ``title``, CalTopo's style properties,
  string ids, and positions of four numbers ``[lon, lat, elevation, time]``;
- Google Earth KML (kml 2.2 with the gx, kml and atom namespaces, a StyleMap, tab-indented
  coordinates "lon,lat,0 " separated by spaces and newlines), a closed-LineString variant,
  CRLF line endings (other GIS exporters), and KMZ (a zip with doc.kml);
- QGroundControl ``.plan`` (geoFence polygons and circles as ``[lat, lon]``, a Survey complex item
  with its ``polygon``, plannedHomePosition);
- OpenStreetMap overpass-turbo GeoJSON (generator, copyright, timestamp, ``@id``, ``building``,
  ``height`` as "12", "12 m", "40 ft", ``building:levels``, plus a node that is not a building
  footprint) and JOSM GeoJSON;
- GPX 1.1 waypoints (metadata, ``ele``, ``name``, ``sym``);
- a GeoTIFF in UTM with a nodata value (rasterio).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from missionplan.core.scenario import Origin
from missionplan.world.geodesy import LocalFrame

CENTRE = (-35.2700, 149.1600)
"""(lat, lon) of the test area: Canberra, near ArduPilot's SITL home."""


def square_ll(half_m: float, centre=CENTRE, rot_deg: float = 0.0, n: int = 4) -> list[tuple[float, float]]:
    """A regular n-gon (lat, lon) around ``centre`` with circumradius ``half_m * sqrt(2)`` for n = 4."""
    frame = LocalFrame(Origin(centre[0], centre[1], 0.0))
    a = np.radians(rot_deg + 45.0 + np.arange(n) * 360.0 / n)
    r = half_m * np.sqrt(2.0)
    lat, lon = frame.to_geodetic(r * np.cos(a), r * np.sin(a))
    return list(zip(lat.tolist(), lon.tolist()))


def offset_ll(dx_m: float, dy_m: float, centre=CENTRE) -> tuple[float, float]:
    """(lat, lon) ``dx_m`` east and ``dy_m`` north of ``centre``."""
    frame = LocalFrame(Origin(centre[0], centre[1], 0.0))
    lat, lon = frame.to_geodetic(dx_m, dy_m)
    return float(lat), float(lon)


def _ring_lonlat(ring_ll, four: bool = False) -> list[list[float]]:
    pts = [[lon, lat, 0, 0] if four else [lon, lat] for lat, lon in ring_ll]
    return pts + [pts[0]]


def caltopo_geojson(path: Path, shapes: list[dict], markers: list[dict] = ()) -> Path:
    """A CalTopo/SARTopo export: ``shapes`` are {title, ring (lat, lon), cls ("Shape"|"Assignment"), props}."""
    feats = [{"geometry": None, "id": "f3a1c2d4-folder", "type": "Feature",
              "properties": {"visible": True, "title": "Search", "class": "Folder", "labelVisible": True}}]
    for i, s in enumerate(shapes):
        props = {"title": s["title"], "description": "", "folderId": "f3a1c2d4-folder",
                 "stroke-opacity": 1, "stroke": "#FF0000", "fill": "#FF0000", "stroke-width": 2,
                 "fill-opacity": 0.1, "gpstype": "TRACK", "class": s.get("cls", "Shape"),
                 "updated": 1717000000000 + i}
        if s.get("cls") == "Assignment":
            props.update(letter=s["title"], number="", resourceType="GROUND", status="DRAFT", priority="HIGH",
                         responsivePOD="MEDIUM", unresponsivePOD="LOW", cluePOD="LOW", teamSize=0)
        props.update(s.get("props", {}))
        feats.append({"geometry": {"type": "Polygon", "coordinates": [_ring_lonlat(s["ring"], four=True)]},
                      "id": f"shape-{i:04d}-7c2e", "type": "Feature", "properties": props})
    for i, m in enumerate(markers):
        lat, lon = m["at"]
        feats.append({"geometry": {"type": "Point", "coordinates": [lon, lat, 0, 0]}, "id": f"marker-{i}",
                      "type": "Feature", "properties": {"title": m["title"], "class": "Marker",
                                                        "marker-color": "FF0000", "marker-symbol": "point"}})
    path.write_text(json.dumps({"features": feats, "type": "FeatureCollection"}), encoding="utf-8")
    return path


def _kml_coords(ring_ll, closed: bool = True) -> str:
    pts = list(ring_ll) + ([ring_ll[0]] if closed else [])
    return "\n\t\t\t\t\t\t" + " ".join(f"{lon},{lat},0" for lat, lon in pts) + " \n\t\t\t\t\t"


def google_earth_kml(path: Path, name: str, ring_ll, *, line: bool = False, crlf: bool = False,
                     points: list[tuple[str, tuple[float, float]]] = ()) -> Path:
    """A Google Earth 'Save Place As' KML: a Polygon (or a closed LineString) and optional point placemarks."""
    if line:
        geom = (f"<LineString>\n\t\t\t<tessellate>1</tessellate>\n\t\t\t<coordinates>{_kml_coords(ring_ll)}"
                "</coordinates>\n\t\t</LineString>")
    else:
        geom = ("<Polygon>\n\t\t\t<tessellate>1</tessellate>\n\t\t\t<outerBoundaryIs>\n\t\t\t\t<LinearRing>\n"
                f"\t\t\t\t\t<coordinates>{_kml_coords(ring_ll)}</coordinates>\n\t\t\t\t</LinearRing>\n"
                "\t\t\t</outerBoundaryIs>\n\t\t</Polygon>")
    pts = "".join(f"\t<Placemark>\n\t\t<name>{n}</name>\n\t\t<styleUrl>#m_ylw-pushpin</styleUrl>\n\t\t<Point>\n"
                  f"\t\t\t<gx:drawOrder>1</gx:drawOrder>\n\t\t\t<coordinates>{lon},{lat},0</coordinates>\n"
                  "\t\t</Point>\n\t</Placemark>\n" for n, (lat, lon) in points)
    text = f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2" xmlns:kml="http://www.opengis.net/kml/2.2" xmlns:atom="http://www.w3.org/2005/Atom">
<Document>
\t<name>{name}.kml</name>
\t<StyleMap id="m_ylw-pushpin">
\t\t<Pair>
\t\t\t<key>normal</key>
\t\t\t<styleUrl>#s_ylw-pushpin</styleUrl>
\t\t</Pair>
\t</StyleMap>
\t<Style id="s_ylw-pushpin">
\t\t<LineStyle>
\t\t\t<color>ff0000ff</color>
\t\t\t<width>2</width>
\t\t</LineStyle>
\t\t<PolyStyle>
\t\t\t<fill>0</fill>
\t\t</PolyStyle>
\t</Style>
\t<Placemark>
\t\t<name>{name}</name>
\t\t<styleUrl>#m_ylw-pushpin</styleUrl>
\t\t{geom}
\t</Placemark>
{pts}</Document>
</kml>
"""
    data = text.replace("\n", "\r\n") if crlf else text
    path.write_bytes(data.encode("utf-8"))
    return path


def kmz(path: Path, kml_path: Path) -> Path:
    """A KMZ: a zip holding doc.kml (and, as Google Earth writes them, a files/ folder)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("doc.kml", kml_path.read_bytes())
        z.writestr("files/", b"")
    return path


def qgc_plan(path: Path, *, inclusion=None, exclusions=(), circles=(), survey=None, home=CENTRE) -> Path:
    """A QGroundControl .plan: geofence polygons/circles ([lat, lon]), an optional Survey polygon."""
    polygons = []
    if inclusion is not None:
        polygons.append({"inclusion": True, "polygon": [[lat, lon] for lat, lon in inclusion], "version": 1})
    polygons += [{"inclusion": False, "polygon": [[lat, lon] for lat, lon in ring], "version": 1}
                 for ring in exclusions]
    items = [{"AMSLAltAboveTerrain": None, "Altitude": 50, "AltitudeMode": 1, "autoContinue": True, "command": 22,
              "doJumpId": 1, "frame": 3, "params": [15, 0, 0, None, home[0], home[1], 50], "type": "SimpleItem"}]
    if survey is not None:
        items.append({"TransectStyleComplexItem": {"CameraCalc": {"AdjustedFootprintFrontal": 25,
                                                                   "DistanceToSurface": 50, "version": 1},
                                                    "Items": [], "VisualTransectPoints": [], "version": 1},
                      "angle": 0, "complexItemType": "survey", "entryLocation": 0,
                      "flyAlternateTransects": False, "polygon": [[lat, lon] for lat, lon in survey],
                      "splitConcavePolygons": False, "type": "ComplexItem", "version": 5})
    doc = {"fileType": "Plan",
           "geoFence": {"circles": [{"circle": {"center": [lat, lon], "radius": r}, "inclusion": False, "version": 1}
                                    for (lat, lon), r in circles],
                        "polygons": polygons, "version": 2},
           "groundStation": "QGroundControl",
           "mission": {"cruiseSpeed": 15, "firmwareType": 3, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
                       "items": items, "plannedHomePosition": [home[0], home[1], 584], "vehicleType": 2,
                       "version": 2},
           "rallyPoints": {"points": [], "version": 2}, "version": 1}
    path.write_text(json.dumps(doc, indent=4), encoding="utf-8")
    return path


def overpass_geojson(path: Path, buildings: list[tuple[list[tuple[float, float]], dict]], josm: bool = False) -> Path:
    """OSM buildings as overpass-turbo (or JOSM) exports them: (ring (lat, lon), tags) each."""
    feats = []
    for i, (ring, tags) in enumerate(buildings):
        props = dict(tags) if josm else {"@id": f"way/{4000 + i}", **tags}
        f = {"type": "Feature", "properties": props,
             "geometry": {"type": "Polygon", "coordinates": [_ring_lonlat(ring)]}}
        if not josm:
            f["id"] = f"way/{4000 + i}"
        feats.append(f)
    if not josm:  # overpass exports the nodes it was asked for too: a point is no footprint
        lat, lon = CENTRE
        feats.append({"type": "Feature", "properties": {"@id": "node/77", "entrance": "main"},
                      "geometry": {"type": "Point", "coordinates": [lon, lat]}, "id": "node/77"})
    doc = {"type": "FeatureCollection", "features": feats}
    if josm:
        doc = {"type": "FeatureCollection", "generator": "JOSM", "features": feats}
    else:
        doc = {"type": "FeatureCollection", "generator": "overpass-turbo",
               "copyright": "The data included in this document is from www.openstreetmap.org. The data is made "
                            "available under ODbL.", "timestamp": "2024-05-01T10:00:00Z", "features": feats}
    path.write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return path


def gpx_waypoints(path: Path, points: list[tuple[str, tuple[float, float]]]) -> Path:
    """GPX 1.1 waypoints as a GPS or a map app writes them."""
    wpts = "".join(f'  <wpt lat="{lat:.7f}" lon="{lon:.7f}">\n    <ele>584.0</ele>\n    <name>{n}</name>\n'
                   f"    <sym>Flag, Blue</sym>\n  </wpt>\n" for n, (lat, lon) in points)
    path.write_text('<?xml version="1.0" encoding="UTF-8" standalone="no" ?>\n'
                    '<gpx xmlns="http://www.topografix.com/GPX/1/1" creator="Garmin BaseCamp" version="1.1" '
                    'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
                    'xsi:schemaLocation="http://www.topografix.com/GPX/1/1 http://www.topografix.com/GPX/1/1/gpx.xsd">\n'
                    '  <metadata>\n    <time>2024-05-01T10:00:00Z</time>\n  </metadata>\n'
                    f"{wpts}</gpx>\n", encoding="utf-8")
    return path


def utm_geotiff(path: Path, values: np.ndarray, west_m: float, north_m: float, pixel_m: float,
                nodata: float | None = -9999.0, crs: str | None = "EPSG:32755") -> Path:
    """A GeoTIFF in UTM (zone 55S by default): ``values`` rows from the north, with a nodata value."""
    import rasterio
    from rasterio.transform import from_origin

    with rasterio.open(path, "w", driver="GTiff", width=values.shape[1], height=values.shape[0], count=1,
                       dtype="float32", crs=crs, transform=from_origin(west_m, north_m, pixel_m, pixel_m),
                       nodata=nodata) as dst:
        dst.write(values.astype(np.float32), 1)
    return path


def utm_of(lat: float, lon: float, epsg: int = 32755) -> tuple[float, float]:
    """(easting, northing) of a point in a UTM zone."""
    from pyproj import Transformer

    e, n = Transformer.from_crs("EPSG:4326", f"EPSG:{epsg}", always_xy=True).transform(lon, lat)
    return float(e), float(n)
