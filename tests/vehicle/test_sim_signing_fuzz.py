"""Signed links and fuzzed input on the simulated autopilot (issue 8 parts 4 and 5).

Signing: with a key, the vehicle accepts only packets signed with it, drops
replays of old ones (also from another address) and forged packets cannot
poison a stream's timestamp. Fuzzing (hypothesis): random datagrams and
random messages with valid CRCs never crash it or break its handlers.
"""

from __future__ import annotations

import os
import socket
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc

from missionplan.core.errors import InputError
from sitl.vehicle import SimFleet, VehicleConfig
from sitl.mavlink.signing import load_signing_key, write_signing_key

from helpers.sim_client import SimClient
from helpers.sim_missions import square_mission

KEY = bytes(range(32))


def signed_fleet(key=KEY, speedup=10.0):
    return SimFleet([VehicleConfig(signing_key=key)], base_port=0, speedup=speedup)


@pytest.mark.timeout(30)
def test_signed_client_accepted_replies_signed():
    with signed_fleet() as fleet:
        v = fleet.vehicles[0]
        c = SimClient(v.port, signing_key=KEY)
        try:
            hb = c.hello()
            assert hb._signed
            assert c.upload(square_mission(3)) == 0
            assert len(v.mission) == 5
        finally:
            c.close()
        assert v.signing.goodsig_count > 0


@pytest.mark.timeout(30)
@pytest.mark.parametrize("client_key", [None, bytes(32)])
def test_unsigned_and_wrongly_signed_rejected(client_key):
    with signed_fleet() as fleet:
        v = fleet.vehicles[0]
        c = SimClient(v.port, signing_key=client_key)
        try:
            with pytest.raises(TimeoutError):
                c.hello(timeout=0.6)  # no answer at all: the vehicle never learns our address
            c.mav.mission_clear_all_send(1, 1, 0)
            assert c.wait("MISSION_ACK", timeout=0.3) is None
            assert not v.peers and v.stats["rx_messages"] == 0 and v.stats["rx_bad"] > 0
        finally:
            c.close()


@pytest.mark.timeout(30)
def test_replay_of_a_signed_packet_dropped_from_any_address():
    with signed_fleet() as fleet:
        v = fleet.vehicles[0]
        c = SimClient(v.port, signing_key=KEY)
        spy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            c.hello()
            items = square_mission(3)
            assert c.upload(items) == 0
            clear = mavlink.MAVLink_mission_clear_all_message(1, 1, 0).pack(c.mav)  # signed by the client
            c.conn.write(clear)
            assert c.wait("MISSION_ACK").type == 0 and len(v.mission) == 1
            assert c.upload(items) == 0
            for dest in (c, spy):  # the recorded packet again: same address, then another one
                if dest is c:
                    c.conn.write(clear)
                else:
                    spy.sendto(clear, ("127.0.0.1", v.port))
                time.sleep(0.1)
                assert len(v.mission) == 5
            assert v.signing.reject_count >= 2
            # a forged packet (bad signature, far-future timestamp) must not block the real client
            forged = bytearray(mavlink.MAVLink_mission_clear_all_message(1, 1, 0).pack(c.mav))
            forged[-12:-6] = struct.pack("<IH", 0xFFFFFFFF, 0xFFFF)
            forged[-6:] = os.urandom(6)
            spy.sendto(bytes(forged), ("127.0.0.1", v.port))
            time.sleep(0.05)
            c.mav.mission_clear_all_send(1, 1, 0)
            assert c.wait("MISSION_ACK").type == 0 and len(v.mission) == 1
        finally:
            spy.close()
            c.close()


def test_key_files(tmp_path):
    p = tmp_path / "key"
    key = write_signing_key(p)
    assert (p.stat().st_mode & 0o777) == 0o600 and load_signing_key(p) == key
    os.chmod(p, 0o644)
    with pytest.raises(InputError, match="group/others"):
        load_signing_key(p)
    q = tmp_path / "short"
    with pytest.raises(ValueError, match="32 bytes"):
        write_signing_key(q, b"x" * 31)  # never written
    q.write_bytes(b"x" * 31)
    os.chmod(q, 0o600)
    with pytest.raises(InputError, match="32 raw bytes"):
        load_signing_key(q)
    with pytest.raises(InputError, match="cannot read"):
        load_signing_key(tmp_path / "missing")


def test_cli_refuses_world_readable_key(tmp_path, capsys):
    from missionplan.cli.main import main

    p = tmp_path / "key"
    write_signing_key(p)
    os.chmod(p, 0o644)
    assert main(["sim", "--base-port", "0", "--signing-key", str(p), "--duration", "0.1"]) == 2
    assert "group/others" in capsys.readouterr().err


# ---- fuzzing -------------------------------------------------------------------------------------------
MESSAGES = sorted(mavlink.mavlink_map.items())
_MAV_STRUCT = {cls: cls.unpacker.size for _, cls in MESSAGES}


