"""Outside clients against the simulated autopilot: MAVSDK-Python 4 and pymavlink's mavwp (issue 5 "Show")."""

from __future__ import annotations

import json
import time

import pytest

from sitl.mavlink.protocol import CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, MissionItem, deg_to_int
from sitl.vehicle import SimFleet
from sitl.vehicle.kinematics import fwd

from helpers.sim_client import SimClient
from helpers.paths import DATA

HOME = (-35.363261, 149.165230, 584.0)


def line_mission(n_items: int, leg_m: float = 15.0, alt: float = 30.0) -> list[MissionItem]:
    """Home + take-off + waypoints on a line east: exactly what ArduPilot stores (frame 3, cm altitude)."""
    items = [MissionItem(CMD_NAV_WAYPOINT, 0, x=deg_to_int(HOME[0]), y=deg_to_int(HOME[1]), z=HOME[2]),
             MissionItem(CMD_NAV_TAKEOFF, 3, z=alt)]
    lat, lon = HOME[0], HOME[1]
    while len(items) < n_items:
        lat, lon = fwd(lat, lon, 90.0, leg_m)
        items.append(MissionItem(CMD_NAV_WAYPOINT, 3, x=deg_to_int(lat), y=deg_to_int(lon), z=alt))
    return items


@pytest.mark.timeout(60)
def test_mavsdk_upload_download_arm_start_reached_every_waypoint():
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mavlink_direct import MavlinkDirect
    from mavsdk.plugins.mission_raw import MissionItem as RawItem
    from mavsdk.plugins.mission_raw import MissionRaw

    items = line_mission(100)
    with SimFleet(1, base_port=0, speedup=100, seed=1) as fleet:
        v = fleet.vehicles[0]
        m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            assert m.add_any_connection(f"udpout://127.0.0.1:{v.port}") == mavsdk.ConnectionResult.SUCCESS
            system = m.first_autopilot(10.0)
            assert system is not None
            while v.t < v.config.ekf_ready_s + 0.1:
                time.sleep(0.01)
            mr = MissionRaw(system)
            raw = [RawItem(seq=i, frame=it.frame, command=it.command, current=int(i == 0), autocontinue=1,
                           param1=it.param1, param2=it.param2, param3=it.param3, param4=it.param4, x=it.x, y=it.y,
                           z=it.z, mission_type=0) for i, it in enumerate(items)]
            mr.upload_mission(raw)  # raises MissionRawError unless SUCCESS
            assert v.mission == tuple(items)
            back = mr.download_mission()
            assert [MissionItem(b.command, b.frame, b.param1, b.param2, b.param3, b.param4, b.x, b.y, b.z,
                                b.autocontinue, b.mission_type) for b in back] == items
            # the fence too: an inclusion square around home, round trip through mission_raw
            lat, lon = items[0].x, items[0].y
            fence = [RawItem(seq=i, frame=0, command=5001, current=0, autocontinue=0, param1=4.0, x=lat + dx,
                             y=lon + dy, mission_type=1)
                     for i, (dx, dy) in enumerate(((-50000, -50000), (-50000, 300000), (50000, 300000),
                                                   (50000, -50000)))]
            mr.upload_geofence(fence)
            assert len(v.fence_zones) == 1 and v.fence_error is None
            assert [(b.command, b.x, b.y, b.param1) for b in mr.download_geofence()] == \
                [(f.command, f.x, f.y, f.param1) for f in fence]
            reached = []
            direct = MavlinkDirect(system)  # keep a reference: the subscription lives as long as the plugin
            direct.subscribe_message(
                "MISSION_ITEM_REACHED", lambda msg, ud: reached.append(json.loads(msg.fields_json)["seq"]))
            Action(system).arm()
            mr.start_mission()
            end = time.monotonic() + 30
            while time.monotonic() < end and (not reached or reached[-1] != len(items) - 1):
                time.sleep(0.05)
            assert sorted(set(reached)) == list(range(1, len(items)))  # every waypoint (and the take-off)
            assert v.fence_breach_count == 0  # the line east stays inside the fence
        finally:
            m.destroy()
        assert fleet.loop_errors == 0 and v.stats["errors"] == 0


@pytest.mark.timeout(60)
def test_mavwp_loader_mavproxy_style_upload():
    """pymavlink's MAVWPLoader reads a QGC WPL file; a MAVProxy-like loop answers the vehicle's requests."""
    from pymavlink import mavwp
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    wpl = mavwp.MAVWPLoader(target_system=1, target_component=1)
    n = wpl.load(str(DATA / "grid-flight-mission-v1.waypoints"))
    assert n == 422
    with SimFleet(1, base_port=0, speedup=1) as fleet:
        v = fleet.vehicles[0]
        c = SimClient(v.port)
        try:
            c.hello()
            time.sleep(0.2)
            c.mav.mission_count_send(1, 1, wpl.count(), 0)
            sent = {}
            t0 = time.monotonic()
            while time.monotonic() - t0 < 30:
                m = c.wait({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"}, timeout=2.0)
                assert m is not None
                if m.get_type() == "MISSION_ACK":
                    assert m.type == 0
                    break
                p = wpl.wp(m.seq)
                # MAVProxy's wp module: MISSION_ITEM_INT with lat/lon truncated (int(x * 1e7))
                out = mavlink.MAVLink_mission_item_int_message(1, 1, m.seq, p.frame, p.command, 0, p.autocontinue,
                                                               p.param1, p.param2, p.param3, p.param4,
                                                               int(p.x * 1e7), int(p.y * 1e7), p.z, 0)
                sent[m.seq] = out
                c.mav.send(out)
            elapsed = time.monotonic() - t0
        finally:
            c.close()
        got = v.mission
        assert len(got) == 422 and len(sent) == 422
        for seq in range(1, 422):
            s, g = sent[seq], got[seq]
            assert g.command == s.command
            if s.command == 16:  # lat/lon ints exactly as sent, frame 3 kept, altitude in cm
                assert (g.x, g.y, g.frame) == (s.x, s.y, 3) and g.z == pytest.approx(s.z, abs=0.01)
            elif s.command == 178:  # DO_CHANGE_SPEED: p1-p3 kept, no location, frame 2 -> 0
                assert (g.param1, g.param2, g.param3, g.x, g.y, g.frame) == \
                       (s.param1, pytest.approx(s.param2, abs=1e-5), s.param3, 0, 0, 0)
        assert elapsed < 10.0
