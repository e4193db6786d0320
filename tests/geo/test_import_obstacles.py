"""Buildings, no-fly zones, launch and landing points and the endurance (issue 16, Build 1, Show)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers.geo_files import (CENTRE, google_earth_kml, gpx_waypoints, offset_ll, overpass_geojson, qgc_plan,
                               square_ll)
from missionplan.core.scenario import load_scenario
from missionplan.export.options import VEHICLE_MODELS, landing_s, pre_search_s
from missionplan.geo.importer import ImportOptions, import_scenario
from missionplan.world.geodesy import LocalFrame
from missionplan.world.grid import Grid


def _area(tmp_path, half_m=800.0):
    return str(google_earth_kml(tmp_path / "area.kml", "area", square_ll(half_m)))


def _house(dx, dy, half=8.0):
    return square_ll(half, centre=offset_ll(dx, dy), rot_deg=15.0)


def test_osm_heights_levels_and_defaults_with_one_warning(tmp_path):
    osm = overpass_geojson(tmp_path / "export.geojson", [
        (_house(-300, 0), {"building": "yes", "height": "12"}),
        (_house(-200, 0), {"building": "house", "height": "12 m"}),
        (_house(-100, 0), {"building": "yes", "height": "40 ft"}),
        (_house(0, 200), {"building": "apartments", "building:levels": "3"}),
        (_house(100, 200), {"building": "shed"}),
        (_house(200, -300, 20.0), {"building": "tower", "height": "85"}),
    ])
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=25.0, steps=20, vehicles=1,
                                      buildings=(str(osm),)))
    heights = [b["height_m"] for b in r.doc["buildings"]]
    assert heights == pytest.approx([12.0, 12.0, 12.19, 9.0, 10.0, 85.0])  # 40 ft, to the centimetre
    assert all(b["shape"] == "polygon" and len(b["vertices_m"]) == 4 for b in r.doc["buildings"])
    notes = [w for w in r.warnings if "export.geojson" in w]
    assert notes == [f"{osm}: 6 buildings: 4 with a height tag, 1 from building:levels x 3 m, 1 at the default "
                     "10 m (no height or levels); skipped 1 not a polygon"]
    assert "(1 at or above 60 m: no-fly)" in r.summary[1]


def test_josm_buildings_tall_ones_block_low_ones_occlude(tmp_path):
    josm = overpass_geojson(tmp_path / "josm.geojson", [
        (_house(0, 0, 30.0), {"building": "yes", "height": "70"}),
        (_house(250, 0, 30.0), {"building": "yes", "building:levels": "4"})], josm=True)
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=20.0, steps=20, vehicles=1,
                                      buildings=(str(josm),), fov_radius_m=80.0))
    sc = load_scenario(r.write(tmp_path / "s.toml"))
    g = Grid.from_scenario(sc)
    assert g.nofly[g.low].sum() == 0 and g.low.sum() > 0 and (g.nofly & sc.area.mask).sum() > 0
    # the tall footprint is X^R, the low one X^D (g = 0), and looks through the tall one are cut (Eq. 3)
    assert np.all(g.detect[g.low] == 0)
    assert [w for w in r.warnings if "josm.geojson" in w] == [
        f"{josm}: 2 buildings: 1 with a height tag, 1 from building:levels x 3 m, 0 at the default 10 m "
        "(no height or levels)"]


def test_nofly_zones_from_a_qgc_plan_and_a_ceiling_below_the_flight(tmp_path):
    plan = qgc_plan(tmp_path / "zones.plan", inclusion=square_ll(900.0),
                    exclusions=[square_ll(100.0, centre=offset_ll(-300.0, 300.0))],
                    circles=[(offset_ll(300.0, -300.0), 120.0)])
    low = google_earth_kml(tmp_path / "low.kml", "power line", square_ll(80.0, centre=offset_ll(300, 300)))
    from helpers.geo_files import caltopo_geojson

    capped = caltopo_geojson(tmp_path / "capped.json", [
        {"title": "heliport", "ring": square_ll(60.0, centre=offset_ll(-300, -300)), "props": {"ceiling": "40 m"}}])
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=25.0, steps=20, vehicles=1,
                                      nofly=(str(plan), str(low), str(capped))))
    zones = r.doc["nofly"]
    assert [("vertices_m" in z, z.get("radius_m")) for z in zones] == [(True, None), (False, 120.0), (True, None),
                                                                         (True, None)]
    assert zones[3]["ceiling_m"] == 40.0
    assert [w for w in r.warnings if "heliport" in w] == [
        f'{capped}: features[1] "heliport": its ceiling 40 m lies below the flight altitude 60 m: the zone does '
        "not block the flight"]
    sc = load_scenario(r.write(tmp_path / "s.toml"))
    g = Grid.from_scenario(sc)
    frame = LocalFrame(sc.area.origin)
    for (dx, dy), blocked in (((-300, 300), True), ((300, -300), True), ((300, 300), True), ((-300, -300), False)):
        x, y = frame.to_local(*offset_ll(dx, dy))
        cell = sc.area.cell_of((float(x), float(y)))
        assert g.nofly[cell] == blocked, (dx, dy)
        assert g.detect[cell] > 0  # airspace, not a building: the ground there can still be seen


def test_launch_points_from_gpx_each_vehicle_its_own_and_a_blocked_one_moved(tmp_path):
    tower = overpass_geojson(tmp_path / "b.geojson", [(_house(200, 0, 40.0), {"building": "yes", "height": "90"})])
    gpx = gpx_waypoints(tmp_path / "launch.gpx", [("L1", offset_ll(-400, -400)), ("L2", offset_ll(200, 0)),
                                                  ("L3", offset_ll(400, 400))])
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=25.0, steps=20, vehicles=3,
                                      buildings=(str(tower),), launch=(str(gpx),)))
    moved = [w for w in r.warnings if "blocked cell" in w]
    assert len(moved) == 2 and all('wpt[1] "L2"' in w for w in moved)  # as launch point and as landing point
    assert "launch point" in moved[0] and "vehicle 2 start at" in moved[0]
    assert "land point" in moved[1] and "vehicle 2 end at" in moved[1]
    sc = load_scenario(r.write(tmp_path / "s.toml"))
    frame = LocalFrame(sc.area.origin)
    for v, (dx, dy) in zip(sc.vehicles, [(-400, -400), (200, 0), (400, 400)]):
        x, y = frame.to_local(*offset_ll(dx, dy))
        d = math.hypot(v.start_m[0] - float(x), v.start_m[1] - float(y))
        assert d < (70.0 if dx == 200 else 18.0)  # its own cell, or the nearest free one beside the tower
        assert v.launch == pytest.approx(offset_ll(dx, dy)) and v.land == v.launch  # lands where it launched
        assert v.end_m == v.start_m


def test_vehicles_sharing_a_launch_point_start_in_distinct_cells(tmp_path):
    lat, lon = offset_ll(-100, -100)
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=25.0, steps=20, vehicles=4,
                                      launch=(f"{lat},{lon}",)))
    cells = [tuple(np.floor(np.asarray(v["start_m"]) / 25.0).astype(int)) for v in r.doc["vehicles"]]
    assert len(set(cells)) == 4
    assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) >= 2 for a in cells for b in cells if a != b)
    assert all(v["launch"] == {"lat": round(lat, 9), "lon": round(lon, 9)} for v in r.doc["vehicles"])


def test_endurance_minus_the_exporters_climb_transit_and_landing(tmp_path):
    launch = offset_ll(0.0, -1000.0)  # 200 m outside the area's southern edge
    land = offset_ll(0.0, 1100.0)
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=25.0, endurance_s=25 * 60.0,
                                      vehicles=2, altitude_m=50.0, speed_m_s=8.0, launch=(f"{launch[0]},{launch[1]}",),
                                      land=(f"{land[0]},{land[1]}",)))
    sc = load_scenario(r.write(tmp_path / "s.toml"))
    frame = LocalFrame(sc.area.origin)
    model = VEHICLE_MODELS["copter"]
    lx, ly = frame.to_local(*launch)
    nx, ny = frame.to_local(*land)
    pre = max(pre_search_s(model, 50.0, math.hypot(v.start_m[0] - float(lx), v.start_m[1] - float(ly)), 8.0)
              for v in sc.vehicles)
    post = max(landing_s(model, 50.0, math.hypot(v.end_m[0] - float(nx), v.end_m[1] - float(ny)), 8.0)
               for v in sc.vehicles)
    step = 25.0 / 8.0
    assert sc.flight.steps == math.floor((25 * 60.0 - pre - 10.0 - post) / step) + 1
    assert "25 min endurance less" in r.summary[2]


def test_the_ring_point_may_be_a_placemark_file(tmp_path):
    kml = google_earth_kml(tmp_path / "lkp.kml", "area", square_ll(800.0), points=[("LKP", CENTRE)])
    from missionplan.geo.prior import PriorSpec

    r = import_scenario(ImportOptions(areas=(str(kml),), cell_size_m=50.0, steps=20, vehicles=1,
                                      priors=(PriorSpec("point", f"{kml}#LKP", rings_m=(100, 200, 300, 400)),)))
    assert abs(r.target.sum() - 1.0) < 1e-9 and "ring model around -35.270000, 149.160000" in r.summary[3]
