"""The upload's hot path: X.25 CRC at C speed, pre-encoded frames, requests decoded raw, receive polling.

:class:`PreEncoded` packs a message once (issue 6: "item pre-encoded"): per send only the packet
sequence number, the CRC (patched by table) and the signature change. :func:`peek_request`
recognises a MISSION_REQUEST(_INT) datagram by its message id before pymavlink sees it (CRC checked
at C speed), so that a responder (:meth:`sitl.mavlink.link.Link.set_responder`) answers before any
message object or dispatch exists. :class:`Polling` decides when a receive thread polls for the next
request instead of blocking (:data:`SPIN_S`). :class:`sitl.mavlink.link.Link` uses all of it.
"""

from __future__ import annotations

import binascii
import hashlib
import os
import struct
import threading

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: A responder's result (:meth:`sitl.mavlink.link.Link.set_responder`): answered, and its owner needs no dispatch.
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


class Polling:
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
    with Polling.lock:
        Polling.peers += delta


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


MAVLINK2_STX = mavlink.PROTOCOL_MARKER_V2
IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN  # link id (1) + timestamp (6) + signature (6)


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

    The frame is built with packet sequence number 0; :meth:`sitl.mavlink.link.Link.frame`
    patches per send only what changes: the sequence number, the CRC (XOR of
    the stored one with a per-length table, :func:`_seq_crc_delta`) and, on a
    signed link, the signature (SHA-256 over a fresh timestamp). Built by
    :meth:`sitl.mavlink.link.Link.preencode` from a payload (trailing zero bytes are stripped as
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
        """The unsigned frame with packet sequence number ``seq`` (signing: :func:`sign_frame`)."""
        b = bytearray(self.template)
        b[4] = seq
        c = self.crc0 ^ self.delta[seq]
        b[-2] = c & 0xFF
        b[-1] = c >> 8
        return b


_SIG_HEAD = struct.Struct("<BQ")


def sign_frame(frame: bytearray, signing) -> bytes:
    """``frame`` with its MAVLink 2 signature appended (link id, timestamp + 1, SHA-256 of key + frame, 48 bits),
    as pymavlink's ``pack`` adds it; ``signing`` is the sender's ``MAVLinkSigning`` (its timestamp moves)."""
    frame += _SIG_HEAD.pack(signing.link_id, signing.timestamp)[:7]
    signing.timestamp += 1
    frame += hashlib.sha256(signing.secret_key + frame).digest()[:6]
    return bytes(frame)


_FAST_TYPES = {mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: "MISSION_REQUEST",
               mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: "MISSION_REQUEST_INT"}
_FAST_CRC_EXTRA = {k: mavlink.mavlink_map[k].crc_extra for k in _FAST_TYPES}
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
    return None if r is None else request_msg(r, data)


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


def request_msg(r, data) -> FastMissionRequest:
    m = FastMissionRequest()
    m._type, m.seq, m.target_system, m.target_component, m.mission_type = r
    m.answered = False
    m._src, m._comp, m._buf = data[5], data[6], data
    return m

