"""MAVSDK as an outside client reads our .plan and .waypoints files (issue 4, Show: files for GCS tools).

MAVSDK's mission_raw importers (the C++ library's QGroundControl and Mission
Planner parsers) need a discovered ArduPilot system: a pymavlink heartbeat
source on a real UDP socket on 127.0.0.1 provides one.
"""

from __future__ import annotations

import socket
import threading

import pytest

from helpers.mission_helpers import walk_plan
from missionplan.export.build import MissionBuilder, MissionOptions
from missionplan.export.formats import write_qgc_plan, write_wpl
from missionplan.core.scenario import load_scenario

mavsdk = pytest.importorskip("mavsdk")

HEARTBEAT_PERIOD_S = 0.1
DISCOVERY_TIMEOUT_S = 10.0
FILE_FRAME = {6: 3, 5: 0}


@pytest.fixture(scope="module")
def mission_raw():
    from mavsdk import Configuration, Mavsdk
    from mavsdk.component_type import ComponentType
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw
    from pymavlink.dialects.v20 import ardupilotmega as mav

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    stop = threading.Event()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)

    def beat():
        while not stop.is_set():
            tx.sendto(link.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
                      .pack(link), ("127.0.0.1", port))
            stop.wait(HEARTBEAT_PERIOD_S)

    th = threading.Thread(target=beat, daemon=True)
    th.start()
    try:
        system = sdk.first_autopilot(DISCOVERY_TIMEOUT_S)
        if system is None:
            pytest.fail("MAVSDK did not discover the heartbeat source")
        yield MissionRaw(system)
    finally:
        stop.set()
        th.join(2.0)
        tx.close()
        sdk.destroy()


@pytest.fixture(scope="module")
def missions():
    from conftest import MISSIONS
    sc = load_scenario(MISSIONS / "paper-scenario-1.toml")
    plan = walk_plan(sc, steps=90, seed=31)
    return MissionBuilder(MissionOptions(finish="rtl")).build(plan, sc).missions_


def same(theirs, ours, frame):
    assert theirs.command == ours.command and theirs.frame == frame
    assert (theirs.x, theirs.y) == (ours.x, ours.y)
    assert (theirs.param1, theirs.param2, theirs.param3, theirs.param4) == pytest.approx(ours.params, rel=1e-6)
    assert theirs.z == pytest.approx(ours.z, rel=1e-6) and theirs.autocontinue == ours.autocontinue
    assert theirs.mission_type == ours.mission_type


@pytest.mark.timeout(60)
def test_mavsdk_imports_our_qgc_plan(mission_raw, missions, tmp_path):
    for vm in missions:
        path = write_qgc_plan(vm, tmp_path / f"vehicle-{vm.vehicle_id}.plan")
        data = mission_raw.import_qgroundcontrol_mission(str(path))
        items = data.mission_items
        assert len(items) == len(vm.mission)  # MAVSDK puts plannedHomePosition at seq 0 for ArduPilot
        assert (items[0].x, items[0].y, items[0].z) == (vm.home.x, vm.home.y, pytest.approx(vm.home.z))
        for seq in range(1, len(vm.mission)):
            assert items[seq].seq == seq
            same(items[seq], vm.mission[seq], FILE_FRAME.get(vm.mission[seq].frame, vm.mission[seq].frame))
        assert len(data.geofence_items) == len(vm.fence)
        for theirs, ours in zip(data.geofence_items, vm.fence):
            same(theirs, ours, ours.frame)
        assert len(data.rally_items) == len(vm.rally)
        for theirs, ours in zip(data.rally_items, vm.rally):
            same(theirs, ours, ours.frame)


@pytest.mark.timeout(60)
def test_mavsdk_imports_our_waypoints(mission_raw, missions, tmp_path):
    vm = missions[0]
    path = write_wpl(vm, tmp_path / "vehicle.waypoints")
    items = mission_raw.import_mission_planner_mission(str(path)).mission_items
    # MAVSDK reads every line as an item and, for ArduPilot, inserts its own home before them
    assert len(items) == len(vm.mission) + 1
    for seq, ours in enumerate(vm.mission):
        same(items[seq + 1], ours, ours.frame if seq == 0 else FILE_FRAME.get(ours.frame, ours.frame))
