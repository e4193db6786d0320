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
not MAV_AUTOPILOT_INVALID and whose type is not MAV_TYPE_GCS). The ground station uses
its own system id (default 255, component 190 = MAV_COMP_ID_MISSIONPLANNER)
and sends a 1 Hz GCS heartbeat.

A receive thread parses every datagram with pymavlink's codec and hands each
message, *in that thread*, to the subscribers registered for its type and
source system: a protocol client can therefore answer a request the moment
it arrives (the way MAVSDK beats MAVProxy on upload speed,
``docs/ardupilot.md`` "Upload speed"). :meth:`Link.send` is
thread-safe; :meth:`Link.encode` packs a message once so that the bytes can be
sent again and again.

The upload hot path (issue 6) is :mod:`sitl.mavlink.fastpath`: requests are recognised before
pymavlink sees them and answered at once by a responder (:meth:`Link.set_responder`) with
pre-encoded items (:meth:`Link.preencode_many`). Sockets are :mod:`sitl.mavlink.transports`.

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
records every packet both ways as pymavlink/MAVProxy ``.tlog`` (:mod:`sitl.mavlink.tlog`: 8-byte
big-endian microsecond Unix time + raw packet); the file is written beside
its final name and renamed into place on :meth:`Link.close`.
"""

from __future__ import annotations

import functools
import logging
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink import fastpath
from sitl.mavlink.dispatch import Subscriptions
from sitl.mavlink.fastpath import (CONSUMED, SPIN_CREDIT, SPIN_MISS_COST, Polling, PreEncoded, peek_request,
                                   request_msg, sign_frame)
from sitl.mavlink.protocol import AUTOPILOT_INVALID, COMP_ID_MISSIONPLANNER, MAV_TYPE_GCS
from sitl.mavlink.signing import DEFAULT_ALLOW_UNSIGNED_IDS, configure_signing, verify_signature
from sitl.mavlink.tlog import TlogWriter
from sitl.mavlink.transports import MAX_DATAGRAM, RECV_POLL_S, Endpoint, UdpTransport, open_transport

log = logging.getLogger(__name__)

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = COMP_ID_MISSIONPLANNER
HEARTBEAT_INTERVAL_S = 1.0
VEHICLE_WAIT_S = 10.0  # default wait for a vehicle's first HEARTBEAT


class LinkError(Exception):
    """A connection that cannot be opened or a vehicle that does not show up."""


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


@dataclass
class VehicleInfo:
    """What the link knows of one vehicle (updated by the receive thread)."""

    system_id: int
    component_id: int
    address: Any
    heartbeat: Any = None
    last_heartbeat: float = 0.0  # time.monotonic() of the last HEARTBEAT


class Link:
    """One MAVLink connection (socket) shared by any number of vehicles and protocol clients.

    Parameters are fixed in the constructor; :meth:`open` (or ``with``) starts
    the socket, the receive thread and the GCS heartbeat.

    Attributes after open: ``endpoint``, ``local_address``, ``vehicles`` (dict
    sysid -> :class:`VehicleInfo`), counters ``packets_sent_``,
    ``packets_received_``, ``bad_packets_`` (CRC/signature failures),
    ``polls_`` (receive polls after answered requests, :data:`sitl.mavlink.fastpath.SPIN_S`).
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
        self.mav = mavlink.MAVLink(None, self.source_system, self.source_component)
        self.mav.robust_parsing = True
        if self.signing_key is not None:
            configure_signing(self.mav, self.signing_key, signing_link_id, True, allow_unsigned_ids)
        self.vehicles: dict[int, VehicleInfo] = {}
        self._addr_of: dict[int, Any] = {}
        self._parsers: dict[Any, Any] = {}
        self._send_lock = threading.Lock()
        self._subs = Subscriptions()
        self._vehicle_cv = threading.Condition()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._transport = None
        self._tlog: TlogWriter | None = None
        # the hot path of uploads: decode requests without pymavlink (UDP datagrams; on a signed link the
        # signature is checked against the same per-peer stream state pymavlink's parser keeps)
        self._fast_path = self.endpoint.kind.startswith("udp")
        self._udpin = self.endpoint.kind == "udpin"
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
            self._transport = open_transport(self.endpoint)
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
        self._subs.clear_responders()  # a closed link answers nothing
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
                return sign_frame(buf, mav.signing)
        return bytes(buf)

    def preencoded_sender(self, system_id: int) -> Callable[[PreEncoded], None]:
        """``send(pre)`` for one vehicle: :meth:`send_preencoded` with everything that cannot change
        during a transfer looked up once (the upload's hot path: on a plain UDP link to one vehicle the
        function ends with the socket's own ``sendto``)."""
        tr = self._transport
        if (not isinstance(tr, UdpTransport) or self._udpin or self._tlog is not None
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
            except OSError as exc:  # as UdpTransport.send: UDP is lossy anyway
                log.debug("sendto %s: %s", addr, exc)

        return send

    def send_preencoded(self, pre: PreEncoded, system_id: int | None = None) -> None:
        """Send a :class:`PreEncoded` message (see :meth:`frame`) to a vehicle or every peer."""
        if self._tlog is not None or self._transport is None or self._udpin or system_id not in self._addr_of:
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
        elif self._udpin:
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
        self.send(self.mav.heartbeat_encode(MAV_TYPE_GCS, AUTOPILOT_INVALID, 0, 0, 0))

    # -- receiving
    def subscribe(self, callback: Callable[[Any], None], types: str | Iterable[str] | None = None,
                  system_id: int | None = None) -> int:
        """Call ``callback(msg)`` in the receive thread for each matching message; returns a handle.

        ``types``: message type name(s), None for all; ``system_id``: source system, None for any.
        The callback must be quick and must not block (it delays every other message).
        """
        return self._subs.add(callback, types, system_id)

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
        self._subs.set_responder((int(system_id), int(mission_type)), fn, owner)
        if fn is not None:
            self._spin_credit = SPIN_CREDIT if self._fast_path and Polling.cpu_free() else 0

    def unsubscribe(self, handle: int) -> None:
        """Remove a subscription (idempotent)."""
        self._subs.remove(handle)

    def wait_for(self, types: str | Iterable[str] | None = None, system_id: int | None = None,
                 timeout: float = 1.0, predicate: Callable[[Any], bool] | None = None):
        """Block until the next matching message arrives (or ``timeout`` s pass: returns None)."""
        return self._first(None, types, system_id, timeout, predicate)

    def request(self, msg, types: str | Iterable[str], system_id: int | None = None, timeout: float = 1.0,
                predicate: Callable[[Any], bool] | None = None):
        """Send ``msg`` and wait for the first matching answer (subscribed *before* sending, so a
        fast answer is never missed); returns it or None after ``timeout`` s."""
        return self._first(msg, types, system_id, timeout, predicate)

    def _first(self, msg, types, system_id, timeout, predicate):
        got: list = []
        ev = threading.Event()

        def cb(m):
            if not got and (predicate is None or predicate(m)):
                got.append(m)
                ev.set()

        h = self.subscribe(cb, types, system_id)
        try:
            if msg is not None:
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
            p = mavlink.MAVLink(None, self.source_system, self.source_component)
            p.robust_parsing = True
            if self.signing_key is not None:
                configure_signing(p, self.signing_key, self.signing_link_id, True, self.allow_unsigned_ids)
            self._parsers[addr] = p
        return p

    def _rx_loop(self) -> None:
        """The receive thread: each datagram to the fast path (a request answered at once) or to pymavlink."""
        tr = self._transport
        signed = self.signing_key is not None
        fast = self._fast_path
        stop = self._stop
        # UDP: the socket's own recvfrom, no Python frame in between (the hot path returns here right
        # after its send, and on a 2-core machine the vehicle often waits for exactly that)
        udp = isinstance(tr, UdpTransport)
        recv = functools.partial(tr.sock.recvfrom, MAX_DATAGRAM) if udp else tr.recv
        poll = functools.partial(tr.sock.recvfrom, MAX_DATAGRAM, socket.MSG_DONTWAIT) if udp else None
        spin_until = 0.0
        while not stop._flag:  # (Event.is_set without its Python frame)
            try:
                if spin_until:
                    data, addr, spin_until = self._poll(poll, spin_until)
                else:
                    data, addr = recv()
            except (socket.timeout, TimeoutError, BlockingIOError):
                continue
            except OSError as exc:
                if not stop.is_set():
                    self.closed_reason_ = str(exc)
                    log.warning("%s: receive failed: %s", self.url, exc)
                return
            if not data:
                continue  # nothing yet while polling, close()'s wake-up, or an empty datagram
            now_wall = time.time() if self._tlog is not None else 0.0
            if fast:
                req = peek_request(data, signed)  # looks at the message id first: None for anything else
                if req is not None and (not signed or verify_signature(self._parser_for(addr), data, data[5],
                                                                       data[6])):
                    spin_until = self._on_fast_request(req, data, addr, now_wall)
                    continue
                # anything else (and a request whose signature fails: pymavlink's parser rejects it) below
            self._parse(data, addr, now_wall)

    def _poll(self, poll, spin_until: float) -> tuple[bytes | None, Any, float]:
        """One non-blocking receive while polling: (data or None, address, when polling ends; 0.0: it has).
        A poll that finds a datagram earns credit, one that times out costs some (:data:`SPIN_CREDIT`)."""
        try:
            data, addr = poll()
        except BlockingIOError:
            if time.perf_counter() < spin_until:
                return None, None, spin_until
            self._spin_credit -= SPIN_MISS_COST
            return None, None, 0.0
        if self._spin_credit < SPIN_CREDIT:
            self._spin_credit += 1
        return data, addr, 0.0

    def _on_fast_request(self, req, data: bytes, addr, now_wall: float) -> float:
        """A MISSION_REQUEST(_INT) checked on the fast path (:func:`peek_request`): its responder answers first
        (the item leaves now), subscribers hear of it after. Returns when to stop polling for the next
        request (0.0: block instead)."""
        src = data[5]
        subs = self._subs
        r = subs.responders.get((src, req[4]))
        answered, skip, spin_until = False, None, 0.0
        if r is not None:
            fn, owner = r
            of_type = subs.by_type.get(req[0], ())
            alone = (len(of_type) == 1 and of_type[0].id == owner and not subs.any
                     and self._tlog is None and src != self.source_system)
            if self._udpin:
                self._addr_of[src] = addr
            if alone:
                self.packets_received_ += 1  # (counted now: nothing but the return after the send)
            try:
                answered = fn(req[1], req[2])
            except Exception:  # a responder's bug must not stop the link
                log.exception("responder %r failed", fn)
            if answered and self._spin_credit > 0 and Polling.ok():  # the next request is due soon
                spin_until = time.perf_counter() + fastpath.SPIN_S
                self.polls_ += 1
            if answered == CONSUMED:
                if alone:  # nobody else to tell: back to the socket at once
                    return spin_until
                skip = owner
            if alone:
                self.packets_received_ -= 1  # _handle counts it
        m = request_msg(req, data)
        m.answered = answered
        self._handle(m, addr, now_wall, skip)
        return spin_until

    def _parse(self, data: bytes, addr, now_wall: float) -> None:
        """A datagram through pymavlink's parser (the one of its sender's address), each message dispatched."""
        try:
            msgs = self._parser_for(addr).parse_buffer(data) or ()
        except Exception as exc:  # robust_parsing makes this rare; never kill the thread
            self.bad_packets_ += 1
            log.debug("parse error from %s: %s", addr, exc)
            self._parsers.pop(addr, None)
            return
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
        if self._udpin:
            self._addr_of[src] = addr
        else:
            self._addr_of.setdefault(src, None)
        if mtype == "HEARTBEAT" and msg.autopilot != AUTOPILOT_INVALID and msg.type != MAV_TYPE_GCS:
            with self._vehicle_cv:
                info = self.vehicles.get(src)
                if info is None:
                    info = self.vehicles[src] = VehicleInfo(src, msg.get_srcComponent(), addr)
                info.heartbeat, info.last_heartbeat, info.address = msg, time.monotonic(), addr
                self._vehicle_cv.notify_all()
        self._subs.deliver(msg, mtype, src, skip)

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

    def send(self, msg) -> bytes:
        """Encode and send a message to this vehicle (thread-safe)."""
        buf = self.link.encode(msg)
        self.link.send_bytes(buf, self.system_id)
        return buf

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
