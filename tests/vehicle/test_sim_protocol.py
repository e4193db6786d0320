"""Mission protocol of the simulated autopilot: each ArduPilot behaviour of docs/ardupilot.md (issue 5).

Protocol timers run on the simulation clock here (``protocol_clock="sim"``) at
speedup 10, so ArduPilot's 1.003 s re-request and 8 s cancel take 0.1 s and
0.8 s of wall time.
"""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_MISSION, MissionItem
from sitl.vehicle import SimFleet, VehicleConfig
from sitl.vehicle.config import ARDUPILOT_REREQUEST_S, ARDUPILOT_UPLOAD_CANCEL_S

from helpers.sim_client import SimClient
from helpers.sim_missions import square_mission

pytestmark = pytest.mark.timeout(30)
SPEEDUP = 10.0


@pytest.fixture
def sim():
    """sim(**config) -> (fleet, vehicle, client); everything closed afterwards."""
    made = []

    def make(n: int = 1, speedup: float = SPEEDUP, **kw):
        cfg = VehicleConfig(protocol_clock="sim", **kw)
        fleet = SimFleet(n, base_port=0, speedup=speedup, config=cfg).start()
        c = SimClient(fleet.vehicles[0].port)
        made.append((fleet, c))
        c.hello()
        v = fleet.vehicles[0]
        while v.t < cfg.storage_ready_s + 0.05 and cfg.storage_ready_s < 100:
            time.sleep(0.01)
        return fleet, fleet.vehicles[0], c

    yield make
    for fleet, c in made:
        c.close()
        assert fleet.loop_errors == 0
        assert all(v.stats["errors"] == 0 for v in fleet.vehicles)
        fleet.stop()


def acks(c: SimClient, timeout: float):
    """Every MISSION_ACK type seen within ``timeout``."""
    out = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = c.wait("MISSION_ACK", timeout=end - time.monotonic())
        if m is not None:
            out.append(m.type)
    return out


def test_ardupilot_timer_defaults():
    cfg = VehicleConfig()
    assert (cfg.rerequest_s, cfg.upload_cancel_s) == (ARDUPILOT_REREQUEST_S, ARDUPILOT_UPLOAD_CANCEL_S) == (1.003, 8.0)
    assert cfg.mission_item_limit == 650 and VehicleConfig(vehicle_type="plane").mission_item_limit == 655
    ap = VehicleConfig.ardupilot_like()
    assert ap.storage_ready_s == 2.0 and ap.ekf_ready_s == 40.0 and ap.atomic_upload is False


