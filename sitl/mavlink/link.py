"""MAVLink connections for the ground side: URLs, vehicles, dispatch, signing, tlog (issue 6 part 1).

Connection URLs are written as pymavlink/MAVProxy users write them:

- ``udpin:0.0.0.0:14550``  listen; vehicles send to us (``udp:`` is the same)
- ``udpout:127.0.0.1:14561``  send to a vehicle that answers whoever talks to it
- ``tcp:127.0.0.1:5760``  connect to a TCP server (ArduPilot SITL SERIAL0)
- ``tcpin:0.0.0.0:5760``  accept one TCP client

(MAVSDK spellings such as ``udpin://127.0.0.1:14550`` and ``tcpout://`` are accepted too.)

One :class:`Link` is one socket. Several vehicles may share it (told apart by
system id; each gets the address it last spoke from) or each vehicle gets its
own link. Vehicles are found by HEARTBEAT (any heartbeat whose autopilot is
not MAV_AUTOPILOT_INVALID and whose type is not GCS). The ground station uses
its own system id (default 255, component 190 = MAV_COMP_ID_MISSIONPLANNER)
and sends a 1 Hz GCS heartbeat.

A receive thread parses every datagram with pymavlink's codec and hands each
message, *in that thread*, to the subscribers registered for its type and
source system: a protocol client can therefore answer a request the moment
it arrives (the way MAVSDK beats MAVProxy on upload speed,
``docs/ardupilot.md`` "Upload speed"). :meth:`Link.send` is
thread-safe; :meth:`Link.encode` packs a message once so that the bytes can be
sent again and again.

The upload hot path (issue 6): a MISSION_REQUEST(_INT) datagram is recognised
by its message id before pymavlink sees it (:func:`peek_request`: CRC at C
speed, on a signed link the signature checked against the per-peer stream
state), and a responder registered with :meth:`Link.set_responder` sends the
answer before any message object or dispatch exists. Items are
:class:`PreEncoded` (:meth:`Link.preencode_many`): per send only the packet
sequence number, the CRC (patched by table) and the signature change.

Usage::

    with Link("udpout:127.0.0.1:14561") as link:
        v = link.wait_vehicle(timeout=5)          # -> VehicleLink
        v.send(v.mav.command_long_encode(...))    # thread-safe
        hb = v.wait_for("HEARTBEAT", timeout=2)   # next message of that type
        h = v.subscribe(print, "STATUSTEXT")      # callback in the receive thread
        v.unsubscribe(h)

Signing (MAVLink 2, issue 8 part 4): ``Link(url, signing_key=key)`` signs every
packet sent and rejects unsigned, wrongly signed and replayed packets
(:mod:`sitl.mavlink.signing` loads keys). Telemetry log: ``Link(url, tlog="f.tlog")``
records every packet both ways as pymavlink/MAVProxy ``.tlog`` (8-byte
big-endian microsecond Unix time + raw packet); the file is written beside
its final name and renamed into place on :meth:`Link.close`.
"""

from __future__ import annotations

import binascii
import functools
import hashlib
import itertools
import logging
import os
import socket
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mavlink.signing import DEFAULT_ALLOW_UNSIGNED_IDS, _check_signature_first, configure_signing

log = logging.getLogger(__name__)

mavlink = mavlink2  # the dialect module (message classes, enums) for users of this module

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
HEARTBEAT_INTERVAL_S = 1.0
VEHICLE_WAIT_S = 10.0  # default wait for a vehicle's first HEARTBEAT
RECV_POLL_S = 0.2  # receive-thread wake-up to notice close()
TCP_CONNECT_TIMEOUT_S = 5.0
UDP_BUFFER_BYTES = 1 << 20
MAX_DATAGRAM = 65535

#: A responder's result (:meth:`Link.set_responder`): answered, and its owner needs no dispatch.
CONSUMED = 2

SPIN_S = 0.0005
"""After answering a request on the UDP fast path, poll the socket this long for the next request
before blocking: a blocked receive costs a thread wake-up (tens of microseconds on a virtual machine)
per item, on a link whose vehicle answers in about a hundred."""
SPIN_CREDIT = 8
"""Polling credit of a transfer: a poll that finds the next datagram adds one (up to this), one that
ends without costs SPIN_MISS_COST; at zero polling stops until the next transfer (a vehicle that is
always slower than SPIN_S costs four polls; one that is slow now and then, e.g. while it runs its
physics step, keeps its credit)."""
SPIN_MISS_COST = 2


class _Spin:
    """When polling pays: exactly one transfer answering requests in this process (a poller holds the
    GIL half the time, and a thread waiting for it can wait a whole switch interval, 5 ms), and no
    MAVLink peer answering from a thread of this process (an in-process simulator or relay needs the
    GIL to answer at all)."""

    lock = threading.Lock()
    responders = 0
    peers = 0

    @classmethod
    def ok(cls) -> bool:
        return cls.responders == 1 and cls.peers == 0

    @staticmethod
    def cpu_free() -> bool:
        """Whether a CPU is idle now besides the one this thread runs on (Linux: the running count of
        /proc/loadavg, which includes this thread). On a busy machine a poller takes the CPU the
        vehicle or another job needs, and costs more than the wake-up it saves."""
        try:
            with open("/proc/loadavg", "rb") as f:
                running = int(f.read().split()[3].split(b"/")[0])
        except (OSError, ValueError, IndexError):
            return False
        return running < (os.cpu_count() or 1)


