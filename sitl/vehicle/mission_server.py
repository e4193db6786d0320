"""Vehicle side of the MAVLink mission protocol (mission, fence, rally), ArduPilot flavoured.

MAVLink spec "Mission Protocol" (upload, download, clear, set current) with the
behaviour of ArduPilot's ``MissionItemProtocol`` observed in
docs/ardupilot.md, "Mission protocol":

- seq 0 of a mission is HOME: accepted and discarded on upload, the vehicle's
  home (cmd 16, frame 0, AMSL) on download;
- items requested with MISSION_REQUEST (id 40); MISSION_ITEM_INT and MISSION_ITEM
  both accepted (the float one with a STATUSTEXT);
- a missing item re-requested every ``rerequest_s`` (1.003 s), the upload given
  up with OPERATION_CANCELLED + "Mission upload timeout" ``upload_cancel_s``
  (8 s) after the last accepted item; ACCEPTED and CANCELLED sent once;
- wrong seq: INVALID_SEQUENCE, not terminal; item errors terminal
  (INVALID_PARAM1, UNSUPPORTED_FRAME, ERROR for a bad DO_JUMP target);
- NO_SPACE above the item limit ("Only 650 items are supported") and while
  storage is not ready after boot ("Only 0 items are supported");
- DENIED to a second system/component mid-upload, and to downloads during an upload;
- an item after completion (or from a stranger) gets ERROR;
- stored items are changed like ArduPilot stores them
  (:func:`sitl.mavlink.ardupilot_profile.stored_item`): frames 6->3, 5->0,
  2->0, altitude truncated to cm, copter NAV_WAYPOINT keeps only param1,
  commands without a location return x=y=z=0; items are decoded and encoded
  by :mod:`sitl.mavlink.codec`, as the ground-station client does;
- uploads are atomic when ``atomic_upload`` (issue 5: a failed upload must not
  replace the stored mission); ``atomic_upload=False`` imitates ArduPilot,
  where MISSION_COUNT truncates the stored mission and items are stored as
  they arrive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.ardupilot_profile import LOCATION_FRAMES, stored_item
from sitl.mavlink.codec import item_float_msg, item_from_msg, item_int_msg, scaled_xy
from sitl.mavlink.protocol import (CMD_DO_JUMP, KNOWN_COMMANDS, LOCATION_COMMANDS, MISSION_ACCEPTED, MISSION_DENIED,
                                   MISSION_ERROR, MISSION_INVALID_PARAM1, MISSION_INVALID_PARAM5_X,
                                   MISSION_INVALID_PARAM6_Y, MISSION_INVALID_PARAM7, MISSION_INVALID_SEQUENCE,
                                   MISSION_NO_SPACE, MISSION_OPERATION_CANCELLED, MISSION_TYPE_ALL, MISSION_TYPE_FENCE,
                                   MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, MISSION_UNSUPPORTED,
                                   MISSION_UNSUPPORTED_FRAME, MissionItem)


@dataclass
class Upload:
    """One upload in progress (the vehicle drives it)."""

    mission_type: int
    count: int
    partner: tuple[int, int]
    next_seq: int = 0
    items: list = field(default_factory=list)
    t_last_rx: float = 0.0
    t_last_req: float = 0.0


class MissionServer:
    """Mission/fence/rally storage and the vehicle side of the transfer protocol.

    ``send(msg)`` transmits a pymavlink message to the ground; ``statustext(text)``
    sends a STATUSTEXT; ``home_item()`` gives the current home as a MissionItem;
    ``now()`` the protocol clock (seconds); ``storage_ready()`` whether boot is done.
    ``on_change(mission_type)`` is called when a stored list changes.
    """

    def __init__(self, config, send, statustext, home_item, now, storage_ready, on_change=None):
        self.config = config
        self._send = send
        self._text = statustext
        self._home_item = home_item
        self._now = now
        self._storage_ready = storage_ready
        self._on_change = on_change or (lambda mt: None)
        self.stored: dict[int, list[MissionItem]] = {MISSION_TYPE_MISSION: [], MISSION_TYPE_FENCE: [],
                                                      MISSION_TYPE_RALLY: []}  # mission: seq 1.. (home apart)
        self.uploads: dict[int, Upload] = {}
        self.sysid = config.sysid
        self.stats = {"uploads_ok": 0, "uploads_failed": 0, "items_rx": 0, "requests_tx": 0}
        self.handlers = {
            "MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item, "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list, "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request, "MISSION_CLEAR_ALL": self._on_clear, "MISSION_ACK": self._on_ack,
        }

    # ---- public -------------------------------------------------------------
    def items(self, mission_type: int = MISSION_TYPE_MISSION) -> tuple[MissionItem, ...]:
        """Stored items as downloaded (mission: home at seq 0)."""
        if mission_type == MISSION_TYPE_MISSION:
            return (self._home_item(),) + tuple(self.stored[MISSION_TYPE_MISSION])
        return tuple(self.stored[mission_type])

    def count(self, mission_type: int) -> int:
        """Number of items on the wire (mission: including home)."""
        n = len(self.stored[mission_type])
        return n + 1 if mission_type == MISSION_TYPE_MISSION and n else n  # notes: cleared mission -> count 0

    def set_items(self, mission_type: int, items) -> None:
        """Replace a stored list directly (tests, preload); mission items start at seq 1."""
        self.stored[mission_type] = [stored_item(it, self.config.vehicle_type) for it in items]
        self._on_change(mission_type)

    def limit(self, mission_type: int) -> int:
        """Most items MISSION_COUNT may announce for a mission type."""
        return {MISSION_TYPE_MISSION: self.config.mission_item_limit, MISSION_TYPE_FENCE: self.config.fence_limit,
                MISSION_TYPE_RALLY: self.config.rally_limit}[mission_type]

    def update(self) -> None:
        """Timers: re-request a missing item, cancel a stalled upload (notes: 1.003 s / 8 s)."""
        if not self.uploads:
            return
        now = self._now()
        for mt, up in list(self.uploads.items()):
            if now - up.t_last_rx > self.config.upload_cancel_s:
                self._fail(up, MISSION_OPERATION_CANCELLED, "Mission upload timeout")
            elif now - up.t_last_req >= self.config.rerequest_s:
                self._request(up, now)

    def next_deadline(self) -> float | None:
        """Protocol time of the next re-request or cancel (None when idle)."""
        if not self.uploads:
            return None
        c = self.config
        return min(min(u.t_last_req + c.rerequest_s, u.t_last_rx + c.upload_cancel_s) for u in self.uploads.values())

    def handle(self, msg) -> bool:
        """Handle one message if it belongs to the mission protocol; True when it did."""
        h = self.handlers.get(msg.get_type())
        if h is None:
            return False
        if getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
            return True
        h(msg)
        return True

    # ---- helpers ------------------------------------------------------------
    def _ack(self, msg, result: int, mission_type: int) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                       mission_type))

    def _request(self, up: Upload, now: float) -> None:
        up.t_last_req = now
        self.stats["requests_tx"] += 1
        cls = mavlink.MAVLink_mission_request_int_message if self.config.request_int \
            else mavlink.MAVLink_mission_request_message
        self._send(cls(up.partner[0], up.partner[1], up.next_seq, up.mission_type))

    def _fail(self, up: Upload, result: int, text: str | None) -> None:
        self.uploads.pop(up.mission_type, None)
        self.stats["uploads_failed"] += 1
        if text:
            self._text(text)
        self._send(mavlink.MAVLink_mission_ack_message(up.partner[0], up.partner[1], result, up.mission_type))

    def _validate(self, up: Upload, msg) -> int:
        """ACCEPTED or the MAV_MISSION_RESULT that ends the upload (ArduPilot item checks)."""
        if msg.command not in KNOWN_COMMANDS:
            return MISSION_UNSUPPORTED
        if math.isnan(msg.param1) or math.isinf(msg.param1):
            return MISSION_INVALID_PARAM1
        if up.mission_type == MISSION_TYPE_MISSION and msg.seq == 0:
            return MISSION_ACCEPTED  # home: accepted and discarded
        if msg.command in LOCATION_COMMANDS:
            if msg.frame not in LOCATION_FRAMES:
                return MISSION_UNSUPPORTED_FRAME
            lat, lon = scaled_xy(msg)
            if not (-90e7 <= lat <= 90e7):
                return MISSION_INVALID_PARAM5_X
            if not (-180e7 <= lon <= 180e7):
                return MISSION_INVALID_PARAM6_Y
            if not math.isfinite(msg.z):
                return MISSION_INVALID_PARAM7
        if msg.command == CMD_DO_JUMP and not (1 <= msg.param1 < up.count):
            return MISSION_ERROR
        return MISSION_ACCEPTED

    # ---- handlers -----------------------------------------------------------
    def _on_count(self, msg) -> None:
        mt = msg.mission_type
        if mt not in self.stored:
            self._ack(msg, MISSION_UNSUPPORTED, mt)
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        up = self.uploads.get(mt)
        if up is not None and up.partner != src:
            self._ack(msg, MISSION_DENIED, mt)
            return
        if not self._storage_ready():
            self._text("Only 0 items are supported")
            self._ack(msg, MISSION_NO_SPACE, mt)
            return
        limit = self.limit(mt)
        if msg.count > limit:
            self._text(f"Only {limit} items are supported")
            self._ack(msg, MISSION_NO_SPACE, mt)
            return
        self.uploads.pop(mt, None)
        if msg.count == 0 or (mt == MISSION_TYPE_MISSION and msg.count == 1):
            self.stored[mt] = []
            self._on_change(mt)
            self._ack(msg, MISSION_ACCEPTED, mt)
            return
        if not self.config.atomic_upload:  # ArduPilot: MISSION_COUNT truncates the stored mission at once
            keep = msg.count - 1 if mt == MISSION_TYPE_MISSION else msg.count
            self.stored[mt] = self.stored[mt][:keep]
            self._on_change(mt)
        now = self._now()
        up = Upload(mt, msg.count, src, t_last_rx=now)
        self.uploads[mt] = up
        self._request(up, now)

    def _on_item(self, msg) -> None:
        mt = msg.mission_type
        up = self.uploads.get(mt)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if up is None or up.partner != src:
            self._ack(msg, MISSION_ERROR, mt)
            return
        if msg.seq != up.next_seq:
            self._ack(msg, MISSION_INVALID_SEQUENCE, mt)
            return
        res = self._validate(up, msg)
        if res != MISSION_ACCEPTED:
            self._fail(up, res, None)
            return
        self.stats["items_rx"] += 1
        if msg.get_type() == "MISSION_ITEM" and msg.seq == 0:
            self._text("got MISSION_ITEM; GCS should send MISSION_ITEM_INT")
        if not (mt == MISSION_TYPE_MISSION and msg.seq == 0):
            item = stored_item(item_from_msg(msg), self.config.vehicle_type)
            if self.config.atomic_upload:
                up.items.append(item)
            else:
                idx = msg.seq - 1 if mt == MISSION_TYPE_MISSION else msg.seq
                lst = self.stored[mt]
                if idx < len(lst):
                    lst[idx] = item
                else:
                    lst.append(item)
        now = self._now()
        up.t_last_rx = now
        up.next_seq += 1
        if up.next_seq >= up.count:
            del self.uploads[mt]
            if self.config.atomic_upload:
                self.stored[mt] = up.items
            self._on_change(mt)
            self.stats["uploads_ok"] += 1
            if mt == MISSION_TYPE_MISSION:
                self._text("Flight plan received")
            self._send(mavlink.MAVLink_mission_ack_message(src[0], src[1], MISSION_ACCEPTED, mt))
        elif self.config.item_turnaround_s > 0:  # the autopilot's loop sets the pace (notes: "Upload speed")
            up.t_last_req = now + self.config.item_turnaround_s - self.config.rerequest_s
        else:
            self._request(up, now)  # answered at once, from the receive path

    def _on_request_list(self, msg) -> None:
        mt = msg.mission_type
        if mt not in self.stored:
            self._ack(msg, MISSION_UNSUPPORTED, mt)
            return
        if mt in self.uploads:
            self._ack(msg, MISSION_DENIED, mt)
            return
        self._send(mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                         self.count(mt), mt))

    def _on_request(self, msg) -> None:
        mt = msg.mission_type
        if mt not in self.stored:
            self._ack(msg, MISSION_UNSUPPORTED, mt)
            return
        if mt in self.uploads:
            self._ack(msg, MISSION_DENIED, mt)
            return
        n = self.count(mt)
        if msg.seq >= n:
            self._send(mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), n, mt))
            self._ack(msg, MISSION_INVALID_SEQUENCE, mt)
            return
        encode = item_int_msg if msg.get_type() == "MISSION_REQUEST_INT" else item_float_msg
        self._send(encode(self.items(mt)[msg.seq], msg.seq, msg.get_srcSystem(), msg.get_srcComponent(), mt))

    def _on_clear(self, msg) -> None:
        mt = msg.mission_type
        types = list(self.stored) if mt == MISSION_TYPE_ALL else [mt]
        if any(t not in self.stored for t in types):
            self._ack(msg, MISSION_UNSUPPORTED, mt)
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if any(t in self.uploads and self.uploads[t].partner != src for t in types):
            self._ack(msg, MISSION_DENIED, mt)
            return
        for t in types:
            self.uploads.pop(t, None)
            self.stored[t] = []
            self._on_change(t)
        self._ack(msg, MISSION_ACCEPTED, mt)

    def _on_ack(self, msg) -> None:
        """The ground's ACK ends a download; nothing to do (downloads hold no state)."""

