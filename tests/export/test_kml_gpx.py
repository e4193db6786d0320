"""Back to the team's map (issue 16, Build 2): the mission set's KML reads back in fastkml (Google Earth's
format) with 3D tracks, the fence polygons and the start/end placemarks; the GPX files in gpxpy."""

from __future__ import annotations

import json

import gpxpy
import numpy as np
import pytest
import shapely
from fastkml import kml

from helpers.geo_files import google_earth_kml, overpass_geojson, offset_ll, square_ll
from missionplan.core.scenario import load_scenario
from missionplan.export.build import MissionOptions
from missionplan.export.missionset import export_mission_set
from missionplan.geo.importer import ImportOptions, import_scenario
from missionplan.planning.make import make_plan


@pytest.fixture(scope="module")
def mission_set(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kml")
    area = google_earth_kml(tmp / "area.kml", "area", square_ll(500.0, rot_deg=5.0, n=6))
    tower = overpass_geojson(tmp / "b.geojson", [(square_ll(20.0, centre=offset_ll(150, 100)),
                                                  {"building": "yes", "height": "80"})])
    launch = offset_ll(0.0, -700.0)
    r = import_scenario(ImportOptions(areas=(str(area),), cell_size_m=50.0, steps=40, vehicles=2,
                                      buildings=(str(tower),), launch=(f"{launch[0]},{launch[1]}",)))
    sc = load_scenario(r.write(tmp / "s.toml"))
    plan = make_plan(sc, method="rhc", steps=40)
    ms = export_mission_set(plan, sc, tmp / "ms", MissionOptions(timing="arrival"))
    return sc, plan, ms, tmp / "ms"


def _features(node):
    for f in getattr(node, "features", None) or []:
        yield f
        yield from _features(f)


def test_the_kml_reads_back_with_tracks_fence_and_points(mission_set):
    sc, plan, ms, d = mission_set
    manifest = json.loads((d / "missions.json").read_text())
    assert manifest["kml"] == "search.kml"
    doc = kml.KML.from_string((d / "search.kml").read_bytes())
    marks = {f.name: f for f in _features(doc) if type(f).__name__ == "Placemark"}
    for vm in ms.vehicles:
        track = marks[f"UAV {vm.vehicle_id}"].geometry
        coords = np.asarray(track.coords)
        assert coords.shape[1] == 3  # lon, lat, height: a 3D track
        assert coords[0, 2] == 0.0 and coords[:, 2].max() == pytest.approx(sc.flight.altitude_m)
        assert (coords[0, 1], coords[0, 0]) == pytest.approx((vm.home.x / 1e7, vm.home.y / 1e7))
        for label in ("home", "start", "end"):
            assert marks[f"UAV {vm.vehicle_id} {label}"].geometry.geom_type == "Point"
    inclusion = marks["inclusion"].geometry
    fence = [it for it in ms.vehicles[0].fence if it.command == 5001]
    assert len(inclusion.exterior.coords) - 1 == len(fence)
    assert np.allclose(np.asarray(inclusion.exterior.coords)[:-1, :2],
                       [[it.y / 1e7, it.x / 1e7] for it in fence], atol=2e-7)
    assert any(name.startswith("exclusion: building[0]") for name in marks)
    area = shapely.Polygon(np.asarray(marks[sc.name].geometry.exterior.coords)[:, :2])
    assert area.equals_exact(shapely.Polygon(sc.area.boundary[0]), 1e-7)


def test_one_gpx_per_vehicle_with_its_track_and_points(mission_set):
    sc, plan, ms, d = mission_set
    manifest = json.loads((d / "missions.json").read_text())
    for v, vm in zip(manifest["vehicles"], ms.vehicles):
        gpx = gpxpy.parse((d / v["gpx_file"]).read_text())
        pts = gpx.tracks[0].segments[0].points
        route = [it for it in vm.mission if it.x or it.y]
        assert len(pts) == len(route)  # home, take-off, start, every turn, end, landing
        assert (pts[0].latitude, pts[0].longitude) == pytest.approx((vm.home.x / 1e7, vm.home.y / 1e7))
        assert max(p.elevation for p in pts) == pytest.approx(sc.area.origin.alt_amsl_m + sc.flight.altitude_m)
        assert [w.name for w in gpx.waypoints] == [f"UAV {vm.vehicle_id} {k}" for k in ("home", "start", "end")]
