"""MAVLink 2 message signing on the vehicle side (issue 8 part 4; MAVLink "Message Signing").

With a key, the vehicle accepts only packets signed with it; a packet whose
timestamp is not newer than the last one accepted on its stream (link id,
system, component) is a replay and is dropped, as is a new stream more than
one minute behind the vehicle's clock. Unlike pymavlink's own check, the
signature is verified BEFORE the stream's timestamp advances, so a forged
packet cannot poison a stream. Outgoing packets are signed with the same key.
Keys are 32 bytes from a file that only its owner may read (:func:`load_key`, which is
:func:`sitl.mavlink.signing.load_signing_key`).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.signing import SigningKeyError, load_signing_key

KEY_BYTES = 32
SIGNING_EPOCH = 1420070400  # 2015-01-01 UTC; timestamps count 10 us since then
NEW_STREAM_SLACK = 6000 * 1000  # one minute in 10 us units


# Key files: the project's one loader (sitl.mavlink.signing, shared with the uploader): 32 raw bytes or 64 hex
# digits from a file only its owner may read or write.
load_key = load_signing_key
KeyFileError = SigningKeyError


def now_timestamp() -> int:
    """The signing clock: 10 us units since 2015-01-01."""
    return int((time.time() - SIGNING_EPOCH) * 100000)


def make_signing(key: bytes) -> "mavlink.MAVLinkSigning":
    """A signing state shared by all parsers and the sender of one vehicle."""
    s = mavlink.MAVLinkSigning()
    s.secret_key = bytes(key)
    s.sign_outgoing = True
    s.timestamp = now_timestamp()
    s.link_id = 0
    s.allow_unsigned_callback = lambda mav, msg_id: False
    return s


class VerifyingMAVLink(mavlink.MAVLink):
    """pymavlink's codec with a signature check that verifies before it records the timestamp."""

    def check_signature(self, msgbuf, srcSystem, srcComponent) -> bool:  # noqa: N803 (pymavlink's names)
        """Signature first, then the stream timestamp (MAVLink "Message Signing")."""
        sg = self.signing
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        h = hashlib.new("sha256")
        h.update(sg.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            sg.badsig_count += 1
            return False
        key = (msgbuf[-13], srcSystem, srcComponent)
        last = sg.stream_timestamps.get(key)
        if last is not None:
            if timestamp <= last:
                sg.reject_count += 1
                return False
        elif timestamp + NEW_STREAM_SLACK < sg.timestamp:
            sg.reject_count += 1
            return False
        sg.stream_timestamps[key] = timestamp
        sg.timestamp = max(sg.timestamp, timestamp)
        sg.goodsig_count += 1
        return True


def write_key(path: str | Path, key: bytes | None = None) -> bytes:
    """Create an owner-only key file (tests and ``missionplan sim`` users); returns the key."""
    key = os.urandom(KEY_BYTES) if key is None else key
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)  # mode 0600
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(key)
        os.replace(tmp, path)  # atomic, like missionplan.core.fileio, but owner-only
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return key
