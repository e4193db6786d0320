"""Commands and mission control of the simulated autopilot: COMMAND_INT, set current, DO_JUMP, params, GCS failsafe."""

from __future__ import annotations

import math
import time

import pytest

from sitl.mavlink.protocol import (CMD_DO_REPOSITION, CMD_NAV_TAKEOFF, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT,
                                   MissionItem, deg_to_int)
from sitl.vehicle import SimFleet
from sitl.vehicle.offline import fly

from helpers.sim_missions import ALT, HOME, home_item, path_items, started, wait_until


def test_do_jump_repeats_a_leg():
    wps = path_items([(0.0, 100.0), (180.0, 100.0)])
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + wps + [MissionItem(177, 0, 2.0, 2.0)]
    f = fly(items, HOME)
    seqs = [s for _, s in f.reached]
    # the first pass + 2 repeats; waypoint 3 ends in the same step as the jump: only 4 is reported (single slot)
    assert seqs == [1, 2, 4, 2, 4, 2, 4]
    assert f.completed and "Mission: 4 Jump" in f.texts and "Reached command #2" in f.texts


@pytest.mark.timeout(60)
def test_command_int_set_current_set_mode_params():
    wps = path_items([(0.0, 150.0), (90.0, 150.0), (180.0, 150.0)])
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + wps
    with SimFleet(1, base_port=0, speedup=40) as fleet:
        v, c = started(fleet)
        try:
            assert c.upload(items) == 0
            c.mav.mission_set_current_send(1, 1, 3)
            assert c.wait("MISSION_CURRENT", lambda m: m.seq == 3) is not None
            c.mav.set_mode_send(1, 1, 4)  # SET_MODE: GUIDED
            assert wait_until(lambda: v.mode == "GUIDED", 2)
            assert c.arm() == 0
            c.mav.command_int_send(1, 1, 0, 300, 0, 0, 0, 0, 0, 0, 0, 0, 0)  # MISSION_START as COMMAND_INT
            assert c.wait("COMMAND_ACK", lambda m: m.command == 300).result == 0
            # MISSION_START p1 = 0 starts at the current item: straight to item 3, climbing on the way
            assert c.wait("MISSION_ITEM_REACHED", timeout=20).seq == 3
            assert c.command(224, 2) == 0  # DO_SET_MISSION_CURRENT back to 2
            assert c.wait("MISSION_ITEM_REACHED", timeout=20).seq == 2
            # parameters: list, read, set (ArduPilot names and units)
            c.mav.param_request_list_send(1, 1)
            names = set()
            end = time.monotonic() + 3
            while time.monotonic() < end and len(names) < len(v.params):
                m = c.wait("PARAM_VALUE", timeout=0.5)
                if m is not None:
                    names.add(m.param_id)
            assert {"WPNAV_SPEED", "WPNAV_RADIUS", "WPNAV_ACCEL", "WPNAV_JERK", "ANGLE_MAX"} <= names
            c.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
            assert c.wait("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED").param_value == 1000.0
            c.mav.param_set_send(1, 1, b"WPNAV_SPEED", 500.0, 9)
            assert c.wait("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED").param_value == 500.0
            assert wait_until(lambda: 4.0 < v.state.groundspeed < 5.01, 10)  # the new cruise speed applies
            c.mav.command_int_send(1, 1, 0, 178, 0, 0, 1, 8.0, -1, 0, 0, 0, 0)  # DO_CHANGE_SPEED 8 m/s
            assert c.wait("COMMAND_ACK", lambda m: m.command == 178).result == 0
        finally:
            c.close()


@pytest.mark.timeout(60)
def test_gcs_failsafe_resumes_the_mission_in_auto():
    wps = path_items([(0.0, 400.0), (90.0, 200.0)])
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + wps
    with SimFleet(1, base_port=0, speedup=20) as fleet:
        v, c = started(fleet)
        try:
            assert c.upload(items) == 0
            c.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 2, 6)
            assert c.wait("PARAM_VALUE", lambda m: m.param_id == "FS_GCS_ENABLE").param_value == 2
            assert c.set_mode(4) == 0 and c.arm() == 0
            assert c.command(22, 0, 0, 0, 0, 0, 0, ALT) == 0
            assert wait_until(lambda: v.position[2] > HOME[2] + ALT - 1, 10)
            c.mav.mission_set_current_send(1, 1, 3)  # the item AUTO should resume at
            for _ in range(10):
                c.mav.heartbeat_send(6, 8, 0, 0, 0)
                time.sleep(0.02)
            # the ground station goes silent: after FS_GCS_TIMEOUT (5 s) the vehicle flies its mission
            assert wait_until(lambda: v.mode == "AUTO", 5)
            assert c.seen("STATUSTEXT", lambda m: m.text == "GCS Failsafe")
            assert wait_until(lambda: any(s == 3 for _, s in v.reached_log), 20)
            assert not any(s == 2 for _, s in v.reached_log)
        finally:
            c.close()