def frame_v2(msgid: int, payload: bytes, seq: int = 0, sysid: int = 255, compid: int = 190) -> bytes:
    """A MAVLink 2 frame with a valid CRC (crc_extra of the message) around ``payload``."""
    cls = mavlink.mavlink_map[msgid]
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF, msgid >> 16)
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(struct.pack("B", cls.crc_extra))
    return hdr + payload + struct.pack("<H", crc.crc)


@pytest.fixture(scope="module")
def fuzz_target():
    fleet = SimFleet(1, base_port=0, speedup=20).start()
    v = fleet.vehicles[0]
    v.load_mission(square_mission(5))
    yield fleet, v
    fleet.stop()


def _feed(v, data: bytes) -> None:
    with v.lock:  # the same path as a datagram read by the fleet's selector loop
        v._deliver(data, ("127.0.0.1", 9), time.monotonic())


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(min_size=0, max_size=300))
def test_fuzz_random_datagrams(fuzz_target, data):
    fleet, v = fuzz_target
    _feed(v, data)
    _feed(v, b"\xfd" + data)  # looks like the start of a MAVLink 2 frame
    assert v.stats["errors"] == 0


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from([m for m, _ in MESSAGES]), st.data())
def test_fuzz_random_valid_crc_messages(fuzz_target, msgid, data):
    fleet, v = fuzz_target
    size = _MAV_STRUCT[mavlink.mavlink_map[msgid]]
    payload = data.draw(st.binary(min_size=1, max_size=size))  # MAVLink 2 trims trailing zeros
    target = data.draw(st.sampled_from([0, 1, 7]))
    _feed(v, frame_v2(msgid, payload))
    _feed(v, frame_v2(msgid, bytes([target]) * min(size, len(payload))))
    assert v.stats["errors"] == 0, msgid


@pytest.mark.timeout(30)
def test_vehicle_still_works_after_fuzzing(fuzz_target):
    fleet, v = fuzz_target
    assert fleet.loop_errors == 0 and v.stats["errors"] == 0 and v.stats["rx_bad"] > 0
    c = SimClient(v.port)
    try:
        c.hello()
        c.mav.mission_clear_all_send(1, 1, 0)  # the fuzz may have left an upload open for sysid 255
        c.wait("MISSION_ACK", timeout=1.0)
        time.sleep(0.1)
        assert c.upload(square_mission(4)) == 0
    finally:
        c.close()


def test_fuzz_frames_decode_as_messages():
    """The valid-CRC frames of the fuzz are real messages to the codec (not rejected as bad data)."""
    from sitl.mavlink.signing import VerifyingMAVLink

    codec = VerifyingMAVLink(None, 1, 1)
    codec.robust_parsing = True
    ok = 0
    for msgid, cls in MESSAGES:
        msgs = codec.parse_buffer(frame_v2(msgid, bytes([1]) * cls.unpacker.size)) or []
        ok += sum(m.get_type() != "BAD_DATA" for m in msgs)
    assert ok >= 0.9 * len(MESSAGES)


TARGETED = ["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST", "MISSION_REQUEST_INT",
            "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL", "MISSION_ACK", "MISSION_SET_CURRENT", "COMMAND_LONG",
            "COMMAND_INT", "SET_MODE", "PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST",
            "SET_POSITION_TARGET_GLOBAL_INT", "TIMESYNC", "HEARTBEAT"]
_BY_NAME = {cls.msgname: (mid, cls) for mid, cls in MESSAGES}


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(TARGETED), st.data())
def test_fuzz_messages_addressed_to_the_vehicle(fuzz_target, name, data):
    """Random field values (NaN, inf, huge counts, any command) in messages that reach the handlers."""
    fleet, v = fuzz_target
    mid, cls = _BY_NAME[name]
    raw = data.draw(st.binary(min_size=cls.unpacker.size, max_size=cls.unpacker.size))
    values = list(cls.unpacker.unpack(raw))
    for i, f in enumerate(cls.ordered_fieldnames):
        if f in ("target_system", "target_component"):
            values[i] = 1
        elif f == "command" and name.startswith("COMMAND"):
            values[i] = data.draw(st.sampled_from([20, 21, 22, 176, 178, 179, 192, 224, 300, 400, 511, 512, 520,
                                                   values[i]]))
        elif f == "seq" and data.draw(st.booleans()):
            values[i] = data.draw(st.integers(0, 8))
        elif f == "count" and data.draw(st.booleans()):
            values[i] = data.draw(st.integers(0, 8))
    payload = cls.unpacker.pack(*values)
    _feed(v, frame_v2(mid, payload.rstrip(b"\0") or b"\0"))
    assert v.stats["errors"] == 0, (name, v.last_error)
    with v.lock:
        v.nav.step(0.05)  # the navigator copes with whatever the commands set
    s = v.nav.state
    assert all(map(lambda x: x == x, (s.lat, s.lon, s.alt))), "position became NaN"
