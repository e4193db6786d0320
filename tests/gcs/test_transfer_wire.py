"""The upload hot path (issue 6: "answer each request the moment it arrives, item pre-encoded").

Pre-encoded MISSION_ITEM_INT frames and the vectorised payloads are checked
byte for byte against pymavlink's own packing (unsigned and signed), the raw
request decoder against pymavlink-built requests, corrupted and forged ones,
and the signed fast path on real sockets: genuine requests pass, forged and
replayed ones do not. The deferred booking of answered requests leaves the
engine exactly where booking each at once would.
"""

from __future__ import annotations

import copy
import os
import socket
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mavlink.protocol import MissionItem
from sitl.mavlink.fastpath import CONSUMED, fast_decode, x25crc
from sitl.mavlink.link import Link
from sitl.mavlink.signing import configure_signing
from sitl.gcs.transfer_engine import UploadEngine
from sitl.mavlink.codec import item_payloads

f32 = st.floats(width=32, allow_nan=True, allow_infinity=False)
items_st = st.lists(st.builds(
    MissionItem, command=st.sampled_from([16, 20, 21, 22, 177, 178, 5000]), frame=st.sampled_from([0, 2, 3, 5, 6]),
    param1=f32, param2=f32, param3=f32, param4=f32, x=st.integers(-2**31, 2**31 - 1),
    y=st.integers(-2**31, 2**31 - 1), z=f32, autocontinue=st.integers(0, 1)), min_size=1, max_size=40)