def test_rerequest_then_cancel_once(sim):
    fleet, v, c = sim(speedup=5.0)
    c.mav.mission_count_send(1, 1, 3, 0)
    reqs = []
    t0 = time.monotonic()
    texts = []
    ack = None
    while time.monotonic() - t0 < 3.0:
        m = c.recv(0.05)
        if m is None:
            continue
        if m.get_type() == "MISSION_REQUEST":  # ArduPilot requests with MISSION_REQUEST, not _INT
            reqs.append((fleet.sim_time(), m.seq))
        elif m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.get_type() == "MISSION_ACK":
            ack = m.type
            t_ack = fleet.sim_time()
            break
    assert ack == 15  # OPERATION_CANCELLED
    assert "Mission upload timeout" in texts
    gaps = [b[0] - a[0] for a, b in zip(reqs, reqs[1:])]
    assert all(s == 0 for _, s in reqs) and len(reqs) >= 6
    gaps.sort()
    assert abs(gaps[len(gaps) // 2] - 1.003) < 0.05 and 0.5 < gaps[0] and gaps[-1] < 2.5, gaps  # loaded machine: a late first receive shortens one gap
    assert 7.8 < t_ack - reqs[0][0] < 8.8
    assert acks(c, 0.5) == []  # sent once, never repeated


def test_invalid_sequence_is_not_terminal(sim):
    fleet, v, c = sim()
    items = square_mission(3)
    c.mav.mission_count_send(1, 1, len(items), 0)
    assert c.wait("MISSION_REQUEST", lambda m: m.seq == 0) is not None
    c.mav.send(c.item_msg(2, items[2]))  # wrong seq
    assert c.wait("MISSION_ACK").type == 13
    assert c.upload(items) == 0  # the transfer is still open (same ids restart it)
    assert len(v.mission) == len(items)


def test_no_space_above_limit_and_at_boot(sim):
    fleet, v, c = sim(item_limit=20)
    c.mav.mission_count_send(1, 1, 21, 0)
    assert c.wait("STATUSTEXT", lambda m: "Only 20 items are supported" in m.text) is not None
    assert c.wait("MISSION_ACK").type == 4
    assert c.upload(square_mission(10)) == 0
    fleet2, v2, c2 = sim(storage_ready_s=1e6)
    c2.mav.mission_count_send(1, 1, 5, 0)
    assert c2.wait("STATUSTEXT", lambda m: "Only 0 items are supported" in m.text) is not None
    assert c2.wait("MISSION_ACK").type == 4


def test_second_uploader_denied(sim):
    fleet, v, c = sim()
    other = SimClient(v.port, sysid=254, compid=190)
    try:
        items = square_mission(3)
        c.mav.mission_count_send(1, 1, len(items), 0)
        assert c.wait("MISSION_REQUEST") is not None
        other.mav.mission_count_send(1, 1, 2, 0)
        assert other.wait("MISSION_ACK", lambda m: m.target_system == 254).type == 14  # DENIED
        other.mav.mission_request_list_send(1, 1, 0)
        assert other.wait("MISSION_ACK", lambda m: m.target_system == 254).type == 14
        assert c.upload(items) == 0  # first uploader unaffected
    finally:
        other.close()


def test_home_frames_altitude_params_as_ardupilot_stores_them(sim):
    fleet, v, c = sim()
    home_junk = MissionItem(CMD_NAV_WAYPOINT, 0, x=123, y=456, z=1.0)
    wp = MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, 5.0, 6.0, 7.0, 8.0,
                     x=-353632610, y=1491652301, z=123.456)
    wp_int = MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL_INT, x=-353632611, y=1491652302, z=700.0)
    spd = MissionItem(CMD_DO_CHANGE_SPEED, FRAME_MISSION, 1.0, 12.5, -1.0)
    items = [home_junk, MissionItem(CMD_NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT_INT, z=30), wp, wp_int, spd]
    c.mav.mission_count_send(1, 1, len(items), 0)
    got = []
    while True:
        m = c.wait({"MISSION_REQUEST", "MISSION_ACK", "STATUSTEXT"})
        if m.get_type() == "MISSION_REQUEST":
            c.mav.send(c.item_msg(m.seq, items[m.seq]))
        else:
            got.append(m.get_type() if m.get_type() == "MISSION_ACK" else m.text)
            if m.get_type() == "MISSION_ACK":
                assert m.type == 0
                break
    assert got[-2:] == ["Flight plan received", "MISSION_ACK"]
    back = c.download()
    assert back[0].command == 16 and back[0].frame == 0  # home, AMSL
    assert (back[0].x, back[0].y, back[0].z) == (-353632610, 1491652300, 584.0)
    assert back[2].frame == 3 and back[3].frame == 0 and back[4].frame == 0
    assert (back[2].x, back[2].y) == (wp.x, wp.y) and (back[3].x, back[3].y) == (wp_int.x, wp_int.y)
    assert back[2].z == pytest.approx(123.45, abs=1e-4)  # cm, truncated
    assert (back[2].param1, back[2].param2, back[2].param3, back[2].param4) == (5.0, 0.0, 0.0, 0.0)
    assert (back[4].param1, back[4].param2, back[4].param3) == (1.0, 12.5, -1.0)
    # re-sending the last item after completion: ERROR; the ACCEPTED is never repeated
    c.mav.send(c.item_msg(len(items) - 1, items[-1]))
    assert acks(c, 0.4) == [1]


def test_item_errors_are_terminal(sim):
    fleet, v, c = sim()
    base = square_mission(2)
    nan = list(base)
    nan[2] = MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, math.nan, x=base[2].x, y=base[2].y, z=30)
    assert c.upload(nan, eager=False) == 6  # INVALID_PARAM1
    ned = list(base)
    ned[2] = MissionItem(CMD_NAV_WAYPOINT, 1, x=10, y=10, z=30)
    assert c.upload(ned, eager=False) == 2  # UNSUPPORTED_FRAME
    jump = list(base) + [MissionItem(177, 0, 40.0, 1.0)]
    assert c.upload(jump, eager=False) == 1  # DO_JUMP target beyond the mission: ERROR


