"""GCS files (issue 4, Build 5): .waypoints through pymavlink's MAVWPLoader, .plan round trip, GeoJSON."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
from pymavlink import mavwp

from helpers.mission_helpers import walk_plan
from missionplan.core.errors import InputError
from missionplan.export.build import MissionBuilder, MissionOptions
from missionplan.export.formats import mission_set_geojson, plan_document, read_qgc_plan, read_wpl, write_qgc_plan, write_wpl
from missionplan.export.formats.wpl import wpl_text
from sitl.mavlink.protocol import CMD_NAV_WAYPOINT, MissionItem
from missionplan.core.scenario import load_scenario
from helpers.paths import DATA

RECORDED_WPL = DATA / "grid-flight-mission-v1.waypoints"   # the mission ArduCopter SITL flew (tests/data)
FILE_FRAME = {6: 3, 5: 0}


@pytest.fixture(scope="module")
def built():
    from conftest import MISSIONS
    sc = load_scenario(MISSIONS / "paper-scenario-1.toml")
    plan = walk_plan(sc, steps=120, seed=11)
    return sc, plan, MissionBuilder(MissionOptions()).build(plan, sc)


@pytest.fixture(scope="module")
def built_amsl():
    from conftest import MISSIONS
    sc = load_scenario(MISSIONS / "paper-scenario-2.toml")
    plan = walk_plan(sc, steps=60, seed=12)
    homes = {v.id: (sc.area.origin.lat + 0.001 * v.id, sc.area.origin.lon + 0.001, 590.0) for v in sc.vehicles}
    return sc, plan, MissionBuilder(MissionOptions(homes=homes, finish="rtl", start_at="12:00:00")).build(plan, sc)


@pytest.mark.parametrize("which", ["built", "built_amsl"])
def test_waypoints_load_in_mavwp_item_for_item(which, request, tmp_path):
    _, _, b = request.getfixturevalue(which)
    for vm in b.missions_:
        path = write_wpl(vm, tmp_path / f"v{vm.vehicle_id}.waypoints")
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(path)) == len(vm.mission)
        for seq, it in enumerate(vm.mission):
            w = loader.wp(seq)
            assert w.seq == seq and w.command == it.command and w.autocontinue == it.autocontinue
            assert w.frame == (it.frame if seq == 0 else FILE_FRAME.get(it.frame, it.frame))
            assert w.current == (1 if seq == 0 else 0)
            assert (w.param1, w.param2, w.param3, w.param4) == pytest.approx(it.params, abs=1e-8)
            if it.frame in (0, 3, 5, 6):  # MAVProxy's wp_to_mission_item_int truncates: exact all the same
                assert int(w.x * 1e7) == round(w.x * 1e7) == it.x and int(w.y * 1e7) == round(w.y * 1e7) == it.y
            assert w.z == pytest.approx(it.z, abs=1e-6)
        # tab separated, 12 columns, 8 decimals on lat/lon
        lines = path.read_text().splitlines()
        assert lines[0] == "QGC WPL 110" and "" not in lines
        # the take-off's copy for QGroundControl <= 5.0, a comment line to pymavlink, then the take-off
        assert lines[2].startswith("#") and lines[2].split("\t")[1:] == lines[3].split("\t")[1:]
        assert lines[3].split("\t")[:4] == ["1", "0", str(FILE_FRAME[vm.mission[1].frame]), "22"]
        cols = lines[3].split("\t")
        assert len(cols) == 12 and len(cols[8].split(".")[1]) >= 7 and len(cols[9].split(".")[1]) >= 7
        # and our reader gives back exactly the mission
        assert read_wpl(path) == vm.mission


def test_reads_the_recorded_ardupilot_mission():
    items = read_wpl(RECORDED_WPL)
    assert len(items) == 422 and items[0].command == CMD_NAV_WAYPOINT and items[0].frame == 0
    assert items[2].frame == 6 and items[3].command == 178 and items[3].param2 == pytest.approx(14.142)
    assert items[2].x == -353612329 and items[2].y == 1491710065
    loader = mavwp.MAVWPLoader()
    loader.load(str(RECORDED_WPL))
    assert [w.command for w in loader.wpoints] == [it.command for it in items]


@pytest.mark.parametrize("which", ["built", "built_amsl"])
def test_plan_round_trip(which, request, tmp_path):
    _, _, b = request.getfixturevalue(which)
    for vm in b.missions_:
        path = write_qgc_plan(vm, tmp_path / f"v{vm.vehicle_id}.plan")
        back = read_qgc_plan(path, vehicle_id=vm.vehicle_id)
        assert back.mission == vm.mission
        assert back.fence == vm.fence and back.rally == vm.rally
        assert back.vehicle_type == vm.vehicle_type and back.cruise_speed_m_s == round(vm.cruise_speed_m_s)


def test_plan_fields_exact(built):
    _, _, b = built
    vm = b.missions_[0]
    doc = plan_document(vm)
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and isinstance(doc["groundStation"], str)
    m = doc["mission"]
    assert m["firmwareType"] == 3 and m["vehicleType"] == 2 and m["version"] == 2
    # Mission Planner's classes: int fields need JSON integers (10, not 10.0)
    assert type(m["cruiseSpeed"]) is type(m["hoverSpeed"]) is int and m["cruiseSpeed"] == round(vm.cruise_speed_m_s)
    assert all(type(m[k]) is int for k in ("firmwareType", "vehicleType", "version"))
    lat, lon, alt = m["plannedHomePosition"]
    # nudged a tenth of a unit away from zero: truncating readers (QGC, MP, MAVProxy) get the int value
    assert (int(lat * 1e7), int(lon * 1e7), alt) == (vm.home.x, vm.home.y, vm.home.z)
    assert (round(lat * 1e7), round(lon * 1e7)) == (vm.home.x, vm.home.y)
    assert len(m["items"]) == len(vm.mission) - 1
    for seq, item in enumerate(m["items"], start=1):
        assert item["type"] == "SimpleItem" and item["doJumpId"] == seq and isinstance(item["autoContinue"], bool)
        assert type(item["command"]) is type(item["frame"]) is type(item["doJumpId"]) is int
        assert len(item["params"]) == 7 and item["command"] == vm.mission[seq].command
        if vm.mission[seq].command == CMD_NAV_WAYPOINT:
            assert item["frame"] == 3 and item["AltitudeMode"] == 1
            assert item["AMSLAltAboveTerrain"] == item["Altitude"]  # a number: QGC master refuses null
            assert item["Altitude"] == item["params"][6] == vm.mission[seq].z
    g = doc["geoFence"]
    assert g["version"] == 2 and set(g) >= {"polygons", "circles"}
    assert g["polygons"][0]["inclusion"] is True and g["polygons"][0]["version"] == 1
    assert all(len(p) == 2 for p in g["polygons"][0]["polygon"])
    for c in g["circles"]:
        assert c["inclusion"] is False and set(c["circle"]) == {"center", "radius"} and c["version"] == 1
    assert doc["rallyPoints"]["version"] == 2 and len(doc["rallyPoints"]["points"][0]) == 3
    json.dumps(doc, allow_nan=False)
    pd = plan_document(replace(vm, vehicle_type="plane"))
    assert pd["mission"]["vehicleType"] == 1


def test_nan_params_are_null_and_back(tmp_path, built):
    _, _, b = built
    vm = b.missions_[0]
    odd = MissionItem(CMD_NAV_WAYPOINT, 6, param4=math.nan, x=vm.mission[4].x, y=vm.mission[4].y, z=100.0)
    vm2 = replace(vm, mission=vm.mission[:5] + (odd,) + vm.mission[5:])
    path = write_qgc_plan(vm2, tmp_path / "n.plan")
    doc = json.loads(path.read_text())
    assert doc["mission"]["items"][4]["params"][3] is None
    back = read_qgc_plan(path).mission[5]
    assert math.isnan(back.param4) and back.x == odd.x


def test_bad_files_name_file_and_field(tmp_path, built):
    _, _, b = built
    vm = b.missions_[0]
    path = write_qgc_plan(vm, tmp_path / "a.plan")
    doc = json.loads(path.read_text())
    del doc["mission"]["plannedHomePosition"]
    (tmp_path / "b.plan").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"b\.plan: mission\.plannedHomePosition: missing"):
        read_qgc_plan(tmp_path / "b.plan")
    doc = json.loads(path.read_text())
    doc["mission"]["items"][3]["params"] = [0, 0]
    (tmp_path / "c.plan").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"c\.plan: mission\.items\[3\]\.params: must hold 7"):
        read_qgc_plan(tmp_path / "c.plan")
    doc = json.loads(path.read_text())
    doc["geoFence"]["version"] = 1
    (tmp_path / "d.plan").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"geoFence\.version"):
        read_qgc_plan(tmp_path / "d.plan")
    (tmp_path / "e.plan").write_text("{not json")
    with pytest.raises(InputError, match=r"e\.plan: not valid JSON"):
        read_qgc_plan(tmp_path / "e.plan")
    text = wpl_text(vm).splitlines()
    text[3] = "\t".join(text[3].split("\t")[:11])
    (tmp_path / "f.waypoints").write_text("\n".join(text))
    with pytest.raises(InputError, match=r"f\.waypoints: line 4: has 11 columns"):
        read_wpl(tmp_path / "f.waypoints")
    (tmp_path / "g.waypoints").write_text("QGC WPL 100\n")
    with pytest.raises(InputError, match=r"g\.waypoints: line 1"):
        read_wpl(tmp_path / "g.waypoints")


def test_geojson(built):
    sc, plan, b = built
    plan = replace(plan, extra={"subregions": [{"cells": [[1, 1], [1, 2]], "weight": 0.4},
                                               {"mean_m": [900.0, 900.0], "semi_axes_m": [300.0, 100.0], "angle_deg": 30.0, "cells": 12},
                                               {"mean_m": [600.0, 900.0], "cov_m2": [[4e4, 0], [0, 1e4]]}]})
    doc = mission_set_geojson(plan, sc, b.missions_, b.zones_, b.frame_)
    assert doc["type"] == "FeatureCollection"
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    for k in ("area", "building", "fence", "search-path", "mission-route", "rally", "subregion"):
        assert k in kinds
    assert kinds.count("search-path") == len(plan.vehicles) and kinds.count("subregion") == 3
    for f in doc["features"]:
        g = f["geometry"]
        if g["type"] == "Polygon":
            ring = g["coordinates"][0]
            assert ring[0] == ring[-1] and len(ring) >= 4
            lon, lat = ring[0]
            assert 149.0 < lon < 149.3 and -35.4 < lat < -35.3  # RFC 7946: [lon, lat]
    path = next(f for f in doc["features"] if f["properties"]["kind"] == "search-path")
    assert len(path["geometry"]["coordinates"]) == plan.steps
    json.dumps(doc, allow_nan=False)
