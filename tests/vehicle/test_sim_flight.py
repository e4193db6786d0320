"""Flights on the simulated autopilot: arrival times, mission items, modes, fence, guided (issue 5 items 3, 5)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_DELAY, CMD_NAV_LAND, CMD_NAV_LOITER_TIME, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, MissionItem, deg_to_int
from sitl.vehicle import SimFleet, VehicleConfig
from sitl.vehicle.kinematics import fwd, inv
from sitl.vehicle.offline import fly

from helpers.sim_client import SimClient
from helpers.sim_missions import ALT, HOME, home_item, path_items, started, wait_until



def rest_to_rest_s(length: float, v: float = 10.0, a: float = 2.5, j: float = 1.0) -> float:
    """Kinematic prediction of a jerk-limited leg from rest to rest, long enough to cruise at v.

    The speed-up (and the symmetric slow-down) takes t = v/a + a/j when v >= a^2/j, else 2 sqrt(v/j),
    at a mean speed of v/2: the leg takes L/v + t.
    """
    t = v / a + a / j if v >= a * a / j else 2.0 * math.sqrt(v / j)
    assert length >= v * t
    return length / v + t


@pytest.mark.timeout(60)
def test_three_leg_flight_arrival_times_match_the_kinematic_prediction():
    legs = [(0.0, 300.0), (150.0, 300.0), (300.0, 300.0)]  # sharp turns: stop and turn
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + path_items(legs)
    with SimFleet(1, base_port=0, speedup=50) as fleet:
        v, c = started(fleet)
        try:
            assert c.upload(items) == 0
            cur = c.wait("MISSION_CURRENT")
            assert cur.total == len(items) - 1 and cur.mission_state == 2  # NOT_STARTED
            assert c.set_mode(4) == 0 and c.arm() == 0 and c.command(300) == 0
            seen = set()
            states = set()
            end = time.monotonic() + 20
            while time.monotonic() < end and len(items) - 1 not in seen:
                m = c.wait({"MISSION_ITEM_REACHED", "MISSION_CURRENT"}, timeout=1.0)
                if m is not None and m.get_type() == "MISSION_ITEM_REACHED":
                    seen.add(m.seq)
                elif m is not None:
                    states.add(m.mission_state)
            assert seen == {1, 2, 3, 4}
            assert 3 in states  # ACTIVE
            assert c.wait("MISSION_CURRENT", lambda m: m.mission_state == 5, timeout=3) is not None  # COMPLETE
        finally:
            c.close()
    t = dict((s, tt) for tt, s in reversed(v.reached_log))
    for k, (_, length) in enumerate(legs):
        flown = t[k + 2] - t[k + 1]
        assert flown == pytest.approx(rest_to_rest_s(length), rel=0.05)
    lat, lon, _ = v.position
    assert inv(lat, lon, items[-1].lat, items[-1].lon)[1] < 1.0


def test_single_slot_reached_and_speed_change_at_the_corner():
    first = path_items([(0.0, 200.0)])
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + first + \
        [MissionItem(CMD_DO_CHANGE_SPEED, 2, 1.0, 5.0, -1.0)] + path_items([(150.0, 200.0)], start=_end(first))
    f = fly(items, HOME)
    seqs = [s for _, s in f.reached]
    assert seqs == [1, 3, 4]  # waypoint 2 finished in the same step as DO item 3: only 3 is reported
    t3, t4 = f.reached_time(3), f.reached_time(4)
    assert t4 - t3 == pytest.approx(rest_to_rest_s(200.0, v=5.0), rel=0.05)  # the leg flew at 5 m/s


def _end(wps):
    return (wps[-1].lat, wps[-1].lon, 0.0)


def test_loiter_time_delay_seconds_and_time_of_day_land():
    wp = path_items([(45.0, 100.0)])[0]
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT), wp,
             MissionItem(CMD_NAV_LOITER_TIME, 3, 7.0, x=wp.x, y=wp.y, z=ALT),
             MissionItem(CMD_NAV_DELAY, 2, 4.0, -1, -1, -1),
             MissionItem(CMD_NAV_DELAY, 2, -1.0, 12.0, 0.0, 0.0),  # until 12:00:00 UTC
             MissionItem(CMD_NAV_LAND, 3, x=wp.x, y=wp.y)]
    utc0 = 20000 * 86400 + 11 * 3600 + 59 * 60  # simulated UTC: the mission starts at 11:59:00 of some day
    f = fly(items, HOME, utc_start=utc0)
    t = {s: tt for tt, s in reversed(f.reached)}
    assert t[3] - t[2] == pytest.approx(7.0, abs=0.3)  # loiter 7 s (already there)
    assert t[4] - t[3] == pytest.approx(4.0, abs=0.1)
    assert utc0 + t[5] == pytest.approx(utc0 - utc0 % 86400 + 12 * 3600, abs=0.1)
    assert f.completed and f.alt[-1] == pytest.approx(HOME[2], abs=0.2)  # landed
    assert t[6] - t[5] == pytest.approx((ALT - 10.0) / 1.5 + 10.0 / 0.5, rel=0.1)  # LAND_SPEED below 10 m


@pytest.mark.timeout(60)
def test_rtl_lands_and_disarms_fence_breach_reported():
    wp = path_items([(90.0, 250.0)])
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + wp + [MissionItem(CMD_NAV_RETURN_TO_LAUNCH, 2)]
    fence = [MissionItem(5003, 0, 150.0, x=deg_to_int(HOME[0]), y=deg_to_int(HOME[1]), mission_type=1)]
    with SimFleet(1, base_port=0, speedup=60) as fleet:
        v, c = started(fleet)
        try:
            assert c.upload(fence, mission_type=1) == 0
            assert c.upload(items) == 0
            assert c.arm() == 0 and c.command(300) == 0
            m = c.wait("STATUSTEXT", lambda m: "Fence Breached" in m.text, timeout=20)
            assert m is not None
            fs = c.wait("FENCE_STATUS", lambda m: m.breach_status == 1, timeout=5)
            assert fs is not None and fs.breach_count == 1 and fs.breach_type == 3
            ss = c.wait("SYS_STATUS", timeout=5)
            assert ss.onboard_control_sensors_present & (1 << 20) and not ss.onboard_control_sensors_health & (1 << 20)
            assert c.wait("STATUSTEXT", lambda m: "Fence breach cleared" in m.text, timeout=20) is not None
            assert wait_until(lambda: not v.armed, 20)
        finally:
            c.close()
    lat, lon, alt = v.position
    assert inv(lat, lon, HOME[0], HOME[1])[1] < 1.0 and alt == pytest.approx(HOME[2])


@pytest.mark.timeout(60)
def test_guided_position_target_with_velocity_feed_forward_and_commands():
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + path_items([(0.0, 100.0)])
    with SimFleet(1, base_port=0, speedup=20) as fleet:
        v, c = started(fleet)
        try:
            assert c.upload(items) == 0
            assert c.set_mode(4) == 0 and c.arm() == 0
            assert c.command(22, 0, 0, 0, 0, 0, 0, 20.0) == 0  # NAV_TAKEOFF 20 m
            assert wait_until(lambda: v.position[2] > HOME[2] + 19.5, 10)
            # a target moving east at 5 m/s, sent at 5 Hz of the vehicle's clock
            t0 = v.t
            errs, ves = [], []
            while v.t - t0 < 40:
                lat, lon = fwd(HOME[0], HOME[1], 90.0, 5.0 * (v.t - t0))
                c.mav.set_position_target_global_int_send(0, 1, 1, 6, 0b110111000000, deg_to_int(lat),
                                                          deg_to_int(lon), 20.0, 0.0, 5.0, 0.0, 0, 0, 0, 0, 0)
                time.sleep(0.2 / 20)
                with v.lock:
                    if v.t - t0 > 20:  # settled: compare with the target at the vehicle's own time
                        lat, lon = fwd(HOME[0], HOME[1], 90.0, 5.0 * (v.t - t0))
                        errs.append(inv(v.position[0], v.position[1], lat, lon)[1])
                        ves.append(v.state.ve)
            assert len(errs) > 20
            assert np.median(errs) < 3.0  # following within metres
            assert np.median(ves) == pytest.approx(5.0, abs=0.3)
            assert c.command(20) == 0 and v.mode == "RTL"  # NAV_RETURN_TO_LAUNCH command
            assert c.command(999) == 3  # unsupported
            c.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE AUTOPILOT_VERSION
            av = c.wait("AUTOPILOT_VERSION")
            assert av.capabilities & 4 and av.capabilities & 8192  # MISSION_INT, MAVLINK2
            assert c.command(511, 33, 1e6) == 0  # GLOBAL_POSITION_INT at 1 Hz of sim time
        finally:
            c.close()


@pytest.mark.timeout(30)
def test_prearm_checks_boot_and_kill():
    cfg = VehicleConfig(ekf_ready_s=1e6)
    with SimFleet([cfg], base_port=0, speedup=20) as fleet:
        v = fleet.vehicles[0]
        c = SimClient(v.port)
        try:
            c.hello()
            gp = c.wait("GLOBAL_POSITION_INT")
            assert (gp.lat, gp.lon) == (0, 0)  # no position before the EKF is ready
            v.load_mission([home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)])
            assert c.command(400, 1, retries=1) == 4
            assert c.seen("STATUSTEXT", lambda m: "PreArm: Need Position Estimate" in m.text)
            v.kill()
            time.sleep(0.1)
            while c.recv(0.05) is not None:
                pass
            assert c.wait("HEARTBEAT", timeout=0.5) is None  # silent
            v.revive()
            assert c.wait("HEARTBEAT", timeout=2.0) is not None
        finally:
            c.close()
    with SimFleet(1, base_port=0, speedup=20) as fleet:
        v, c = started(fleet)
        try:
            assert c.command(400, 1, retries=1) == 4  # no mission
            assert c.seen("STATUSTEXT", lambda m: "No mission" in m.text)
        finally:
            c.close()


@pytest.mark.timeout(30)
def test_ardupilot_like_auto_waits_for_mission_start():
    cfg = VehicleConfig.ardupilot_like(first_heartbeat_s=0.0, storage_ready_s=0.0, ekf_ready_s=0.0)
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + path_items([(0.0, 100.0)])
    with SimFleet([cfg], base_port=0, speedup=20) as fleet:
        v, c = started(fleet)
        try:
            assert c.upload(items) == 0
            assert c.set_mode(3) == 0
            assert c.command(400, 1, retries=1) == 4  # ArduCopter: "Arm: Mode not armable" in AUTO
            assert c.seen("STATUSTEXT", lambda m: m.text == "Arm: Mode not armable")
            assert c.set_mode(4) == 0 and c.arm() == 0
            assert c.set_mode(3) == 0  # AUTO from the ground: waits (ArduPilot: for throttle)
            time.sleep(0.2)
            assert v.position[2] == HOME[2]
            assert c.command(300) == 0
            assert wait_until(lambda: v.position[2] > HOME[2] + 5, 5)
        finally:
            c.close()


def test_plane_three_legs_bank_limited():
    legs = [(0.0, 800.0), (120.0, 800.0), (240.0, 800.0)]
    items = [home_item(), MissionItem(CMD_NAV_TAKEOFF, 3, z=ALT)] + path_items(legs)
    f = fly(items, HOME, "plane")
    t = {s: tt for tt, s in reversed(f.reached)}
    assert f.completed
    for k in range(2, 5):
        assert t[k + 1] - t[k] == pytest.approx(800.0 / 18.0, rel=0.1) if k < 4 else True
    assert f.speed.min() >= 12.0 - 1e-6  # never below AIRSPEED_MIN once flying
    # bank-limited turns: heading rate <= g tan(ROLL_LIMIT_DEG) / v (45 deg at 18 m/s: 31 deg/s)
    az = np.array([inv(a, b, c, d)[0] for a, b, c, d in zip(f.lat[:-1], f.lon[:-1], f.lat[1:], f.lon[1:])])
    rate = np.abs((np.diff(az) + 180.0) % 360.0 - 180.0) / 0.1
    limit = math.degrees(9.80665 * math.tan(math.radians(45.0)) / 18.0)
    assert rate.max() <= limit * 1.05 and rate.max() > 0.8 * limit