def _reference(mav, items, ts, tc, mt):
    out = []
    for seq, it in enumerate(items):
        m = mav.mission_item_int_encode(ts, tc, seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
                                        it.param3, it.param4, it.x, it.y, it.z, mt)
        out.append(m.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


@settings(max_examples=40, deadline=None)
@given(items=items_st, ts=st.integers(1, 255), tc=st.integers(0, 255), mt=st.sampled_from([0, 1, 2]),
       seq0=st.integers(0, 255), signed=st.booleans())
def test_preencoded_frames_are_pymavlinks_bytes(items, ts, tc, mt, seq0, signed):
    key = bytes(range(32))
    link = Link("udpout:127.0.0.1:9", signing_key=key if signed else None)
    ref = mavlink2.MAVLink(None, 255, 190)
    if signed:
        configure_signing(ref, key, 0, True)
        ref.signing.timestamp = link.mav.signing.timestamp
    link.mav.seq = ref.seq = seq0
    want = _reference(ref, items, ts, tc, mt)
    pays = item_payloads(items, ts, tc, mt)
    pres = [link.preencode(73, 38, p) for p in pays]
    many = link.preencode_many(73, 38, pays)
    assert [(p.template, p.crc0) for p in many] == [(p.template, p.crc0) for p in pres]
    got = [link.frame(p) for p in pres]
    assert got == want
    assert link.mav.seq == ref.seq
    if signed:
        assert link.mav.signing.timestamp == ref.signing.timestamp


def test_preencoded_frame_resent_gets_a_fresh_sequence_number_and_signature():
    key = os.urandom(32)
    link = Link("udpout:127.0.0.1:9", signing_key=key)
    pre = link.preencode(73, 38, item_payloads([MissionItem(16, 6, x=1, y=2, z=3.0)], 1, 1, 0)[0])
    rx = mavlink2.MAVLink(None, 1, 1)
    rx.robust_parsing = True
    configure_signing(rx, key, 0, True)
    a, b = link.frame(pre), link.frame(pre)
    assert a[4] != b[4] and a[-6:] != b[-6:]
    got = [m for buf in (a, b) for m in rx.parse_buffer(buf) or ()]
    assert [m.get_type() for m in got] == ["MISSION_ITEM_INT"] * 2  # both verify (timestamps increase)
    assert rx.parse_buffer(a) in (None, []) or rx.parse_buffer(a)[0].get_type() == "BAD_DATA"  # replay


def test_item_payloads_reject_what_pymavlink_cannot_pack():
    with pytest.raises(ValueError):
        item_payloads([MissionItem(16, 6, x=2**31, y=0, z=0.0)], 1, 1, 0)
    with pytest.raises(ValueError):
        item_payloads([MissionItem(16, 6, param1=1e39, x=0, y=0, z=0.0)], 1, 1, 0)
    assert item_payloads([], 1, 1, 0) == []


def test_x25crc_is_mavlinks_checksum():
    data = bytes(range(200))
    ref = mavlink2.x25crc(data)
    assert x25crc(data) == ref.crc
    assert x25crc(data[100:], x25crc(data[:100])) == ref.crc


@pytest.mark.parametrize("msg_type", ["mission_request", "mission_request_int"])
def test_fast_decode_reads_requests_and_rejects_the_rest(msg_type):
    mav = mavlink2.MAVLink(None, 7, 1)
    for seq in (0, 1, 255, 256, 649, 65535):
        for ts, tc, mt in ((255, 190, 0), (0, 0, 0), (255, 190, 2), (1, 0, 1)):
            buf = getattr(mav, f"{msg_type}_encode")(ts, tc, seq, mt).pack(mav)
            m = fast_decode(buf)
            assert (m.get_type(), m.seq, m.target_system, m.target_component, m.mission_type) == \
                (msg_type.upper(), seq, ts, tc, mt)
            assert (m.get_srcSystem(), m.get_srcComponent(), m.get_msgbuf()) == (7, 1, buf)
            for k in range(1, len(buf)):  # any flipped bit: rejected
                bad = bytearray(buf)
                bad[k] ^= 0x10
                assert fast_decode(bytes(bad)) is None or bad[7] not in (40, 51)
    other = mav.mission_ack_encode(255, 190, 0, 0).pack(mav)
    assert fast_decode(other) is None
    assert fast_decode(other + other) is None and fast_decode(buf + buf) is None  # only lone packets
    signed = mavlink2.MAVLink(None, 7, 1)
    configure_signing(signed, bytes(32), 0, True)
    sbuf = getattr(signed, f"{msg_type}_encode")(255, 190, 3, 0).pack(signed)
    assert fast_decode(sbuf) is None and fast_decode(sbuf, signed=True).seq == 3
    assert fast_decode(buf, signed=True) is None


@pytest.mark.timeout(30)
def test_signed_fast_path_takes_genuine_requests_only():
    key, other = os.urandom(32), os.urandom(32)
    with Link("udpin:127.0.0.1:0", signing_key=key, heartbeat_interval_s=None) as link:
        port = link.local_address[1]
        got, answered = [], []
        link.subscribe(lambda m: got.append(m.seq), ("MISSION_REQUEST",))
        link.set_responder(5, 0, lambda seq, ts: answered.append(seq) or True)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        good = mavlink2.MAVLink(None, 5, 1)
        configure_signing(good, key, 0, True)
        forger = mavlink2.MAVLink(None, 5, 1)
        configure_signing(forger, other, 0, True)
        plain = mavlink2.MAVLink(None, 5, 1)
        first = good.mission_request_encode(255, 190, 1, 0).pack(good)
        for buf in (first, forger.mission_request_encode(255, 190, 2, 0).pack(forger),
                    plain.mission_request_encode(255, 190, 3, 0).pack(plain), first,  # forged, unsigned, replay
                    good.mission_request_encode(255, 190, 4, 0).pack(good)):
            sock.sendto(buf, ("127.0.0.1", port))
            time.sleep(0.02)
        deadline = time.monotonic() + 5
        while len(got) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.1)
        sock.close()
        assert got == [1, 4] and answered == [1, 4]
        assert link.bad_packets_ >= 3