@pytest.mark.parametrize("command", [0, 3, mavlink.MAV_CMD_ENUM_END])
def test_numbers_that_are_no_mav_cmd_are_unsupported(sim, command):
    """Only MAV_CMD values are commands: the set of known commands was every dialect constant whose name starts
    with MAV_CMD_, which let in MAV_CMD_DO_AUX_FUNCTION_SWITCH_LEVEL_* (0-3) and MAV_CMD_ENUM_END."""
    fleet, v, c = sim()
    items = list(square_mission(2))
    items[2] = MissionItem(command, 2)
    assert c.upload(items, eager=False) == 3  # UNSUPPORTED


def test_failed_upload_atomic_and_ardupilot(sim):
    for atomic in (True, False):
        fleet, v, c = sim(atomic_upload=atomic)
        old = square_mission(8)  # 10 items
        assert c.upload(old) == 0
        new = square_mission(4, leg_m=60.0)  # 6 items
        c.mav.mission_count_send(1, 1, len(new), 0)
        for _ in range(3):  # answer items 0..2 then go silent
            m = c.wait("MISSION_REQUEST")
            c.mav.send(c.item_msg(m.seq, new[m.seq]))
        m = c.wait("MISSION_ACK", timeout=3.0)
        assert m.type == 15
        got = [(i.x, i.y) for i in v.mission[1:]]
        if atomic:  # the old mission stays
            assert got == [(i.x, i.y) for i in old[1:]]
        else:  # ArduPilot: MISSION_COUNT truncated to 6 items, items 1..2 replaced, the rest old
            assert got == [(i.x, i.y) for i in new[1:3] + old[3:6]]


def test_clear_count_zero_and_request_past_end(sim):
    fleet, v, c = sim()
    assert c.upload(square_mission(2)) == 0
    c.mav.mission_clear_all_send(1, 1, 0)
    assert c.wait("MISSION_ACK").type == 0
    c.mav.mission_request_list_send(1, 1, 0)
    assert c.wait("MISSION_COUNT").count == 0
    assert c.upload(square_mission(2)) == 0
    c.mav.mission_count_send(1, 1, 0, 0)
    assert c.wait("MISSION_ACK").type == 0
    assert len(v.mission) == 1
    assert c.upload(square_mission(2)) == 0
    c.mav.mission_request_int_send(1, 1, 10, 0)
    assert c.wait("MISSION_COUNT").count == 4
    assert c.wait("MISSION_ACK").type == 13


def test_float_mission_item_accepted(sim):
    fleet, v, c = sim()
    items = square_mission(2)
    c.mav.mission_count_send(1, 1, len(items), 0)
    texts = []
    while True:
        m = c.wait({"MISSION_REQUEST", "MISSION_ACK", "STATUSTEXT"})
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.get_type() == "MISSION_REQUEST":
            it = items[m.seq]
            c.mav.mission_item_send(1, 1, m.seq, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3,
                                    it.param4, it.x / 1e7, it.y / 1e7, it.z, 0)
        else:
            assert m.type == 0
            break
    assert any("got MISSION_ITEM" in t for t in texts)
    for a, b in zip(v.mission[1:], items[1:]):  # float32 lat/lon: about 1e-6 deg
        assert abs(a.x - b.x) < 50 and abs(a.y - b.y) < 150


def test_fence_and_rally_round_trip(sim):
    fleet, v, c = sim()
    lat, lon = -353632610, 1491652300
    poly = [MissionItem(5001, 0, 4.0, x=lat + dx, y=lon + dy, mission_type=1)
            for dx, dy in ((-10000, -10000), (-10000, 10000), (10000, 10000), (10000, -10000))]
    circ = [MissionItem(5004, 0, 30.0, x=lat + 5000, y=lon, mission_type=1)]
    assert c.upload(poly + circ, mission_type=1) == 0
    back = c.download(mission_type=1)
    assert [(b.command, b.x, b.y, b.param1) for b in back] == [(i.command, i.x, i.y, i.param1) for i in poly + circ]
    rally = [MissionItem(5100, FRAME_GLOBAL_RELATIVE_ALT_INT, x=lat, y=lon + 100, z=50.0, mission_type=2)]
    assert c.upload(rally, mission_type=2) == 0
    assert len(c.download(mission_type=2)) == 1
    assert len(v.fence_zones) == 2 and v.fence_error is None


