"""AP_Mission returns direction and cross-track params as flags (sitl/mavlink/ardupilot_profile.py): the simulated
autopilot stores them so, and verification accepts them (seen on real ArduCopter SITL: docs/ardupilot-sitl.md)."""

from __future__ import annotations

import time

import pytest

from sitl.mavlink.protocol import CMD_NAV_LAND, CMD_NAV_LOITER_TIME, MissionItem
from missionplan.export.missionset import load_mission_set
from sitl.mavlink.ardupilot_profile import returned_params
from sitl.mavlink.link import Link
from sitl.gcs.transfer import MissionClient
from sitl.gcs.verify import compare_items
from sitl.vehicle import SimFleet, VehicleConfig
from helpers.paths import ROOT

MISSIONS = ROOT / "missions" / "paper-scenario-1"


def test_flag_rules_follow_ap_mission():
    assert returned_params(CMD_NAV_LOITER_TIME, (30.0, 0.0, 0.0, 0.0)) == (30.0, 0.0, 1.0, 0.0)
    assert returned_params(CMD_NAV_LOITER_TIME, (30.0, 0.0, -0.5, 2.0)) == (30.0, 0.0, -1.0, 1.0)
    assert returned_params(CMD_NAV_LAND, (0.0, 0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0, 1.0)
    assert returned_params(CMD_NAV_LAND, (0.0, 0.0, 0.0, float("nan")))[3] == 1.0
    assert returned_params(16, (1.0, 2.0, 3.0, 4.0)) == (1.0, 2.0, 3.0, 4.0)


def test_verification_accepts_the_flags_but_not_other_changes():
    home = MissionItem(16, 0, x=1, y=1, z=0.0)
    sent = (home, MissionItem(CMD_NAV_LOITER_TIME, 3, 25.0, 0, 0, 0, 10, 10, 50.0),
            MissionItem(CMD_NAV_LAND, 3, x=10, y=10, z=0.0))
    as_ap = (home, MissionItem(CMD_NAV_LOITER_TIME, 3, 25.0, 0, 1.0, 0, 10, 10, 50.0),
             MissionItem(CMD_NAV_LAND, 3, 0, 0, 0, 1.0, 10, 10, 0.0))
    assert compare_items(sent, as_ap) == []
    assert compare_items(sent, sent) == []
    wrong = (home, MissionItem(CMD_NAV_LOITER_TIME, 3, 24.0, 0, 1.0, 0, 10, 10, 50.0), as_ap[2])
    assert compare_items(sent, wrong) == ["item 1: param1 24 != 25"]
    flipped = (home, MissionItem(CMD_NAV_LOITER_TIME, 3, 25.0, 0, -1.0, 0, 10, 10, 50.0), as_ap[2])
    assert compare_items(sent, flipped) == ["item 1: param3 -1 != 0"]


@pytest.mark.timeout(60)
def test_exported_mission_verifies_against_a_vehicle_that_stores_flags():
    vm = load_mission_set(MISSIONS).vehicles[0]
    cfg = VehicleConfig(sysid=vm.vehicle_id, home=(vm.home.lat, vm.home.lon, vm.home.z))
    with SimFleet([cfg], base_port=0, speedup=1, seed=3) as fleet:
        time.sleep(0.15)
        with Link(f"udpout:127.0.0.1:{fleet.vehicles[0].port}") as link:
            client = MissionClient(link.wait_vehicle(timeout=5))
            reports = client.upload_vehicle_mission(vm, verify=True)
        held = list(fleet.vehicles[0].mission)
    assert all(r.verified for r in reports), reports
    loiters = [it for it in held if it.command == CMD_NAV_LOITER_TIME]
    lands = [it for it in held if it.command == CMD_NAV_LAND]
    assert loiters and all(it.param3 == 1.0 for it in loiters)   # sent as 0
    assert lands and all(it.param4 == 1.0 for it in lands)
