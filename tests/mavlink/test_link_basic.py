"""sitl.mavlink.link, sitl.mavlink.signing, sitl.gcs.command_client over real sockets on 127.0.0.1 (issue 6 part 1, issue 8 part 4).

The vehicles here are minimal scripted MAVLink peers (pymavlink codec, real
UDP/TCP sockets) that answer only what each test needs.
"""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from missionplan.core.errors import InputError
from sitl.gcs.command_client import CommandClient, CommandFailed
from sitl.mavlink.link import Link, LinkError, parse_url
from sitl.mavlink.signing import configure_signing, load_signing_key, write_signing_key
from sitl.mavlink.tlog import TlogWriter

pytestmark = pytest.mark.timeout(30)


class Peer:
    """A scripted vehicle: heartbeats at 20 Hz, answers via ``handlers[type](peer, msg, addr)``."""

    def __init__(self, sysid=1, target=None, bind=("127.0.0.1", 0), key=None, tcp_server=False):
        self.sysid = sysid
        self.mav = mavlink2.MAVLink(None, sysid, 1)
        self.parser = mavlink2.MAVLink(None, sysid, 1)
        self.parser.robust_parsing = True
        if key is not None:
            configure_signing(self.mav, key, link_id=3)
            configure_signing(self.parser, key, link_id=3)
        self.handlers = {}
        self.received = []
        self.target = target
        self.tcp = tcp_server
        if tcp_server:
            self.server = socket.socket()
            self.server.bind(bind)
            self.server.listen(1)
            self.server.settimeout(0.1)
            self.conn = None
            self.port = self.server.getsockname()[1]
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(bind)
            self.sock.settimeout(0.05)
            self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.last_addr = target
        self.t = threading.Thread(target=self.loop, daemon=True)
        self.t.start()

    def send(self, msg, addr=None):
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.send_raw(buf, addr)
        return buf

    def send_raw(self, buf, addr=None):
        if self.tcp:
            if self.conn is not None:
                self.conn.sendall(buf)
        elif (addr or self.last_addr) is not None:
            self.sock.sendto(buf, addr or self.last_addr)

    def loop(self):
        next_hb = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.05
                try:
                    self.send(self.mav.heartbeat_encode(2, 3, 0, 0, 4))
                except OSError:
                    pass
            try:
                if self.tcp:
                    if self.conn is None:
                        self.conn, _ = self.server.accept()
                        self.conn.settimeout(0.05)
                        continue
                    data, addr = self.conn.recv(4096), None
                else:
                    data, addr = self.sock.recvfrom(65535)
                    self.last_addr = addr
            except (socket.timeout, TimeoutError):
                continue
            except OSError:
                return
            for m in self.parser.parse_buffer(data) or []:
                self.received.append(m)
                h = self.handlers.get(m.get_type())
                if h is not None:
                    h(self, m, addr)

    def close(self):
        self.stop.set()
        self.t.join(1)
        for s in ("sock", "conn", "server"):
            if getattr(self, s, None) is not None:
                getattr(self, s).close()


def test_parse_url_forms():
    assert parse_url("udpin:0.0.0.0:14550") == parse_url("udp:0.0.0.0:14550")
    assert parse_url("udpin://127.0.0.1:14550").kind == "udpin"
    assert parse_url("udpout:127.0.0.1:14561").port == 14561
    assert parse_url("tcp:127.0.0.1:5760").kind == "tcp"
    assert parse_url("tcpout://localhost:5760").kind == "tcp"
    for bad in ("serial:/dev/ttyUSB0", "udpout:127.0.0.1", "udpout:h:x", "udpin:1.2.3.4:70000"):
        with pytest.raises(ValueError):
            parse_url(bad)


