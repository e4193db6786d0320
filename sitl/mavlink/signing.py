"""MAVLink 2 signing keys (issue 8 part 4): 32 bytes from an owner-only file.

A key file holds either the 32 raw key bytes or 64 hexadecimal characters
(optionally followed by a newline). Files that the group or anyone else may
read or write are refused, as ssh refuses private keys: a signing key that
other users can read keeps nobody out.

Both sides use it: the uploader/monitor (:class:`sitl.mavlink.link.Link`) and the
simulated autopilot (``--signing-key`` on ``sim``). Signing itself is
pymavlink's (``MAVLink.signing``, as ``mavutil.mavfile.setup_signing`` sets it
up); :func:`configure_signing` applies the same settings to a bare
``MAVLink`` codec object and :func:`make_signing` builds a signing state that several
codecs share (:class:`VerifyingMAVLink`, the simulated autopilot's), both with the
signature checked before a stream's timestamp moves (:func:`verify_signature`;
pymavlink checks it after, so one forged packet with a future timestamp would lock
out the genuine sender). A packet whose timestamp is not newer than the last one
accepted on its stream (link id, system, component) is a replay and is dropped, as
is a new stream more than one minute behind the receiver's clock.
"""

from __future__ import annotations

import hashlib
import os
import stat
import struct
import time
import types
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from missionplan.core.errors import InputError

KEY_LEN = 32
#: Seconds between the Unix epoch and MAVLink's signing epoch (1 Jan 2015).
SIGNING_EPOCH_OFFSET_S = 1420070400
#: How far (10 us units: one minute) a new stream's first timestamp may lag the receiver's clock.
NEW_STREAM_SLACK = 6000 * 1000
#: Messages accepted unsigned by a signed GCS link (MAVProxy lets RADIO_STATUS through too).
DEFAULT_ALLOW_UNSIGNED_IDS = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


class SigningKeyError(InputError):
    """A signing key file that is missing, unsafe, or not 32 bytes."""


def load_signing_key(path: str | Path) -> bytes:
    """Read a 32-byte MAVLink 2 signing key from an owner-only file (issue 8 part 4).

    Raises :class:`SigningKeyError` (an ``InputError``: exit code 2 from the CLI)
    when the file is missing, readable or writable by group/others, or does not
    hold exactly 32 bytes (raw) or 64 hex digits.
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise SigningKeyError(p, None, f"cannot read signing key: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(p, None, "signing key is not a regular file")
    if st.st_mode & 0o077:
        raise SigningKeyError(
            p, None,
            f"signing key file is accessible by group/others (mode {stat.S_IMODE(st.st_mode):04o}); "
            f"run: chmod 600 {p}")
    data = p.read_bytes()
    if len(data) == KEY_LEN:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(p, None, f"signing key must be {KEY_LEN} raw bytes or {2 * KEY_LEN} hex digits, "
                                   f"got {len(data)} bytes")


def write_signing_key(path: str | Path, key: bytes | None = None) -> bytes:
    """Create an owner-only key file (mode 0600) holding ``key`` (random if None); returns the key."""
    key = os.urandom(KEY_LEN) if key is None else bytes(key)
    if len(key) != KEY_LEN:
        raise ValueError(f"signing key must be {KEY_LEN} bytes")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, key)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.chmod(tmp, 0o600)
    os.replace(tmp, p)
    return key


def initial_timestamp() -> int:
    """Signing timestamp for now: 10 microsecond units since 1 Jan 2015 (MAVLink signing spec)."""
    return int(max(time.time() - SIGNING_EPOCH_OFFSET_S, 0) * 100_000)


_TIMESTAMP = struct.Struct("<IH")


def verify_signature(mav, msgbuf, src_system, src_component) -> bool:
    """pymavlink's ``check_signature`` with the signature checked BEFORE the stream timestamp
    advances: in pymavlink's own order a forged packet with a future timestamp poisons the
    stream, and every genuine packet after it is rejected as a replay."""
    h = hashlib.new("sha256")
    h.update(mav.signing.secret_key)
    h.update(msgbuf[:-6])
    if h.digest()[:6] != bytes(msgbuf[-6:]):
        return False
    link_id = msgbuf[-13]
    tlow, thigh = _TIMESTAMP.unpack(bytes(msgbuf[-12:-6]))
    timestamp = tlow + (thigh << 32)
    key = (link_id, src_system, src_component)
    last = mav.signing.stream_timestamps.get(key)
    if last is not None:
        if timestamp <= last:
            return False  # replay
    elif timestamp + NEW_STREAM_SLACK < mav.signing.timestamp:
        return False  # a new stream more than a minute behind our clock
    mav.signing.stream_timestamps[key] = timestamp
    mav.signing.timestamp = max(mav.signing.timestamp, timestamp)
    return True


def configure_signing(mav, key: bytes, link_id: int = 0, sign_outgoing: bool = True,
                      allow_unsigned_ids: frozenset[int] | None = None) -> None:
    """Apply pymavlink's ``setup_signing`` settings to a bare ``MAVLink`` codec object.

    ``allow_unsigned_ids``: message ids accepted without a (valid) signature; None
    or empty rejects every unsigned or wrongly signed packet. Replays (timestamps
    not newer than the last one of that stream) are rejected by pymavlink.
    """
    allowed = frozenset(allow_unsigned_ids or ())
    mav.signing.secret_key = bytes(key)
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.link_id = int(link_id) & 0xFF
    mav.signing.timestamp = initial_timestamp()
    mav.signing.allow_unsigned_callback = (lambda _mav, msg_id: msg_id in allowed) if allowed else None
    mav.check_signature = types.MethodType(verify_signature, mav)


def make_signing(key: bytes) -> "mavlink.MAVLinkSigning":
    """A signing state for the codecs (:class:`VerifyingMAVLink`) that share it: all the parsers and the
    sender of one simulated vehicle. Signs what it sends; accepts only packets signed with ``key``."""
    s = mavlink.MAVLinkSigning()
    s.secret_key = bytes(key)
    s.sign_outgoing = True
    s.timestamp = initial_timestamp()
    s.link_id = 0
    s.allow_unsigned_callback = lambda _mav, _msg_id: False
    return s


class VerifyingMAVLink(mavlink.MAVLink):
    """pymavlink's codec with :func:`verify_signature` (the signature checked before the timestamp is recorded)."""

    check_signature = verify_signature
