"""One GPX 1.1 file per vehicle (gpxpy), for CalTopo/SARTopo, Garmin BaseCamp and every map app.

Each holds the vehicle's planned route as a track (``trk``: home, take-off, start cell, every
turn, end cell, landing; ``ele`` the height above home plus ``home_alt_amsl_m``) and waypoints
(``wpt``) at home, the start cell and the end cell. :func:`track_gpx` writes a flown track the
same way (the flight report's tracks).
"""

from __future__ import annotations

import datetime
from pathlib import Path

import gpxpy
import gpxpy.gpx

from missionplan.core.fileio import atomic_write_text
from missionplan.export.formats._route import mission_route
from missionplan.export.mission import VehicleMission

CREATOR = "missionplan"


def mission_gpx(vm: VehicleMission, name: str) -> str:
    """The GPX text of one vehicle's mission (module doc)."""
    gpx = gpxpy.gpx.GPX()
    gpx.creator = CREATOR
    gpx.name = f"{name}: UAV {vm.vehicle_id}"
    route = mission_route(vm)
    home_alt = vm.home.z
    trk = gpxpy.gpx.GPXTrack(name=f"UAV {vm.vehicle_id} planned")
    seg = gpxpy.gpx.GPXTrackSegment()
    seg.points.extend(gpxpy.gpx.GPXTrackPoint(lat, lon, elevation=round(home_alt + rel, 2)) for lat, lon, rel, _ in route)
    trk.segments.append(seg)
    gpx.tracks.append(trk)
    first, last = vm.search_seq or (route[1][3], route[-1][3])
    by_seq = {seq: (lat, lon, rel) for lat, lon, rel, seq in route}
    for label, seq in (("home", 0), ("start", first), ("end", last)):
        if seq in by_seq:
            lat, lon, rel = by_seq[seq]
            gpx.waypoints.append(gpxpy.gpx.GPXWaypoint(lat, lon, elevation=round(home_alt + rel, 2),
                                                       name=f"UAV {vm.vehicle_id} {label}"))
    return gpx.to_xml(version="1.1")


def track_gpx(name: str, tracks: dict[int, tuple[list[float], list[float], list[float], list[float]]],
              start_utc: datetime.datetime | None = None) -> str:
    """GPX text of flown tracks: {vehicle id: (t_s, lat, lon, alt AMSL)}; times from ``start_utc`` when given."""
    gpx = gpxpy.gpx.GPX()
    gpx.creator = CREATOR
    gpx.name = name
    for vid, (t, lat, lon, alt) in tracks.items():
        trk = gpxpy.gpx.GPXTrack(name=f"UAV {vid} flown")
        seg = gpxpy.gpx.GPXTrackSegment()
        for ti, a, o, z in zip(t, lat, lon, alt):
            when = None if start_utc is None else start_utc + datetime.timedelta(seconds=float(ti))
            seg.points.append(gpxpy.gpx.GPXTrackPoint(float(a), float(o), elevation=round(float(z), 2), time=when))
        trk.segments.append(seg)
        gpx.tracks.append(trk)
    return gpx.to_xml(version="1.1")


def write_gpx(text: str, path: str | Path) -> Path:
    """Write GPX text atomically."""
    return atomic_write_text(path, text)