def test_udpout_finds_vehicle_by_heartbeat_and_commands_get_acked():
    peer = Peer(sysid=7)

    def on_cmd(p, m, addr):
        if m.confirmation == 0 and m.command == 400:
            return  # first try lost: the client must resend
        result = 2 if m.command == 300 else 0  # MISSION_START denied
        p.send(p.mav.command_ack_encode(m.command, result, 0, 0, 255, 190))

    params = {}

    def on_param(p, m, addr):
        params[m.param_id] = m.param_value
        p.send(p.mav.param_value_encode(m.param_id.encode(), m.param_value, 9, 1, 0))

    peer.handlers.update(COMMAND_LONG=on_cmd, PARAM_SET=on_param)
    try:
        with Link(f"udpout:127.0.0.1:{peer.port}") as link:
            v = link.wait_vehicle(timeout=5)
            assert v.system_id == 7 and v.heartbeat_age() < 1.0
            cmd = CommandClient(v, timeout_s=0.2)
            cmd.arm()
            assert [m.confirmation for m in peer.received if m.get_type() == "COMMAND_LONG"] == [0, 1]
            cmd.set_mode("GUIDED")
            long = [m for m in peer.received if m.get_type() == "COMMAND_LONG"][-1]
            assert (long.command, long.param1, long.param2) == (176, 1, 4)
            with pytest.raises(CommandFailed, match="MISSION_START: DENIED"):
                cmd.mission_start()
            assert cmd.param_set("WPNAV_SPEED", 1200) == 1200
            assert params["WPNAV_SPEED"] == 1200
            hb = [m for m in peer.received if m.get_type() == "HEARTBEAT"]
            assert hb and hb[0].get_srcSystem() == 255 and hb[0].type == 6
    finally:
        peer.close()


def test_command_without_ack_fails_after_bounded_retries():
    peer = Peer(sysid=3)
    try:
        with Link(f"udpout:127.0.0.1:{peer.port}") as link:
            v = link.wait_vehicle(timeout=5)
            t0 = time.monotonic()
            with pytest.raises(CommandFailed, match="no COMMAND_ACK after 3 tries"):
                CommandClient(v, timeout_s=0.1, retries=2).disarm()
            assert time.monotonic() - t0 < 2.0
    finally:
        peer.close()


def test_several_vehicles_on_one_udpin_link_are_told_apart_by_system_id():
    with Link("udpin:127.0.0.1:0") as link:
        port = link.local_address[1]
        peers = [Peer(sysid=s, target=("127.0.0.1", port)) for s in (4, 9)]
        for p in peers:
            p.handlers["COMMAND_LONG"] = lambda p, m, a: p.send(p.mav.command_ack_encode(m.command, 0, p.sysid, 0, 255, 190), a)
        try:
            v9 = link.wait_vehicle(9, timeout=5)
            v4 = link.wait_vehicle(4, timeout=5)
            got = []
            h = v9.subscribe(lambda m: got.append(m.get_srcSystem()), "HEARTBEAT")
            time.sleep(0.3)
            v9.unsubscribe(h)
            assert got and set(got) == {9}
            CommandClient(v4).command_long(511)
            CommandClient(v9).command_long(511)
            assert any(m.get_type() == "COMMAND_LONG" for m in peers[0].received)
            assert any(m.get_type() == "COMMAND_LONG" for m in peers[1].received)
            # each got only its own command (routed by the address it speaks from)
            for p in peers:
                assert all(m.target_system == p.sysid for m in p.received if m.get_type() == "COMMAND_LONG")
            with pytest.raises(LinkError, match="vehicle 5"):
                link.wait_vehicle(5, timeout=0.2)
        finally:
            for p in peers:
                p.close()


def test_tcp_link_and_tlog_replayable_by_pymavlink(tmp_path):
    peer = Peer(sysid=2, tcp_server=True)
    peer.handlers["COMMAND_LONG"] = lambda p, m, a: p.send(p.mav.command_ack_encode(m.command, 0, 0, 0, 255, 190))
    tlog = tmp_path / "flight.tlog"
    try:
        with Link(f"tcp:127.0.0.1:{peer.port}", tlog=tlog) as link:
            v = link.wait_vehicle(timeout=5)
            CommandClient(v).command_long(511, 33, 1e5)
            time.sleep(0.2)
            assert not tlog.exists()  # written beside, renamed on close
        assert tlog.exists()
        mlog = mavutil.mavlink_connection(str(tlog))
        types = []
        while True:
            m = mlog.recv_match()
            if m is None:
                break
            types.append((m.get_type(), m.get_srcSystem()))
        assert ("HEARTBEAT", 2) in types and ("COMMAND_LONG", 255) in types and ("COMMAND_ACK", 2) in types
    finally:
        peer.close()