@pytest.mark.parametrize("direction", ["upload", "download"])
def test_transfer_under_30_percent_loss_each_way(sim, direction):
    fleet, v, c = sim(speedup=5.0, seed=3)  # re-request after 0.2 s wall
    items = square_mission(30)
    if direction == "download":
        v.load_mission(items)
    v.faults.set_all(loss=0.3)
    if direction == "upload":
        assert c.upload(items, timeout=25) == 0
    else:
        back = c.download(timeout=25)
        assert back is not None
    v.faults.set_all(loss=0.0)
    back = c.download()
    assert [(b.x, b.y, b.command) for b in back[1:]] == [(i.x, i.y, i.command) for i in items[1:]]
    assert v.stats["rx_dropped"] > 5


def test_duplicates_reorder_latency(sim):
    fleet, v, c = sim(speedup=5.0, seed=4)
    v.faults.set_all(loss=0.1, dup=0.2, reorder=0.2, latency_ms=5, jitter_ms=5)
    items = square_mission(20)
    assert c.upload(items, timeout=25) == 0
    v.faults.set_all()
    assert [(b.x, b.y) for b in c.download()[1:]] == [(i.x, i.y) for i in items[1:]]


def test_upload_pace_of_the_autopilot_loop(sim):
    """ardupilot_like: one item per 5.7 ms like ArduCopter at speedup 1 (notes: "Upload speed")."""
    fleet, v, c = sim(speedup=1.0, item_turnaround_s=0.0057)
    items = square_mission(98)  # 100 items
    t0 = time.monotonic()
    assert c.upload(items, eager=False) == 0
    dt = time.monotonic() - t0
    assert 99 * 0.0057 <= dt < 3.0


# ---- property: uploads are atomic whatever two ground stations do ------------------------------------------
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as _mav  # noqa: E402

_GCS = {1: _mav.MAVLink(None, 255, 190), 2: _mav.MAVLink(None, 254, 1)}
_MISSIONS = {k: square_mission(k, leg_m=10.0 * k) for k in (1, 2, 3)}


def _msg(sender: int, kind: str, mission: int, seq: int):
    items = _MISSIONS[mission]
    if kind == "count":
        m = _mav.MAVLink_mission_count_message(1, 1, len(items), 0)
    elif kind == "item":
        it = items[min(seq, len(items) - 1)]
        m = _mav.MAVLink_mission_item_int_message(1, 1, min(seq, len(items) - 1), it.frame, it.command, 0, 1,
                                                  it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0)
    elif kind == "clear":
        m = _mav.MAVLink_mission_clear_all_message(1, 1, 0)
    else:
        m = _mav.MAVLink_mission_request_list_message(1, 1, 0)
    m.pack(_GCS[sender])
    return m


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([1, 2]), st.sampled_from(["count", "item", "item", "item", "clear", "list"]),
                          st.sampled_from([1, 2, 3]), st.integers(0, 6)), max_size=60))
def test_property_stored_mission_is_always_a_whole_upload(script):
    """Any interleaving of two ground stations' COUNT/ITEM/CLEAR/LIST: with atomic uploads the stored mission
    changes only with an ACCEPTED (a completed upload of exactly the announced count, or a clear), and the
    protocol never raises."""
    from sitl.vehicle import SimVehicle

    v = SimVehicle(VehicleConfig(storage_ready_s=0.0), base_port=0)
    sent = []
    v.send = sent.append
    v.server._send = sent.append
    try:
        last_count = {}
        for sender, kind, mission, seq in script:
            before = v.mission
            sent.clear()
            msg = _msg(sender, kind, mission, seq)
            if kind == "count":
                last_count[sender] = msg.count
            v.handle(msg)
            after = v.mission
            if after != before:
                acks = [m for m in sent if m.get_type() == "MISSION_ACK"]
                assert acks and acks[-1].type == 0, (kind, [a.type for a in acks])
                assert kind == "clear" or len(after) == last_count[sender]
        assert v.stats["errors"] == 0
    finally:
        v.close()