@pytest.mark.timeout(30)
def test_consumed_requests_skip_only_the_owner():
    with Link("udpin:127.0.0.1:0", heartbeat_interval_s=None) as link:
        port = link.local_address[1]
        owner, others = [], []
        h = link.subscribe(lambda m: owner.append(m.seq), ("MISSION_REQUEST",))
        link.subscribe(lambda m: others.append(m.seq), None)
        link.set_responder(5, 0, lambda seq, ts: CONSUMED if seq % 2 else False, owner=h)
        mav = mavlink2.MAVLink(None, 5, 1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for seq in range(6):
            sock.sendto(mav.mission_request_encode(255, 190, seq, 0).pack(mav), ("127.0.0.1", port))
        deadline = time.monotonic() + 5
        while len(others) < 6 and time.monotonic() < deadline:
            time.sleep(0.01)
        sock.close()
        assert others == list(range(6)) and owner == [0, 2, 4]


def _state(e: UploadEngine):
    return (e.phase, e.highest, e.top, list(e.sends), e.deadline, e.last_progress, e.rtt.srtt, e.rtt.rttvar,
            e.rtt.stall_rate, e.requests)


def test_booking_answered_requests_later_leaves_the_engine_where_booking_at_once_would():
    now, a, b = 0.0, UploadEngine(60), UploadEngine(60)
    a.start(now), b.start(now)
    later = []
    for seq in list(range(40)) + [39, 12, 40]:  # duplicates and an old seq too
        now += 0.0002
        assert a.on_request(seq, now) == [("item", seq)]
        if b.phase != "count" and b.can_defer():
            later.append((seq, now))
        else:
            assert b.on_request(seq, now, answered=True) == []
    assert later  # most of them were deferred
    c = copy.deepcopy(b)
    for seq, t in later:
        assert b.on_request(seq, t, answered=True) == []
    c.book_answered(later)
    assert _state(a) == _state(b) == _state(c)
    assert (a.tail_resent, a.last_sent_seq, a.first_sent) == (c.tail_resent, c.last_sent_seq, c.first_sent)
    assert a.on_timer(now + 1.0) == b.on_timer(now + 1.0) == c.on_timer(now + 1.0)


def test_no_deferring_once_the_link_has_shown_loss():
    e = UploadEngine(30)
    e.start(0.0)
    e.on_request(0, 0.001)
    assert e.can_defer()
    e.on_timer(e.deadline)  # the next request is late: an unasked run
    assert not e.can_defer()
    e.on_request(1, e.deadline + 0.001)
    assert not e.can_defer()  # one stall counts (stall rate 0.05 >= LOSSY_STALL_RATE)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("fast_path", [True, False])
def test_every_request_is_answered_and_booked_exactly_once(monkeypatch, fast_path):
    """Through the raw responder (UDP) and through pymavlink's parser (as on TCP) alike."""
    from sitl.gcs.transfer import MissionClient
    from sitl.vehicle import SimFleet

    booked: list = []
    orig_req, orig_batch = UploadEngine.on_request, UploadEngine.book_answered
    monkeypatch.setattr(UploadEngine, "on_request", lambda self, seq, now, answered=False: (
        booked.append(seq), orig_req(self, seq, now, answered))[1])
    monkeypatch.setattr(UploadEngine, "book_answered", lambda self, batch: (
        booked.extend(s for s, _ in batch), orig_batch(self, batch))[1])
    items = tuple([MissionItem(16, 0, x=-353632610, y=1491652300, z=584.0)]
                  + [MissionItem(16, 6, x=-353632610 + 50 * k, y=1491652300 + 30 * k, z=30.0) for k in range(1, 80)])
    with SimFleet(1, base_port=0) as fleet, Link(f"udpout:127.0.0.1:{fleet[0].port}") as link:
        link._fast_path = fast_path
        client = MissionClient(link.wait_vehicle(timeout=5))
        rep = client.upload(items, verify=True)
    assert rep.verified == "download" and rep.unasked_sends == 0 and rep.invalid_sequence_acks == 0
    assert sorted(booked) == list(range(len(items)))


def test_pipelined_requests_do_not_shrink_the_turnaround():
    """Go-ahead items make the vehicle's requests follow each other at its own pace (ArduCopter SITL: ~1 ms),
    not at a round trip's: they are no turnaround samples, or a slow clean vehicle would look lossy."""
    e = UploadEngine(100)
    e.start(0.0)
    e.rtt.srtt, e.rtt.rttvar, e.rtt.samples, e.rtt.stall_rate = 0.0057, 0.001, 10, 0.2  # go-ahead on
    t = 0.01
    e.on_request(0, t)
    for seq in range(1, 11):  # (stall rate 0.2 * 0.95^10 = 0.12: go-ahead all along)
        t += 0.00115
        acts = e.on_request(seq, t)
        assert ("item", seq) in acts and len(acts) > 1
    assert e.go_ahead_sends > 0
    assert e.rtt.srtt > 0.005  # the 5.7 ms round trip stands; the 1.15 ms spacing was not sampled
    f = UploadEngine(10)
    f.start(0.0)
    for seq in range(10):  # the plain exchange still samples
        f.on_request(seq, 0.001 + seq * 0.002)
    assert f.rtt.samples >= 9 and abs(f.rtt.srtt - 0.002) < 0.0015