def test_tlog_format_is_big_endian_microseconds(tmp_path):
    w = TlogWriter(tmp_path / "x.tlog")
    w.write(b"\xfd\x00", t=1.5)
    w.close()
    data = (tmp_path / "x.tlog").read_bytes()
    assert data == (1_500_000).to_bytes(8, "big") + b"\xfd\x00"


# ------------------------------------------------------------------ signing

def _key(tmp_path, name="k", key=None):
    p = tmp_path / name
    return p, write_signing_key(p, key)


def test_signing_key_rules(tmp_path):
    p, key = _key(tmp_path)
    assert load_signing_key(p) == key and len(key) == 32
    hexfile = tmp_path / "hex"
    hexfile.write_text(key.hex() + "\n")
    os.chmod(hexfile, 0o600)
    assert load_signing_key(hexfile) == key
    os.chmod(p, 0o644)
    with pytest.raises(InputError, match="group/others.*chmod 600"):
        load_signing_key(p)
    short = tmp_path / "short"
    short.write_bytes(b"x" * 31)
    os.chmod(short, 0o600)
    with pytest.raises(InputError, match="32 raw bytes"):
        load_signing_key(short)
    with pytest.raises(InputError, match="cannot read"):
        load_signing_key(tmp_path / "missing")


def test_signed_link_accepts_signed_and_rejects_unsigned_wrong_key_and_replay(tmp_path):
    _, key = _key(tmp_path)
    peer = Peer(sysid=5, key=key)  # signs its heartbeats with the right key
    statustexts = []
    try:
        with Link(f"udpout:127.0.0.1:{peer.port}", signing_key=key) as link:
            v = link.wait_vehicle(timeout=5)
            v.subscribe(lambda m: statustexts.append(m.text), "STATUSTEXT")
            good = peer.send(peer.mav.statustext_encode(6, b"signed"))
            unsigned = mavlink2.MAVLink(None, 5, 1)
            buf = unsigned.statustext_encode(6, b"unsigned").pack(unsigned)
            peer.send_raw(buf)
            wrong = mavlink2.MAVLink(None, 5, 1)
            configure_signing(wrong, b"\x01" * 32, link_id=3)
            peer.send_raw(wrong.statustext_encode(6, b"wrongkey").pack(wrong))
            time.sleep(0.2)
            peer.send_raw(good)  # replay of an old signed packet
            time.sleep(0.3)
            assert statustexts == ["signed"]
            assert link.bad_packets_ >= 3
            # and what we send is signed with our key: the peer's signed parser accepted it
            assert any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255 for m in peer.received)
            assert peer.parser.signing.goodsig_count > 0
    finally:
        peer.close()


def test_forged_future_timestamp_does_not_lock_out_the_genuine_vehicle(tmp_path):
    _, key = _key(tmp_path)
    peer = Peer(sysid=5, key=key)
    texts = []
    try:
        with Link(f"udpout:127.0.0.1:{peer.port}", signing_key=key) as link:
            v = link.wait_vehicle(timeout=5)
            v.subscribe(lambda m: texts.append(m.text), "STATUSTEXT")
            forger = mavlink2.MAVLink(None, 5, 1)
            configure_signing(forger, b"\x02" * 32, link_id=3)  # same stream, wrong key
            forger.signing.timestamp += 10**9  # far in the future
            peer.send_raw(forger.statustext_encode(6, b"forged").pack(forger))
            time.sleep(0.1)
            peer.send(peer.mav.statustext_encode(6, b"genuine"))
            time.sleep(0.3)
            assert texts == ["genuine"]
    finally:
        peer.close()


def test_unsigned_link_does_not_hear_a_signing_only_vehicle(tmp_path):
    _, key = _key(tmp_path)
    peer = Peer(sysid=6, key=key)
    try:
        with Link(f"udpout:127.0.0.1:{peer.port}") as link:
            time.sleep(0.3)
            # the peer rejects our unsigned heartbeats
            assert not any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255 for m in peer.received)
            assert link.vehicles  # (we accept signed packets without checking: no key)
    finally:
        peer.close()
