"""The mission set as one KML 2.2 file for Google Earth (written with lxml; fastkml reads it back).

``Document`` with a style per vehicle and folders:

- **Tracks**: each vehicle's planned route as a 3D LineString (``altitudeMode`` relativeToGround:
  the missions fly at a height above home, which over flat ground is the height above it);
- **Fence**: the inclusion polygon and the exclusion zones (circles as 64-gons), clamped to ground;
- **Points**: each vehicle's home (launch), start cell and end cell;
- **Search area**: the scenario's ``[area] boundary`` (or the grid's box).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from lxml import etree

from missionplan.core.fileio import atomic_write_bytes
from missionplan.core.scenario import Scenario
from missionplan.export.fence import FenceZone
from missionplan.export.formats._route import mission_route
from missionplan.export.mission import VehicleMission
from missionplan.world.geodesy import LocalFrame

KML_NS = "http://www.opengis.net/kml/2.2"
TRACK_COLOURS = ("ff0000ff", "ff00a5ff", "ffff0000", "ff00c000", "ffff00ff", "ff00ffff", "ff808000", "ff8000ff")
"""KML colours (aabbggrr) given to the vehicles in turn."""
CIRCLE_SEGMENTS = 64


def _el(parent, tag: str, text: str | None = None, **attrs):
    e = etree.SubElement(parent, f"{{{KML_NS}}}{tag}", **attrs)
    if text is not None:
        e.text = text
    return e


def _coords(points) -> str:
    return "\n".join(f"{lon:.7f},{lat:.7f},{alt:.2f}" for lat, lon, alt in points)


def _styles(doc, n_vehicles: int) -> None:
    for k in range(n_vehicles):
        st = _el(doc, "Style", id=f"uav-{k}")
        ls = _el(st, "LineStyle")
        _el(ls, "color", TRACK_COLOURS[k % len(TRACK_COLOURS)])
        _el(ls, "width", "3")
    for sid, line, fill in (("inclusion", "ff00c000", None), ("exclusion", "ff0000ff", "660000ff"),
                            ("area", "ff00ff00", None)):
        st = _el(doc, "Style", id=sid)
        ls = _el(st, "LineStyle")
        _el(ls, "color", line)
        _el(ls, "width", "2")
        ps = _el(st, "PolyStyle")
        if fill:
            _el(ps, "color", fill)
        else:
            _el(ps, "fill", "0")


def _polygon(folder, name: str, style: str, ring_lat_lon) -> None:
    pm = _el(folder, "Placemark")
    _el(pm, "name", name)
    _el(pm, "styleUrl", f"#{style}")
    poly = _el(pm, "Polygon")
    _el(poly, "altitudeMode", "clampToGround")
    ring = list(ring_lat_lon) + [ring_lat_lon[0]]
    _el(_el(_el(poly, "outerBoundaryIs"), "LinearRing"), "coordinates", _coords([(a, o, 0.0) for a, o in ring]))


def _point(folder, name: str, lat: float, lon: float) -> None:
    pm = _el(folder, "Placemark")
    _el(pm, "name", name)
    _el(_el(pm, "Point"), "coordinates", f"{lon:.7f},{lat:.7f},0")


def _track(folder, name: str, style: str, points) -> None:
    pm = _el(folder, "Placemark")
    _el(pm, "name", name)
    _el(pm, "styleUrl", f"#{style}")
    ls = _el(pm, "LineString")
    _el(ls, "tessellate", "1")
    _el(ls, "altitudeMode", "relativeToGround")
    _el(ls, "coordinates", _coords(points))


def _zone_ring(z: FenceZone, frame: LocalFrame) -> list[tuple[float, float]]:
    if z.kind == "circle":
        a = np.linspace(0.0, 2 * math.pi, CIRCLE_SEGMENTS, endpoint=False)
        pts = np.column_stack([z.center_m[0] + z.radius_m * np.cos(a), z.center_m[1] + z.radius_m * np.sin(a)])
    else:
        pts = np.asarray(z.vertices_m, dtype=float)
    lat, lon = frame.to_geodetic(pts[:, 0], pts[:, 1])
    return list(zip(lat.tolist(), lon.tolist()))


def mission_set_kml(scenario: Scenario, missions: list[VehicleMission], zones: list[FenceZone], frame: LocalFrame,
                    title: str) -> bytes:
    """The KML document of a mission set (module doc), UTF-8 bytes."""
    root = etree.Element(f"{{{KML_NS}}}kml", nsmap={None: KML_NS})
    doc = _el(root, "Document")
    _el(doc, "name", title)
    _styles(doc, len(missions))
    tracks = _el(doc, "Folder")
    _el(tracks, "name", "Tracks")
    points = _el(doc, "Folder")
    _el(points, "name", "Points")
    for k, vm in enumerate(missions):
        route = mission_route(vm)
        _track(tracks, f"UAV {vm.vehicle_id}", f"uav-{k}", [(lat, lon, rel) for lat, lon, rel, _ in route])
        by_seq = {seq: (lat, lon) for lat, lon, _, seq in route}
        first, last = vm.search_seq or (route[1][3], route[-1][3])
        for label, seq in (("home", 0), ("start", first), ("end", last)):
            if seq in by_seq:
                _point(points, f"UAV {vm.vehicle_id} {label}", *by_seq[seq])
    fence = _el(doc, "Folder")
    _el(fence, "name", "Fence")
    for i, z in enumerate(zones):
        name = "inclusion" if z.inclusion else "exclusion: " + ", ".join(z.sources or (f"zone {i}",))
        _polygon(fence, name, "inclusion" if z.inclusion else "exclusion", _zone_ring(z, frame))
    area = _el(doc, "Folder")
    _el(area, "name", "Search area")
    if scenario.area.boundary is not None:
        for ring in scenario.area.boundary:
            _polygon(area, scenario.name, "area", [(lat, lon) for lon, lat in ring])
    else:
        w, h = scenario.area.extent_m
        lat, lon = frame.to_geodetic(np.array([0.0, w, w, 0.0]), np.array([0.0, 0.0, h, h]))
        _polygon(area, scenario.name, "area", list(zip(lat.tolist(), lon.tolist())))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def write_kml(data: bytes, path: str | Path) -> Path:
    """Write KML bytes atomically."""
    return atomic_write_bytes(path, data)
