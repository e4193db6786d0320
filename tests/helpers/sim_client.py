"""A small retrying MAVLink ground client for the simulated-autopilot tests (not the project's uploader).

It resends quickly on silence so that transfers survive heavy loss on loopback:
MISSION_COUNT until the first request, then the requested item (and the next
one, unasked) whenever the link goes quiet for ``RETRY_S``.
"""

from __future__ import annotations

import os
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink import mavutil

from sitl.mavlink.protocol import MissionItem

RETRY_S = 0.03
NO_SPACE_RETRY_S = 1.0


def mavlink2_connection(url: str, **kw):
    """A pymavlink connection speaking MAVLink 2 from its first packet (needed for signing).

    mavutil picks the wire version from the MAVLINK20 environment variable when it
    loads a dialect; set it for this connection only and restore the global dialect.
    """
    old = os.environ.get("MAVLINK20")
    prev = mavutil.current_dialect
    os.environ["MAVLINK20"] = "1"
    try:
        return mavutil.mavlink_connection(url, dialect="ardupilotmega", **kw)
    finally:
        if old is None:
            os.environ.pop("MAVLINK20", None)
        else:
            os.environ["MAVLINK20"] = old
        mavutil.set_dialect(prev)


class SimClient:
    """pymavlink connection to one vehicle (``udpout``), GCS ids 255/190 by default."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, target: int = 1, signing_key=None):
        self.conn = mavlink2_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=compid)
        self.conn.mav.robust_parsing = True
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.target = target
        self.mav = self.conn.mav
        self.log: list = []

    def close(self) -> None:
        self.conn.close()

    def hello(self, timeout: float = 5.0):
        """Send heartbeats until the vehicle's heartbeat arrives."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.mav.heartbeat_send(6, 8, 0, 0, 0)
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() == self.target:
                return m
        raise TimeoutError("no heartbeat")

    def recv(self, timeout: float):
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        if m is not None and m.get_type() != "BAD_DATA":
            self.log.append(m)
            return m
        return None

    def wait(self, mtype, cond=lambda m: True, timeout: float = 5.0):
        """The first message of ``mtype`` (a name or a set of names) that satisfies ``cond``."""
        types = {mtype} if isinstance(mtype, str) else set(mtype)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.recv(max(0.0, min(0.2, end - time.monotonic())))
            if m is not None and m.get_type() in types and cond(m):
                return m
        return None

    def seen(self, mtype: str, cond=lambda m: True, timeout: float = 1.0) -> bool:
        """Whether such a message arrived already (in the log) or arrives within ``timeout``."""
        if any(m.get_type() == mtype and cond(m) for m in self.log):
            return True
        return self.wait(mtype, cond, timeout) is not None

    def item_msg(self, seq: int, it: MissionItem, mission_type: int = 0):
        return mavlink.MAVLink_mission_item_int_message(self.target, 1, seq, it.frame, it.command, 0,
                                                        it.autocontinue, it.param1, it.param2, it.param3,
                                                        it.param4, it.x, it.y, it.z, mission_type)

    def upload(self, items, mission_type: int = 0, timeout: float = 30.0, eager: bool = True):
        """Upload ``items`` (home first for missions); returns the final MISSION_ACK type (None on timeout).

        INVALID_SEQUENCE is noise; any other ACK ends the transfer.
        """
        items = list(items)
        n = len(items)
        end = time.monotonic() + timeout
        requested = None
        last_tx = 0.0
        no_space_until = time.monotonic() + NO_SPACE_RETRY_S
        while time.monotonic() < end:
            now = time.monotonic()
            if now - last_tx > RETRY_S:
                last_tx = now
                if requested is None:
                    self.mav.mission_count_send(self.target, 1, n, mission_type)
                else:
                    self.mav.send(self.item_msg(requested, items[requested], mission_type))
                    if eager and requested + 1 < n:
                        self.mav.send(self.item_msg(requested + 1, items[requested + 1], mission_type))
            m = self.recv(RETRY_S)
            if m is None:
                continue
            t = m.get_type()
            if t in ("MISSION_REQUEST", "MISSION_REQUEST_INT") and m.mission_type == mission_type and \
                    m.target_system == self.conn.source_system:
                if 0 <= m.seq < n:
                    requested = m.seq
                    self.mav.send(self.item_msg(m.seq, items[m.seq], mission_type))
                    last_tx = time.monotonic()
            elif t == "MISSION_ACK" and m.mission_type == mission_type and \
                    m.target_system == self.conn.source_system:
                if m.type == 13:
                    continue
                if m.type == 4 and requested is None and time.monotonic() < no_space_until:
                    continue  # storage not ready after boot: MISSION_COUNT is resent (notes: retry on that)
                if m.type == 0 and requested is not None and requested < n - 1:
                    continue  # a stale ACK (e.g. of a previous clear)
                if m.type == 1 and requested is not None and requested >= n - 2:
                    # our last item re-sent after a lost ACCEPTED: settle it by downloading
                    back = self.download(mission_type, timeout=max(1.0, end - time.monotonic()))
                    if back is not None and [(b.x, b.y, b.command) for b in back[1:]] == \
                            [(i.x, i.y, i.command) for i in items[1:]]:
                        return 0
                return m.type
        return None

    def download(self, mission_type: int = 0, timeout: float = 30.0) -> list[MissionItem] | None:
        """Download with retries; None on timeout."""
        end = time.monotonic() + timeout
        count = None
        items: dict[int, MissionItem] = {}
        last_tx = 0.0
        while time.monotonic() < end:
            now = time.monotonic()
            if now - last_tx > RETRY_S:
                last_tx = now
                if count is None:
                    self.mav.mission_request_list_send(self.target, 1, mission_type)
                else:
                    missing = [s for s in range(count) if s not in items][:4]
                    if not missing:
                        break
                    for s in missing:
                        self.mav.mission_request_int_send(self.target, 1, s, mission_type)
            m = self.recv(RETRY_S)
            if m is None:
                continue
            t = m.get_type()
            if t == "MISSION_COUNT" and m.mission_type == mission_type and count is None:
                count = m.count
                last_tx = 0.0
            elif t == "MISSION_ITEM_INT" and m.mission_type == mission_type and count is not None:
                items[m.seq] = MissionItem(command=m.command, frame=m.frame, param1=m.param1, param2=m.param2,
                                           param3=m.param3, param4=m.param4, x=m.x, y=m.y, z=m.z,
                                           autocontinue=m.autocontinue, mission_type=m.mission_type)
                if len(items) == count:
                    break
        if count is None or len(items) < count:
            return None
        self.mav.mission_ack_send(self.target, 1, 0, mission_type)
        return [items[s] for s in range(count)]

    def command(self, cmd: int, *params, timeout: float = 3.0, retries: int = 5) -> int | None:
        """COMMAND_LONG with retries; the COMMAND_ACK result (None when never acknowledged)."""
        p = list(params) + [0.0] * (7 - len(params))
        for i in range(retries):
            self.mav.command_long_send(self.target, 1, cmd, i, *p)
            m = self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout=timeout / retries)
            if m is not None:
                return m.result
        return None

    def set_mode(self, custom_mode: int) -> int | None:
        return self.command(176, 1, custom_mode)

    def arm(self, timeout: float = 5.0) -> int | None:
        end = time.monotonic() + timeout
        res = None
        while time.monotonic() < end:
            res = self.command(400, 1)
            if res == 0:
                return res
            time.sleep(0.05)
        return res