def test_fence_zones_polygons_circles_and_invalid_fences():
    from sitl.mavlink.protocol import deg_to_int as d
    from sitl.vehicle.fence import breached, parse_fence
    from sitl.vehicle.kinematics import fwd

    lat0, lon0 = HOME[0], HOME[1]

    def pt(az, dist):
        return fwd(lat0, lon0, az, dist)

    square = [pt(az, 141.42) for az in (45, 135, 225, 315)]  # 200 m square around home
    inc = [MissionItem(5001, 0, 4.0, x=d(a), y=d(b), mission_type=1) for a, b in square]
    hole = [MissionItem(5002, 0, 3.0, x=d(a), y=d(b), mission_type=1)
            for a, b in (pt(0, 10), pt(120, 10), pt(240, 10))]  # small no-fly triangle at home
    circ = [MissionItem(5004, 0, 20.0, x=d(pt(90, 60)[0]), y=d(pt(90, 60)[1]), mission_type=1)]
    zones, err = parse_fence(inc + hole + circ)
    assert err is None and len(zones) == 3
    assert breached(zones, *pt(0, 3))  # inside the exclusion triangle
    assert not breached(zones, *pt(0, 50))
    assert breached(zones, *pt(90, 60))  # inside the exclusion circle
    assert breached(zones, *pt(0, 150))  # outside the inclusion square
    assert parse_fence(inc[:3])[1] is not None  # count says 4, only 3 vertices
    assert parse_fence([MissionItem(5003, 0, 0.0, mission_type=1)])[1] is not None  # radius 0


@pytest.mark.timeout(30)
def test_set_message_interval_changes_the_stream_rate():
    with SimFleet(1, base_port=0, speedup=10) as fleet:
        v, c = started(fleet)
        try:
            def rate(name, wall_s=1.0):
                while c.recv(0.01) is not None:
                    pass
                n, end = 0, time.monotonic() + wall_s
                while time.monotonic() < end:
                    m = c.recv(0.05)
                    n += m is not None and m.get_type() == name
                return n / wall_s

            assert c.command(511, 33, 1e6) == 0  # GLOBAL_POSITION_INT every 1 s of sim time: 10/s at speedup 10
            assert 6 <= rate("GLOBAL_POSITION_INT") <= 13
            assert c.command(511, 33, -1) == 0  # disabled
            assert rate("GLOBAL_POSITION_INT", 0.5) == 0
            assert c.command(511, 33, 0) == 0  # back to the default (10 Hz sim, capped at 40/s wall)
            assert rate("GLOBAL_POSITION_INT") > 25
        finally:
            c.close()


@pytest.mark.timeout(60)
def test_do_reposition_altitude_is_amsl_in_command_long_and_amsl_frames():
    """DO_REPOSITION's param 7: above mean sea level in a COMMAND_LONG (no frame field; ArduPilot converts it
    to a COMMAND_INT in MAV_FRAME_GLOBAL) and in COMMAND_INT's AMSL frames, above home in the relative ones.
    The COMMAND_LONG case was unreachable (``frame in (None, ...) and frame is not None``): it flew home + p7."""
    from sitl.vehicle.kinematics import fwd

    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + path_items([(0.0, 150.0)])
    lat, lon = fwd(HOME[0], HOME[1], 90.0, 100.0)
    amsl = HOME[2] + 40.0
    with SimFleet(1, base_port=0, speedup=20) as fleet:
        v, c = started(fleet)
        try:
            assert c.upload(items) == 0
            assert c.set_mode(4) == 0 and c.arm() == 0
            assert c.command(CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, amsl) == 0  # COMMAND_LONG: degrees
            assert v.nav.guided["alt"] == pytest.approx(amsl)
            assert v.nav.guided["lat"] == pytest.approx(lat) and v.nav.guided["lon"] == pytest.approx(lon)
            for frame, z, want in ((FRAME_GLOBAL_RELATIVE_ALT_INT, 25.0, HOME[2] + 25.0), (FRAME_GLOBAL_INT, amsl, amsl)):
                c.mav.command_int_send(1, 1, frame, CMD_DO_REPOSITION, 0, 0, -1, 0, 0, math.nan, deg_to_int(lat),
                                       deg_to_int(lon), z)
                assert c.wait("COMMAND_ACK", lambda m: m.command == CMD_DO_REPOSITION).result == 0
                assert v.nav.guided["alt"] == pytest.approx(want)
        finally:
            c.close()