def in_process_peer(delta: int) -> None:
    """Count a MAVLink peer that answers from a thread of this process (+1 when it starts, -1 when it
    stops: the simulated autopilot, the relay); while any runs, receive threads never poll (:data:`SPIN_S`)."""
    with _Spin.lock:
        _Spin.peers += delta

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8


class LinkError(Exception):
    """A connection that cannot be opened or a vehicle that does not show up."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL: kind in {udpin, udpout, tcp, tcpin}, host, port."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


_KINDS = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpout": "tcp", "tcpin": "tcpin"}


def parse_url(url: str) -> Endpoint:
    """Parse a pymavlink/MAVProxy (``udpin:H:P``) or MAVSDK (``udpin://H:P``) connection URL."""
    text = url.strip()
    kind, sep, rest = text.partition(":")
    if not sep or kind.lower() not in _KINDS:
        raise ValueError(f"connection {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT")
    rest = rest[2:] if rest.startswith("//") else rest
    host, sep, port = rest.rpartition(":")
    if not sep:
        raise ValueError(f"connection {url!r}: missing :PORT")
    try:
        port_n = int(port)
    except ValueError:
        raise ValueError(f"connection {url!r}: port {port!r} is not a number") from None
    if not 0 <= port_n <= 65535:
        raise ValueError(f"connection {url!r}: port {port_n} out of range")
    host = host.strip("[]") or "0.0.0.0"
    k = _KINDS[kind.lower()]
    if k in ("udpout", "tcp") and host == "0.0.0.0":
        host = "127.0.0.1"
    return Endpoint(k, host, port_n)


# ----------------------------------------------------------------------------- tlog

class TlogWriter:
    """A pymavlink/MAVProxy telemetry log: per packet 8-byte big-endian µs Unix time + raw bytes.

    Written to ``.NAME.part`` beside the target and renamed into place by
    :meth:`close` (outputs are atomic: an interrupted run leaves the old file).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.part")
        self._fh = open(self._tmp, "wb")
        self._lock = threading.Lock()
        self.packets_ = 0

    def write(self, packet: bytes, t: float | None = None) -> None:
        """Append one raw MAVLink packet with its receive/send time (Unix seconds)."""
        stamp = struct.pack(">Q", int((time.time() if t is None else t) * 1e6))
        with self._lock:
            if self._fh is not None:
                self._fh.write(stamp + bytes(packet))
                self.packets_ += 1

    def close(self) -> Path:
        """Flush, fsync and rename into place; returns the final path."""
        with self._lock:
            if self._fh is None:
                return self.path
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None
            os.chmod(self._tmp, 0o644)
            os.replace(self._tmp, self.path)
        return self.path


# ----------------------------------------------------------------------------- transports

class _Udp:
    def __init__(self, ep: Endpoint):
        self.ep = ep
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, opt, UDP_BUFFER_BYTES)
            except OSError:
                pass
        if ep.kind == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((ep.host, ep.port))
            self.default_addr = None
        else:
            self.sock.bind(("0.0.0.0" if ep.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
            self.default_addr = (socket.gethostbyname(ep.host), ep.port)
        # blocking, no timeout: one syscall per datagram (a timeout adds a poll each time); close() wakes it
        self.sock.settimeout(None)

    def wake(self) -> None:
        """Unblock the receive thread (an empty datagram to ourselves)."""
        host, port = self.sock.getsockname()
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(b"", ("127.0.0.1" if host == "0.0.0.0" else host, port))
        except OSError:
            pass

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def recv(self):
        data, addr = self.sock.recvfrom(MAX_DATAGRAM)
        return data, addr

    def send(self, data: bytes, addr) -> None:
        addr = addr or self.default_addr
        if addr is None:
            return  # udpin before anybody spoke: nowhere to send yet
        try:
            self.sock.sendto(data, addr)
        except OSError as exc:  # e.g. ECONNREFUSED from an earlier ICMP: UDP is lossy anyway
            log.debug("sendto %s: %s", addr, exc)

    def close(self) -> None:
        self.sock.close()


class _Tcp:
    def __init__(self, ep: Endpoint):
        self.ep = ep
        self.default_addr = (ep.host, ep.port)
        self._server = None
        if ep.kind == "tcpin":
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind((ep.host, ep.port))
            self._server.listen(1)
            self._server.settimeout(RECV_POLL_S)
            self.sock = None
        else:
            self.sock = socket.create_connection((ep.host, ep.port), timeout=TCP_CONNECT_TIMEOUT_S)
            self._setup(self.sock)
        self._wlock = threading.Lock()

    @staticmethod
    def _setup(sock):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(RECV_POLL_S)

    @property
    def local_address(self):
        return (self._server or self.sock).getsockname()

    def recv(self):
        if self.sock is None:
            conn, _ = self._server.accept()
            self._setup(conn)
            self.sock = conn
        data = self.sock.recv(MAX_DATAGRAM)
        if not data:
            raise ConnectionResetError("peer closed the TCP connection")
        return data, self.default_addr

    def send(self, data: bytes, addr) -> None:
        if self.sock is None:
            return
        with self._wlock:
            try:
                self.sock.sendall(data)
            except OSError as exc:
                log.debug("tcp send: %s", exc)

    def close(self) -> None:
        for s in (self.sock, self._server):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass


# ----------------------------------------------------------------------------- fast path

# MAVLink's X.25 CRC (CRC-16/MCRF4XX, MAVLink spec "Serialization: Checksum") is the bit-reflected
# CCITT CRC; binascii.crc_hqx is the unreflected one in C. Reflect the bytes, run crc_hqx, reflect the
# result: the same CRC at C speed (0.3 us for a mission item instead of a Python loop or a dependency).
_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_REV8_SEQ = tuple(bytes((_REV8[i],)) for i in range(256))


def _rev16(c: int) -> int:
    return (_REV8[c & 0xFF] << 8) | _REV8[c >> 8]


def x25crc(data: bytes, crc: int = 0xFFFF) -> int:
    """MAVLink 2 checksum (CRC-16/MCRF4XX, MAVLink spec "Checksum") of ``data``, continuing from ``crc``."""
    return _rev16(binascii.crc_hqx(bytes(data).translate(_REV8), _rev16(crc)))


MAVLINK2_STX = 0xFD
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + signature (6)


_SEQ_CRC_DELTA: dict[int, tuple[int, ...]] = {}


def _seq_crc_delta(n_after: int) -> tuple[int, ...]:
    """What packet sequence number s adds to a frame's CRC when ``n_after`` CRC'd bytes follow it.

    The X.25 CRC is affine in the message bits, so CRC(frame with seq s) =
    CRC(frame with seq 0) XOR CRC0(s, then n_after zero bytes), CRC0 with init
    0: one table of 256 per length, computed once.
    """
    t = _SEQ_CRC_DELTA.get(n_after)
    if t is None:
        zeros = bytes(n_after)
        t = _SEQ_CRC_DELTA[n_after] = tuple(x25crc(bytes((k,)) + zeros, 0) for k in range(256))
    return t


class PreEncoded:
    """A MAVLink 2 message packed once (issue 6: "item pre-encoded").

    The frame is built with packet sequence number 0; :meth:`Link.frame`
    patches per send only what changes: the sequence number, the CRC (XOR of
    the stored one with a per-length table, :func:`_seq_crc_delta`) and, on a
    signed link, the signature (SHA-256 over a fresh timestamp). Built by
    :meth:`Link.preencode` from a payload (trailing zero bytes are stripped as
    MAVLink 2 requires).
    """

    __slots__ = ("msgid", "template", "crc0", "delta", "signed")

    def __init__(self, msgid: int, crc_extra: int, payload: bytes, src_system: int, src_component: int,
                 signed: bool):
        body = bytes(payload).rstrip(b"\0") or b"\0"
        self.msgid, self.signed = msgid, signed
        head = bytes((MAVLINK2_STX, len(body), IFLAG_SIGNED if signed else 0, 0, 0, src_system, src_component,
                      msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16))
        self.crc0 = x25crc(head[1:] + body + bytes((crc_extra,)))
        self.template = head + body + bytes((self.crc0 & 0xFF, self.crc0 >> 8))
        self.delta = _seq_crc_delta(len(body) + 6)

    @classmethod
    def many(cls, msgid: int, crc_extra: int, payloads, src_system: int, src_component: int,
             signed: bool) -> list["PreEncoded"]:
        """``[PreEncoded(msgid, crc_extra, p, ...) for p in payloads]`` at a third of the cost (a whole
        mission at once: headers and CRC prefixes shared per payload length)."""
        flags = IFLAG_SIGNED if signed else 0
        tail = bytes(((msgid >> 8) & 0xFF, msgid >> 16))
        extra_rev = _REV8_SEQ[crc_extra]
        per_len: dict = {}
        out = []
        new = cls.__new__
        for payload in payloads:
            body = payload.rstrip(b"\0") or b"\0"
            n = len(body)
            shared = per_len.get(n)
            if shared is None:
                head = bytes((MAVLINK2_STX, n, flags, 0, 0, src_system, src_component, msgid & 0xFF)) + tail
                shared = per_len[n] = (head, binascii.crc_hqx(head[1:].translate(_REV8), 0xFFFF),
                                       _seq_crc_delta(n + 6))
            head, state, delta = shared
            c = _rev16(binascii.crc_hqx(body.translate(_REV8) + extra_rev, state))
            pre = new(cls)
            pre.msgid, pre.signed, pre.crc0, pre.delta = msgid, signed, c, delta
            pre.template = b"".join((head, body, bytes((c & 0xFF, c >> 8))))
            out.append(pre)
        return out

    def frame(self, seq: int) -> bytearray:
        """The unsigned frame with packet sequence number ``seq`` (signing is added by :meth:`Link.frame`)."""
        b = bytearray(self.template)
        b[4] = seq
        c = self.crc0 ^ self.delta[seq]
        b[-2] = c & 0xFF
        b[-1] = c >> 8
        return b


_SIG_HEAD = struct.Struct("<BQ")
_FAST_TYPES = {40: "MISSION_REQUEST", 51: "MISSION_REQUEST_INT"}
_FAST_CRC_EXTRA = {k: mavlink2.mavlink_map[k].crc_extra for k in _FAST_TYPES}
_FAST_CRC_EXTRA_REV = {k: _REV8_SEQ[v] for k, v in _FAST_CRC_EXTRA.items()}
_REQ_STRUCT = struct.Struct("<HBBB")
_ZEROS = tuple(bytes(5 - k) for k in range(6))


class FastMissionRequest:
    """A MISSION_REQUEST(_INT) decoded straight from its datagram (2 us instead of pymavlink's 15-30 us).

    Looks like a pymavlink message to subscribers: ``get_type()``,
    ``get_srcSystem()``, ``get_srcComponent()``, ``get_msgbuf()``, fields
    ``seq``, ``target_system``, ``target_component``, ``mission_type``.
    """

    __slots__ = ("seq", "target_system", "target_component", "mission_type", "answered", "_type", "_src", "_comp",
                 "_buf")

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:  # noqa: N802 (pymavlink's name)
        return self._src

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._comp

    def get_msgbuf(self) -> bytes:
        return self._buf


def fast_decode(data: bytes, signed: bool = False):
    """Decode a datagram holding exactly one MAVLink 2 MISSION_REQUEST(_INT), CRC checked; else None.

    Peeks at the message id before anything else (every other message goes to
    pymavlink's parser). ``signed``: accept only a signed packet (the caller
    checks the signature); otherwise only an unsigned one.
    """
    r = peek_request(data, signed)
    return None if r is None else _request_msg(r, data)


def peek_request(data: bytes, signed: bool = False):
    """(type name, seq, target_system, target_component, mission_type) of a datagram holding exactly one
    MAVLink 2 MISSION_REQUEST(_INT) with a good CRC, else None (the raw half of :func:`fast_decode`)."""
    n = len(data)
    if n < 13 or data[0] != MAVLINK2_STX or data[8] or data[9]:
        return None
    name = _FAST_TYPES.get(data[7])
    if name is None:
        return None
    plen = data[1]
    if plen > 5 or data[2] != (IFLAG_SIGNED if signed else 0) or n != 12 + plen + (SIGNATURE_LEN if signed else 0):
        return None
    crc = binascii.crc_hqx(data[1:10 + plen].translate(_REV8) + _FAST_CRC_EXTRA_REV[data[7]], 0xFFFF)
    if _rev16(crc) != data[10 + plen] | (data[11 + plen] << 8):
        return None
    return (name,) + _REQ_STRUCT.unpack(data[10:10 + plen] + _ZEROS[plen])


def _request_msg(r, data) -> FastMissionRequest:
    m = FastMissionRequest()
    m._type, m.seq, m.target_system, m.target_component, m.mission_type = r
    m.answered = False
    m._src, m._comp, m._buf = data[5], data[6], data
    return m


# ----------------------------------------------------------------------------- link

@dataclass
class VehicleInfo:
    """What the link knows of one vehicle (updated by the receive thread)."""

    system_id: int
    component_id: int
    address: Any
    heartbeat: Any = None
    last_heartbeat: float = 0.0  # time.monotonic() of the last HEARTBEAT

    @property
    def mav_type(self) -> int | None:
        return None if self.heartbeat is None else self.heartbeat.type


class _Sub:
    __slots__ = ("callback", "types", "sysid", "id")

    def __init__(self, callback, types, sysid, sid):
        self.callback, self.types, self.sysid, self.id = callback, types, sysid, sid


def _types(types: str | Iterable[str] | None) -> frozenset[str] | None:
    if types is None:
        return None
    if isinstance(types, str):
        return frozenset({types})
    return frozenset(types)


class Link:
    """One MAVLink connection (socket) shared by any number of vehicles and protocol clients.

    Parameters are fixed in the constructor; :meth:`open` (or ``with``) starts
    the socket, the receive thread and the GCS heartbeat.

    Attributes after open: ``endpoint``, ``local_address``, ``vehicles`` (dict
    sysid -> :class:`VehicleInfo`), counters ``packets_sent_``,
    ``packets_received_``, ``bad_packets_`` (CRC/signature failures),
    ``polls_`` (receive polls after answered requests, :data:`SPIN_S`).
    """

    def __init__(self, url: str, source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 signing_key: bytes | None = None, signing_link_id: int = 0,
                 allow_unsigned_ids: frozenset[int] | None = DEFAULT_ALLOW_UNSIGNED_IDS,
                 tlog: str | Path | None = None, heartbeat_interval_s: float | None = HEARTBEAT_INTERVAL_S):
        self.url = url
        self.endpoint = parse_url(url)
        self.source_system = int(source_system)
        self.source_component = int(source_component)
        self.signing_key = None if signing_key is None else bytes(signing_key)
        self.signing_link_id = signing_link_id
        self.allow_unsigned_ids = allow_unsigned_ids
        self.tlog_path = None if tlog is None else Path(tlog)
        self.heartbeat_interval_s = heartbeat_interval_s
        self.mav = mavlink2.MAVLink(None, self.source_system, self.source_component)
        self.mav.robust_parsing = True
        if self.signing_key is not None:
            configure_signing(self.mav, self.signing_key, signing_link_id, True, allow_unsigned_ids)
        self.vehicles: dict[int, VehicleInfo] = {}
        self._addr_of: dict[int, Any] = {}
        self._parsers: dict[Any, Any] = {}
        self._send_lock = threading.Lock()
        self._sub_lock = threading.Lock()
        self._subs_by_type: dict[str, tuple[_Sub, ...]] = {}
        self._subs_any: tuple[_Sub, ...] = ()
        self._responders: dict[tuple[int, int], tuple[Callable[[Any], int], int | None]] = {}
        self._sub_ids = itertools.count(1)
        self._vehicle_cv = threading.Condition()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._transport = None
        self._tlog: TlogWriter | None = None
        # the hot path of uploads: decode requests without pymavlink (UDP datagrams; on a signed link the
        # signature is checked against the same per-peer stream state pymavlink's parser keeps)
        self._fast_path = self.endpoint.kind.startswith("udp")
        self.packets_sent_ = 0
        self.packets_received_ = 0
        self.bad_packets_ = 0
        self.closed_reason_: str | None = None
        self._spin_credit = 0
        self.polls_ = 0  # receive polls started (SPIN_S)

    # -- lifecycle
    def open(self) -> "Link":
        """Open the socket and start the receive and heartbeat threads; returns self."""
        if self._transport is not None:
            return self
        try:
            self._transport = _Udp(self.endpoint) if self.endpoint.kind.startswith("udp") else _Tcp(self.endpoint)
        except OSError as exc:
            raise LinkError(f"{self.url}: cannot open: {exc.strerror or exc}") from None
        if self.tlog_path is not None:
            self._tlog = TlogWriter(self.tlog_path)
        t = threading.Thread(target=self._rx_loop, name=f"mavlink-rx {self.endpoint}", daemon=True)
        t.start()
        self._threads.append(t)
        if self.heartbeat_interval_s:
            h = threading.Thread(target=self._hb_loop, name=f"mavlink-hb {self.endpoint}", daemon=True)
            h.start()
            self._threads.append(h)
        return self

    def close(self) -> None:
        """Stop the threads, close the socket and finish the tlog (idempotent)."""
        self._stop.set()
        if self._transport is not None and hasattr(self._transport, "wake"):
            self._transport.wake()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2 * RECV_POLL_S + 1.0)
        self._threads.clear()
        with self._sub_lock, _Spin.lock:            # a closed link answers nothing: release its responders
            _Spin.responders -= len(self._responders)
            self._responders.clear()
        if self._transport is not None:
            self._transport.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self) -> "Link":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) of our socket (useful with udpin:127.0.0.1:0)."""
        return self._transport.local_address

    # -- sending
    def encode(self, msg) -> bytes:
        """Pack ``msg`` into wire bytes (signed if signing is on); thread-safe."""
        with self._send_lock:
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def preencode(self, msgid: int, crc_extra: int, payload: bytes) -> PreEncoded:
        """Pack a message payload once for sending again and again (:class:`PreEncoded`, :meth:`frame`)."""
        return PreEncoded(msgid, crc_extra, payload, self.source_system, self.source_component,
                          self.signing_key is not None)

    def preencode_many(self, msgid: int, crc_extra: int, payloads) -> list[PreEncoded]:
        """:meth:`preencode` for many payloads at once (:meth:`PreEncoded.many`)."""
        return PreEncoded.many(msgid, crc_extra, payloads, self.source_system, self.source_component,
                               self.signing_key is not None)

    def frame(self, pre: PreEncoded) -> bytes:
        """Wire bytes of a :class:`PreEncoded` message: next packet sequence number, CRC, and on a signed
        link the MAVLink 2 signature (link id, timestamp + 1, SHA-256 of key + frame, 48 bits), exactly as
        pymavlink's ``pack`` would produce them; thread-safe."""
        with self._send_lock:
            mav = self.mav
            buf = pre.frame(mav.seq)
            mav.seq = (mav.seq + 1) % 256
            if pre.signed:
                sg = mav.signing
                buf += _SIG_HEAD.pack(sg.link_id, sg.timestamp)[:7]
                sg.timestamp += 1
                buf += hashlib.sha256(sg.secret_key + buf).digest()[:6]
        return bytes(buf)

    def preencoded_sender(self, system_id: int) -> Callable[[PreEncoded], None]:
        """``send(pre)`` for one vehicle: :meth:`send_preencoded` with everything that cannot change
        during a transfer looked up once (the upload's hot path: on a plain UDP link to one vehicle the
        function ends with the socket's own ``sendto``)."""
        tr = self._transport
        if (not isinstance(tr, _Udp) or self.endpoint.kind == "udpin" or self._tlog is not None
                or self.signing_key is not None or system_id not in self._addr_of):
            return functools.partial(self.send_preencoded, system_id=system_id)
        lock, mav, sendto = self._send_lock, self.mav, tr.sock.sendto
        addr = self._addr_of[system_id] or tr.default_addr

        def send(pre: PreEncoded) -> None:
            with lock:
                seq = mav.seq
                mav.seq = (seq + 1) % 256
            self.packets_sent_ += 1
            try:
                sendto(pre.frame(seq), addr)
            except OSError as exc:  # as _Udp.send: UDP is lossy anyway
                log.debug("sendto %s: %s", addr, exc)

        return send

    def send_preencoded(self, pre: PreEncoded, system_id: int | None = None) -> None:
        """Send a :class:`PreEncoded` message (see :meth:`frame`) to a vehicle or every peer."""
        if self._tlog is not None or self._transport is None or self.endpoint.kind == "udpin" \
                or system_id not in self._addr_of:
            self.send_bytes(self.frame(pre), system_id)
            return
        self._transport.send(self.frame(pre), self._addr_of[system_id])  # one vehicle on udpout/tcp, no tlog
        self.packets_sent_ += 1

    def send_bytes(self, buf: bytes, system_id: int | None = None) -> None:
        """Send packed bytes to a vehicle (its last address) or, with None, to every known peer."""
        tr = self._transport
        if tr is None:
            raise LinkError("link not open")
        if system_id is not None and system_id in self._addr_of:
            addrs = [self._addr_of[system_id]]
        elif self.endpoint.kind in ("udpin",):
            addrs = list(set(self._addr_of.values())) or [None]
        else:
            addrs = [None]
        if self._tlog is not None:
            self._tlog.write(buf)
        for a in addrs:
            tr.send(buf, a)
        self.packets_sent_ += 1

    def send(self, msg, system_id: int | None = None) -> bytes:
        """Encode and send one message (thread-safe); returns the bytes sent."""
        buf = self.encode(msg)
        self.send_bytes(buf, system_id if system_id is not None else getattr(msg, "target_system", None) or None)
        return buf

    def send_heartbeat(self) -> None:
        """One GCS HEARTBEAT (type GCS, autopilot INVALID) to every peer."""
        self.send(self.mav.heartbeat_encode(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0))

    # -- receiving
    def subscribe(self, callback: Callable[[Any], None], types: str | Iterable[str] | None = None,
                  system_id: int | None = None) -> int:
        """Call ``callback(msg)`` in the receive thread for each matching message; returns a handle.

        ``types``: message type name(s), None for all; ``system_id``: source system, None for any.
        The callback must be quick and must not block (it delays every other message).
        """
        sub = _Sub(callback, _types(types), system_id, next(self._sub_ids))
        with self._sub_lock:
            if sub.types is None:
                self._subs_any = self._subs_any + (sub,)
            else:
                for t in sub.types:
                    self._subs_by_type[t] = self._subs_by_type.get(t, ()) + (sub,)
        return sub.id

    def set_responder(self, system_id: int, mission_type: int, fn: Callable[[Any], int] | None,
                      owner: int | None = None) -> None:
        """Answer-first hook for MISSION_REQUEST(_INT) of ``mission_type`` from ``system_id`` (issue 6:
        "answer each request the moment it arrives"): on the UDP fast path ``fn(seq, target_system)``
        runs in the receive thread as soon as the datagram is checked (CRC, signature), before a message
        object exists or anything is dispatched. It
        returns a false value (not answered), True (answered: subscribers see the request with
        ``answered`` True) or :data:`CONSUMED` (answered and booked: the subscription ``owner`` is not
        called for it; every other subscriber still is). ``fn`` None removes the hook. Requests parsed
        by pymavlink (TCP, or signed packets the fast path passes on) reach subscribers only."""
        key = (int(system_id), int(mission_type))
        with self._sub_lock, _Spin.lock:
            if fn is None:
                _Spin.responders -= self._responders.pop(key, None) is not None
            else:
                _Spin.responders += key not in self._responders
                self._responders[key] = (fn, owner)
                self._spin_credit = SPIN_CREDIT if self._fast_path and _Spin.cpu_free() else 0

    def unsubscribe(self, handle: int) -> None:
        """Remove a subscription (idempotent)."""
        with self._sub_lock:
            self._subs_any = tuple(s for s in self._subs_any if s.id != handle)
            for t, subs in list(self._subs_by_type.items()):
                self._subs_by_type[t] = tuple(s for s in subs if s.id != handle)

    def wait_for(self, types: str | Iterable[str] | None = None, system_id: int | None = None,
                 timeout: float = 1.0, predicate: Callable[[Any], bool] | None = None):
        """Block until the next matching message arrives (or ``timeout`` s pass: returns None)."""
        got: list = []
        ev = threading.Event()

        def cb(msg):
            if not got and (predicate is None or predicate(msg)):
                got.append(msg)
                ev.set()

        h = self.subscribe(cb, types, system_id)
        try:
            ev.wait(timeout)
        finally:
            self.unsubscribe(h)
        return got[0] if got else None

    def request(self, msg, types: str | Iterable[str], system_id: int | None = None, timeout: float = 1.0,
                predicate: Callable[[Any], bool] | None = None):
        """Send ``msg`` and wait for the first matching answer (subscribed *before* sending, so a
        fast answer is never missed); returns it or None after ``timeout`` s."""
        got: list = []
        ev = threading.Event()

        def cb(m):
            if not got and (predicate is None or predicate(m)):
                got.append(m)
                ev.set()

        h = self.subscribe(cb, types, system_id)
        try:
            self.send(msg, system_id)
            ev.wait(timeout)
        finally:
            self.unsubscribe(h)
        return got[0] if got else None

    def wait_vehicle(self, system_id: int | None = None, timeout: float = VEHICLE_WAIT_S) -> "VehicleLink":
        """Wait for a vehicle's HEARTBEAT (a given system id, or the first one) and return its VehicleLink."""
        deadline = time.monotonic() + timeout
        with self._vehicle_cv:
            while True:
                if system_id is None and self.vehicles:
                    info = min(self.vehicles.values(), key=lambda v: v.system_id)
                    return VehicleLink(self, info.system_id, info.component_id)
                if system_id is not None and system_id in self.vehicles:
                    return VehicleLink(self, system_id, self.vehicles[system_id].component_id)
                left = deadline - time.monotonic()
                if left <= 0:
                    who = "a vehicle" if system_id is None else f"vehicle {system_id}"
                    raise LinkError(f"{self.url}: no HEARTBEAT from {who} within {timeout:g} s")
                self._vehicle_cv.wait(min(left, 0.5))

    def vehicle(self, system_id: int, component_id: int = 1) -> "VehicleLink":
        """A VehicleLink for a known system id without waiting (component from its heartbeat if seen)."""
        info = self.vehicles.get(system_id)
        return VehicleLink(self, system_id, info.component_id if info else component_id)

    # -- threads
    def _parser_for(self, addr):
        p = self._parsers.get(addr)
        if p is None:
            p = mavlink2.MAVLink(None, self.source_system, self.source_component)
            p.robust_parsing = True
            if self.signing_key is not None:
                configure_signing(p, self.signing_key, self.signing_link_id, True, self.allow_unsigned_ids)
            self._parsers[addr] = p
        return p

    def _rx_loop(self) -> None:
        tr = self._transport
        signed = self.signing_key is not None
        fast = self._fast_path
        udpin = self.endpoint.kind == "udpin"
        stop = self._stop
        # UDP: the socket's own recvfrom, no Python frame in between (the hot path returns here right
        # after its send, and on a 2-core machine the vehicle often waits for exactly that)
        udp = isinstance(tr, _Udp)
        recv = functools.partial(tr.sock.recvfrom, MAX_DATAGRAM) if udp else tr.recv
        poll = functools.partial(tr.sock.recvfrom, MAX_DATAGRAM, socket.MSG_DONTWAIT) if udp else None
        clock = time.perf_counter
        spin_until = 0.0
        while not stop._flag:  # (Event.is_set without its Python frame)
            try:
                if spin_until:
                    try:
                        data, addr = poll()
                    except BlockingIOError:
                        if clock() < spin_until:
                            continue
                        spin_until = 0.0
                        self._spin_credit -= SPIN_MISS_COST
                        continue
                    spin_until = 0.0
                    if self._spin_credit < SPIN_CREDIT:
                        self._spin_credit += 1
                else:
                    data, addr = recv()
            except (socket.timeout, TimeoutError, BlockingIOError):
                continue
            except OSError as exc:
                if not self._stop.is_set():
                    self.closed_reason_ = str(exc)
                    log.warning("%s: receive failed: %s", self.url, exc)
                return
            if not data:
                continue  # close()'s wake-up (or an empty datagram)
            now_wall = time.time() if self._tlog is not None else 0.0
            if fast:
                req = peek_request(data, signed)  # looks at the message id first: None for anything else
                if req is not None and (not signed or _check_signature_first(self._parser_for(addr), data,
                                                                           data[5], data[6])):
                    src = data[5]
                    r = self._responders.get((src, req[4]))
                    answered, skip = False, None
                    if r is not None:  # answer first (the item leaves now), dispatch after
                        fn, owner = r
                        subs = self._subs_by_type.get(req[0], ())
                        alone = (len(subs) == 1 and subs[0].id == owner and not self._subs_any
                                 and self._tlog is None and src != self.source_system)
                        if udpin:
                            self._addr_of[src] = addr
                        if alone:
                            self.packets_received_ += 1  # (counted now: nothing but the return after the send)
                        try:
                            answered = fn(req[1], req[2])
                        except Exception:  # a responder's bug must not stop the link
                            log.exception("responder %r failed", fn)
                        if answered and self._spin_credit > 0 and _Spin.ok():  # the next request is due soon
                            spin_until = clock() + SPIN_S
                            self.polls_ += 1
                        if answered == CONSUMED:
                            if alone:  # nobody else to tell: back to the socket at once
                                continue
                            skip = owner
                        if alone:
                            self.packets_received_ -= 1  # _handle counts it
                    m = _request_msg(req, data)
                    m.answered = answered
                    self._handle(m, addr, now_wall, skip)
                    continue
                # anything else (and a request whose signature fails: pymavlink's parser rejects it) below
            try:
                msgs = self._parser_for(addr).parse_buffer(data) or ()
            except Exception as exc:  # robust_parsing makes this rare; never kill the thread
                self.bad_packets_ += 1
                log.debug("parse error from %s: %s", addr, exc)
                self._parsers.pop(addr, None)
                continue
            for msg in msgs:
                self._handle(msg, addr, now_wall)

    def _handle(self, msg, addr, now_wall, skip: int | None = None) -> None:
        mtype = msg.get_type()
        if mtype in ("BAD_DATA", "UNKNOWN"):
            if mtype == "BAD_DATA":
                self.bad_packets_ += 1
            return
        self.packets_received_ += 1
        if self._tlog is not None:
            self._tlog.write(msg.get_msgbuf(), now_wall)
        src = msg.get_srcSystem()
        if src == self.source_system:
            return  # our own packets echoed (broadcast setups)
        if self.endpoint.kind == "udpin":
            self._addr_of[src] = addr
        else:
            self._addr_of.setdefault(src, None)
        if mtype == "HEARTBEAT" and msg.autopilot != MAV_AUTOPILOT_INVALID and msg.type != MAV_TYPE_GCS:
            with self._vehicle_cv:
                info = self.vehicles.get(src)
                if info is None:
                    info = self.vehicles[src] = VehicleInfo(src, msg.get_srcComponent(), addr)
                info.heartbeat, info.last_heartbeat, info.address = msg, time.monotonic(), addr
                self._vehicle_cv.notify_all()
        for sub in self._subs_by_type.get(mtype, ()) + self._subs_any:
            if (sub.sysid is None or sub.sysid == src) and sub.id != skip:
                try:
                    sub.callback(msg)
                except Exception:  # a subscriber's bug must not stop the link
                    log.exception("subscriber %r failed on %s", sub.callback, mtype)

    def _hb_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.send_heartbeat()
            except Exception as exc:  # pragma: no cover - socket closed under us
                log.debug("heartbeat: %s", exc)
            self._stop.wait(self.heartbeat_interval_s)


class VehicleLink:
    """One vehicle (system id, autopilot component) on a :class:`Link`: send to it, hear from it.

    The handle the protocol clients take (:class:`sitl.gcs.transfer.MissionClient`,
    :class:`sitl.gcs.command_client.CommandClient`) and the monitor uses for telemetry.
    """

    def __init__(self, link: Link, system_id: int, component_id: int = 1):
        self.link = link
        self.system_id = int(system_id)
        self.component_id = int(component_id)

    def __repr__(self) -> str:
        return f"VehicleLink({self.link.url!r}, sysid={self.system_id}, compid={self.component_id})"

    @property
    def mav(self):
        """The link's pymavlink codec (build messages with ``v.mav.<name>_encode(...)``)."""
        return self.link.mav

    @property
    def info(self) -> VehicleInfo | None:
        return self.link.vehicles.get(self.system_id)

    def heartbeat_age(self) -> float:
        """Seconds since this vehicle's last HEARTBEAT (inf if never heard)."""
        info = self.info
        return float("inf") if info is None or not info.last_heartbeat else time.monotonic() - info.last_heartbeat

    def encode(self, msg) -> bytes:
        return self.link.encode(msg)

    def send(self, msg) -> bytes:
        """Encode and send a message to this vehicle (thread-safe)."""
        buf = self.link.encode(msg)
        self.link.send_bytes(buf, self.system_id)
        return buf

    def send_bytes(self, buf: bytes) -> None:
        self.link.send_bytes(buf, self.system_id)

    def send_preencoded(self, pre: PreEncoded) -> None:
        """Send a :class:`PreEncoded` message to this vehicle (sequence number, CRC, signature added)."""
        self.link.send_preencoded(pre, self.system_id)

    def preencoded_sender(self) -> Callable[[PreEncoded], None]:
        """:meth:`Link.preencoded_sender` for this vehicle."""
        return self.link.preencoded_sender(self.system_id)

    def subscribe(self, callback, types=None) -> int:
        """Callback in the receive thread for this vehicle's messages of ``types`` (None: all)."""
        return self.link.subscribe(callback, types, self.system_id)

    def set_responder(self, mission_type: int, fn: Callable[[Any], int] | None, owner: int | None = None) -> None:
        """:meth:`Link.set_responder` for this vehicle's requests."""
        self.link.set_responder(self.system_id, mission_type, fn, owner)

    def unsubscribe(self, handle: int) -> None:
        self.link.unsubscribe(handle)

    def wait_for(self, types=None, timeout: float = 1.0, predicate=None):
        """Next message from this vehicle of ``types`` (None after ``timeout`` s)."""
        return self.link.wait_for(types, self.system_id, timeout, predicate)

    def request(self, msg, types, timeout: float = 1.0, predicate=None):
        """Send ``msg`` to this vehicle and wait for its first matching answer (None after ``timeout`` s)."""
        return self.link.request(msg, types, self.system_id, timeout, predicate)


def connect_vehicle(url: str, system_id: int | None = None, timeout: float = VEHICLE_WAIT_S, **link_kwargs) -> VehicleLink:
    """Open a :class:`Link` on ``url`` and wait for a vehicle's HEARTBEAT; close the link via ``v.link.close()``."""
    link = Link(url, **link_kwargs).open()
    try:
        return link.wait_vehicle(system_id, timeout)
    except BaseException:
        link.close()
        raise
