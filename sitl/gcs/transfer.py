"""MAVLink mission protocol client: upload, download, clear, verify (issue 6 part 2, issue 11).

Mission, fence and rally (MAV_MISSION_TYPE 0/1/2) per the MAVLink mission
protocol (https://mavlink.io/en/services/mission.html), with a transfer engine
that does not wait for the vehicle on a lossy link (issue 11):

Upload (:class:`UploadEngine`)
  * MISSION_COUNT is resent quickly (a few turnarounds, backing off) until the
    first request arrives; never after that (a new COUNT restarts the upload).
  * Every MISSION_REQUEST / MISSION_REQUEST_INT, duplicate or out of order, is
    answered at once, from the receive thread, with the pre-encoded
    MISSION_ITEM_INT (:func:`item_payloads`, :class:`sitl.mavlink.link.PreEncoded`),
    sent before any bookkeeping; on a link that has shown no loss the engine
    books answered requests later, in one pass (:meth:`UploadEngine.can_defer`,
    :meth:`UploadEngine.book_answered`), so nothing follows the send but the
    return to the socket (docs/uploads.md "Clean-link speed").
  * A running turnaround estimate (request k -> answer -> request k+1 with no
    resend in between; TCP-style smoothed mean + deviation). If the request
    for the next item is not there within a few turnarounds, the items h .. u+1
    (h = the highest seq requested, u = the highest seq sent; at most
    ``UNASKED_MAX_BURST``) are sent unasked, in order: the vehicle waits for
    exactly one of them and takes it and the ones after it; the others cost a
    harmless INVALID_SEQUENCE. (Sending only h and h+1 is not enough: when
    h+1 got through and its request was lost, the vehicle waits for h+2.)
  * Until the link has shown loss the wait is at least ``CLEAN_LINK_MIN_S``
    (a clean link sees the plain spec exchange even if the vehicle pauses);
    once it has, about 1.2 turnarounds (redundancy beats waiting under jitter).
  * When exchanges stall often (``GO_AHEAD_STALL_RATE``), each answer carries
    the next ``GO_AHEAD_ITEMS`` items along, so a lost request costs nothing.
  * No progress for ``STALL_PROBE_S``: a MISSION_REQUEST_LIST probe finds a
    vehicle that gave up without an ACK (MAVSDK's server) and ends the attempt.
  * MISSION_ACK INVALID_SEQUENCE is noise, never an end.
  * Once the last item has been sent, a missing final ACK is not answered by
    re-sending the last item (ArduPilot answers ERROR after completion). The
    engine probes with MISSION_REQUEST_LIST: a vehicle still receiving answers
    DENIED (then resending the tail is safe), a vehicle that completed answers
    MISSION_COUNT, and the upload is settled by downloading and comparing.
  * Every MAV_MISSION_RESULT becomes a clear message naming the item.

Download (:class:`DownloadEngine`) is ground-driven and pipelined: up to
``DOWNLOAD_WINDOW`` MISSION_REQUEST_INTs outstanding, each re-requested after
a few turnarounds.

The engines are pure state machines (``on_*(…, now) -> actions``), driven by
:class:`MissionClient` on a :class:`sitl.mavlink.link.VehicleLink`, and unit-tested on
scripted message sequences. Whole uploads are retried (``retries``) on failures
a retry can cure; on final failure the vehicle is asked what it now holds and
the :class:`TransferError` says so ("vehicle now holds N items").

Verification (:func:`compare_items`) allows for what ArduPilot does to a stored
mission (``docs/ardupilot.md``): seq 0 of a mission is replaced by the
vehicle's home, frames come back changed (6->3, 5->0, 2->0, 11->10), z is
rounded to cm, copter keeps only param1 of NAV_WAYPOINT.

Usage::

    client = MissionClient(vehicle_link, retries=2)
    report = client.upload(items, mission_type=0, verify=True)   # TransferReport
    items = client.download(mission_type=0)                      # tuple[MissionItem]
    client.clear(mission_type=0)
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence


from sitl.mavlink.protocol import CMD_NAV_WAYPOINT, MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, MissionItem
from missionplan.export.mission import VehicleMission

from sitl.mavlink.ardupilot_profile import returned_params
from sitl.mavlink.link import CONSUMED

# ---------------------------------------------------------------- named constants
PROTOCOL_TIMEOUT_S = 1.5  # MAVLink mission protocol: default timeout for an answer
PROTOCOL_RETRIES = 5  # MAVLink mission protocol: retries before giving up
INITIAL_TURNAROUND_S = 0.03  # turnaround guess before the first sample
MIN_TURNAROUND_S = 0.0005  # floor of the estimate (loopback, fast simulator)
MAX_TURNAROUND_S = PROTOCOL_TIMEOUT_S
UNASKED_AFTER_TURNAROUNDS = 1.2  # send the next item unasked after this many turnarounds ...
RTTVAR_WEIGHT = 0.5  # ... plus this many mean deviations (RFC 6298's K)
RESEND_MIN_S = 0.003  # never resend faster than this (once the link has shown loss) ...
CLEAN_LINK_MIN_S = 0.05  # ... and on a link that has not (a slow vehicle is not a lost packet)
LOSSY_STALL_RATE = 0.04  # stall rate from which the link counts as lossy (one stall: 0.05)
RESEND_BACKOFF = 1.25  # each resend without progress waits this much longer ...
RESEND_MAX_S = 0.25  # ... up to this (well inside ArduPilot's 1 s re-request / 8 s cancel)
UNASKED_MAX_BURST = 8  # at most this many items sent unasked in one go
STALL_PROBE_S = 0.5  # no progress for this long: ask (MISSION_REQUEST_LIST) whether the vehicle is still receiving
GO_AHEAD_STALL_RATE = 0.1  # when more exchanges than this stall, answer request k with k, k+1, ...
GO_AHEAD_ITEMS = 3  # ... (this many items ahead): a lost request then costs nothing
PIPELINE_ITEMS = 6  # ArduPilot: items kept in flight ahead of its requests from the start (notes: it takes,
# in one loop pass, every item that has arrived in order, and answers any other with the non-terminal
# INVALID_SEQUENCE; answering request by request instead costs one 5.7 ms loop pass per item)
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
COUNT_ERRORS_TOLERATED = 2  # ERROR acks before the first request taken as late answers to an earlier attempt
NO_PROGRESS_TIMEOUT_S = PROTOCOL_TIMEOUT_S * (PROTOCOL_RETRIES + 1)  # 9 s > ArduPilot's 8 s cancel
DOWNLOAD_WINDOW = 16  # MISSION_REQUEST_INTs outstanding during a download
DENIED_RETRY_S = 0.3  # a busy vehicle (DENIED to REQUEST_LIST/COUNT) is asked again after this
HELD_QUERY_S = 3.0  # after a failure, how long to try finding out what the vehicle holds
DEFAULT_UPLOAD_RETRIES = 2  # whole-upload attempts after the first
RETRY_PAUSE_S = 0.5  # pause before a whole-upload retry (ArduPilot's NO_SPACE right after boot)
NO_SPACE_PAUSE_S = 2.0  # ArduPilot refuses uploads for ~2 s after boot with NO_SPACE

#: a responder's answer meaning "sent, booking queued" (see :meth:`UploadEngine.can_defer`)
BOOK_LATER = CONSUMED
DEFER_BOOKING = True  # book answered requests off the receive path on a clean link (False: book each at once)

# tolerances of compare_items
Z_TOLERANCE_M = 0.011  # ArduPilot stores altitude in cm
XY_TOLERANCE = 1  # lat/lon in 1e-7 deg (ArduPilot returns them exactly; one unit of slack)
PARAM_ABS_TOLERANCE = 1e-3
PARAM_REL_TOLERANCE = 1e-5

# MAV_MISSION_RESULT and the messages shown for them (MAVLink common.xml)
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15
MISSION_RESULT_TEXT = {
    0: ("MAV_MISSION_ACCEPTED", "mission accepted"),
    1: ("MAV_MISSION_ERROR", "generic error / not accepting mission commands at all right now"),
    2: ("MAV_MISSION_UNSUPPORTED_FRAME", "coordinate frame is not supported"),
    3: ("MAV_MISSION_UNSUPPORTED", "command is not supported"),
    4: ("MAV_MISSION_NO_SPACE", "mission items exceed storage space"),
    5: ("MAV_MISSION_INVALID", "one of the parameters has an invalid value"),
    6: ("MAV_MISSION_INVALID_PARAM1", "param1 has an invalid value"),
    7: ("MAV_MISSION_INVALID_PARAM2", "param2 has an invalid value"),
    8: ("MAV_MISSION_INVALID_PARAM3", "param3 has an invalid value"),
    9: ("MAV_MISSION_INVALID_PARAM4", "param4 has an invalid value"),
    10: ("MAV_MISSION_INVALID_PARAM5_X", "x / param5 has an invalid value"),
    11: ("MAV_MISSION_INVALID_PARAM6_Y", "y / param6 has an invalid value"),
    12: ("MAV_MISSION_INVALID_PARAM7", "z / param7 has an invalid value"),
    13: ("MAV_MISSION_INVALID_SEQUENCE", "received waypoint out of sequence"),
    14: ("MAV_MISSION_DENIED", "not accepting any mission commands from this communication partner"),
    15: ("MAV_MISSION_OPERATION_CANCELLED", "current mission operation cancelled (e.g. mission upload, download)"),
}
#: Results about one item: retrying the same mission cannot cure them.
ITEM_ERRORS = frozenset({2, 3, 5, 6, 7, 8, 9, 10, 11, 12})
MISSION_TYPE_NAMES = {MISSION_TYPE_MISSION: "mission", MISSION_TYPE_FENCE: "fence", MISSION_TYPE_RALLY: "rally"}

#: Commands ArduPilot stores with a location (others come back with x = y = z = 0).
LOCATION_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 23, 30, 31, 82, 84, 85, 189, 195, 201,
                               5000, 5001, 5002, 5003, 5004, 5100})
# frames as ArduPilot returns them (int frames come back as their float twins, MISSION as GLOBAL)
_FRAME_NORMAL = {5: 0, 6: 3, 11: 10, 2: 0}


def result_text(code: int) -> str:
    """'MAV_MISSION_X (description)' for a MAV_MISSION_RESULT code (MAVLink common.xml)."""
    name, desc = MISSION_RESULT_TEXT.get(int(code), (f"MAV_MISSION_RESULT {code}", "unknown result"))
    return f"{name} ({desc})"


class TransferError(Exception):
    """A mission transfer that failed: names vehicle, mission type, item, result and what the vehicle holds."""

    def __init__(self, message: str, *, vehicle_id: int | None = None, mission_type: int = 0,
                 seq: int | None = None, result: int | None = None, held_items: int | None = None,
                 attempts: int = 1, held_note: str | None = None):
        self.vehicle_id, self.mission_type, self.seq, self.result = vehicle_id, mission_type, seq, result
        self.held_items, self.attempts, self.held_note = held_items, attempts, held_note
        self.detail = message
        parts = []
        if vehicle_id is not None:
            parts.append(f"vehicle {vehicle_id}")
        parts.append(f"{MISSION_TYPE_NAMES.get(mission_type, mission_type)} transfer failed")
        text = ": ".join(parts) + f": {message}"
        if attempts > 1:
            text += f" (after {attempts} attempts)"
        if held_items is not None:
            text += f"; vehicle now holds {held_items} items"
            if held_note:
                text += f" ({held_note})"
        super().__init__(text)


# ---------------------------------------------------------------- turnaround estimate

class Turnaround:
    """Smoothed turnaround time (RFC 6298 style): srtt, rttvar; :meth:`timeout` = srtt + 4 rttvar."""

    def __init__(self, initial_s: float = INITIAL_TURNAROUND_S):
        self.srtt = initial_s
        self.rttvar = initial_s / 2
        self.samples = 0
        self.stall_rate = 0.0  # EWMA of exchanges that needed a timer (link loss seen by the protocol)

    def exchange(self, stalled: bool) -> None:
        """Record whether an exchange needed a resend (for the go-ahead decision)."""
        self.stall_rate += 0.05 * ((1.0 if stalled else 0.0) - self.stall_rate)

    def add(self, sample_s: float) -> None:
        s = min(max(sample_s, MIN_TURNAROUND_S), MAX_TURNAROUND_S)
        if self.samples == 0:
            self.srtt, self.rttvar = s, s / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - s)
            self.srtt = 0.875 * self.srtt + 0.125 * s
        self.samples += 1

    def resend_after(self, factor: float | None = None) -> float:
        """How long to wait for an answer before acting: a few turnarounds, bounded below by
        ``CLEAN_LINK_MIN_S`` until the link has shown loss (so a clean link sees the plain spec
        exchange even when the vehicle pauses) and by ``RESEND_MIN_S`` after."""
        factor = UNASKED_AFTER_TURNAROUNDS if factor is None else factor
        floor = RESEND_MIN_S if self.stall_rate >= LOSSY_STALL_RATE else CLEAN_LINK_MIN_S
        return min(max(factor * self.srtt + RTTVAR_WEIGHT * self.rttvar, floor), RESEND_MAX_S)


# ---------------------------------------------------------------- upload engine

COUNT, ITEMS, FINAL, DONE = "count", "items", "final", "done"


@dataclass
class UploadOutcome:
    """How an upload attempt ended: 'accepted', 'settle' (download and compare), or 'failed'."""

    kind: str
    result: int | None = None
    seq: int | None = None
    message: str = ""


class UploadEngine:
    """The upload state machine of one attempt (issue 11 part 1); time is passed in, nothing is sent.

    Phases: COUNT (until the first request), ITEMS, FINAL (the last item was
    asked for), DONE. Methods return lists of actions: ``("count",)``,
    ``("item", seq)``, ``("list",)`` (a MISSION_REQUEST_LIST probe: a vehicle
    still receiving answers DENIED, a finished one MISSION_COUNT). ``outcome`` is set when done;
    ``deadline`` is the time :meth:`on_timer` wants to run next. ``pipeline`` > 0: each new request
    also sends the items up to that many ahead of it (once each; an item in flight is not sent again
    when its own request comes), as :class:`MissionClient` does for ArduPilot with ``pipeline``.
    """

    def __init__(self, n_items: int, turnaround: Turnaround | None = None, pipeline: int = 0):
        self.n = int(n_items)
        self.rtt = turnaround or Turnaround()
        self.pipeline = int(pipeline)  # items sent ahead of each new request (PIPELINE_ITEMS), 0: none
        self.phase = COUNT
        self.outcome: UploadOutcome | None = None
        self.highest = -1  # highest seq requested so far
        self.top = -1  # highest seq sent so far
        self.tail_resent = False  # an item went out again after the last one had been sent
        self._stalled = False
        self._last_req_at = 0.0
        self._last_run_at = 0.0
        self.go_ahead_sends = 0
        self.count_errors = 0
        self.sends = [0] * self.n
        self.first_sent = [0.0] * self.n
        self.last_sent_seq: int | None = None
        self.count_sends = 0
        self.count_sent_at = 0.0
        self.started = 0.0
        self.last_progress = 0.0
        self.deadline: float | None = None
        self._wait = 0.0
        self.invalid_sequence_acks = 0
        self.requests = 0
        self.unasked_sends = 0
        self.probes = 0

    # -- helpers
    def _finish(self, kind, result=None, seq=None, message=""):
        self.phase = DONE
        self.deadline = None
        self.outcome = UploadOutcome(kind, result, seq, message)
        return []

    def _item(self, seq, now):
        if self.n and self.sends[self.n - 1] > 0:
            self.tail_resent = True
        if self.sends[seq] == 0:
            self.first_sent[seq] = now
        self.sends[seq] += 1
        self.last_sent_seq = seq
        self.top = max(self.top, seq)
        return ("item", seq)

    def _arm(self, now, wait):
        self._wait = wait
        self.deadline = now + wait

    def _culprit(self) -> tuple[int | None, str]:
        """The item the vehicle was on when it ended the upload: the last one it asked for
        (on a lossy link it may have taken items sent unasked after that one; pipelined items on a
        clean link are not in doubt: the vehicle asks for each before it takes it, and the request
        comes before its ACK)."""
        h = max(self.highest, 0)
        if self.top > h and (self.unasked_sends or self.rtt.stall_rate >= LOSSY_STALL_RATE or not self.pipeline):
            return h, f"item {h} (or one up to {self.top}, sent unasked)"
        return h, f"item {h}"

    def in_flight(self, seq: int) -> bool:
        """Pipelining: item ``seq`` went out ahead of its request and this is its first request
        (the vehicle takes it: not to be sent again)."""
        return bool(self.pipeline) and seq > self.highest and self.sends[seq] > 0

    # -- events
    def start(self, now: float) -> list:
        """Begin: send MISSION_COUNT."""
        self.started = self.last_progress = self.count_sent_at = now
        self.count_sends = 1
        self._arm(now, self.rtt.resend_after())
        return [("count",)]

    def on_request(self, seq: int, now: float, answered: bool = False) -> list:
        """A MISSION_REQUEST(_INT) for ``seq``: answer it at once (duplicates and old seqs too).

        ``answered``: the driver has already sent item ``seq`` (it answers first and
        thinks later); the send is recorded and not returned as an action."""
        if self.phase == DONE or not 0 <= seq < self.n:
            return []
        self.requests += 1
        if self.phase == COUNT:
            if self.count_sends == 1:
                self.rtt.add(now - self.count_sent_at)
            self.phase = ITEMS
            self._last_req_at = now
        ahead = 0
        in_flight = self.in_flight(seq)
        if seq > self.highest:
            if seq == self.highest + 1 and self.highest >= 0 and not self._stalled:
                # request k -> (answer) -> request k+1 with no resend between: one clean turnaround,
                # unless item k+1 went out before it was asked for (go-ahead): then the spacing is the
                # vehicle taking pipelined items, not a round trip, and would shrink the estimate until a
                # slow but clean vehicle (ArduPilot's loop) looks lossy and the engine keeps pipelining
                if self.sends[seq] == 0:
                    self.rtt.add(now - self._last_req_at)
            elif self._stalled:
                # progress right after an unasked run: turnaround of that run (if an older send caused
                # it, the sample is too small, which only makes the next resend earlier)
                self.rtt.add(now - self._last_run_at)
            self.rtt.exchange(self._stalled)
            self._stalled = False
            self._last_req_at = now
            self.highest = seq
            ahead = self.pipeline or (GO_AHEAD_ITEMS if self.rtt.stall_rate > GO_AHEAD_STALL_RATE else 0)
        self.last_progress = now
        actions = [] if in_flight else [self._item(seq, now)]  # (in flight: sent ahead, not again)
        if answered:
            actions = []
        if ahead:  # pipelining, or a lossy link: the next items go along unasked (a lost request costs nothing)
            for s in range(seq + 1, min(seq + 1 + ahead, self.n)):
                if self.sends[s] == 0:
                    actions.append(self._item(s, now))
                    self.go_ahead_sends += 1
        self.phase = FINAL if self.highest == self.n - 1 else ITEMS
        self._arm(now, self.rtt.resend_after())
        return actions

    def book_answered(self, batch) -> None:
        """Book requests answered while :meth:`can_defer` held: ``batch`` of (seq, time), in order.

        The same state as ``on_request(seq, t, answered=True)`` for each (such a
        booking returns no action), in one tight loop: the end of a clean upload
        (the final ACK waits for the booking) costs a fraction of a microsecond per item."""
        if not batch or self.phase == DONE:
            return
        n, sends, first_sent, rtt = self.n, self.sends, self.first_sent, self.rtt
        highest, last_req, top, tail = self.highest, self._last_req_at, self.top, self.tail_resent
        srtt, rttvar, samples, stall = rtt.srtt, rtt.rttvar, rtt.samples, rtt.stall_rate
        lo, hi = MIN_TURNAROUND_S, MAX_TURNAROUND_S
        seq = t = None
        for seq, t in batch:
            if seq > highest:
                if seq == highest + 1 and highest >= 0 and sends[seq] == 0:  # a turnaround (Turnaround.add)
                    x = min(max(t - last_req, lo), hi)
                    if samples == 0:
                        srtt, rttvar = x, x / 2
                    else:
                        rttvar = 0.75 * rttvar + 0.25 * abs(srtt - x)
                        srtt = 0.875 * srtt + 0.125 * x
                    samples += 1
                stall += 0.05 * (0.0 - stall)  # Turnaround.exchange(False)
                last_req, highest = t, seq
            if sends[n - 1] > 0:
                tail = True
            if sends[seq] == 0:
                first_sent[seq] = t
            sends[seq] += 1
            if seq > top:
                top = seq
        rtt.srtt, rtt.rttvar, rtt.samples, rtt.stall_rate = srtt, rttvar, samples, stall
        self.highest, self._last_req_at, self.top, self.tail_resent = highest, last_req, top, tail
        self.requests += len(batch)
        self.last_progress, self.last_sent_seq = t, seq
        self.phase = FINAL if highest == n - 1 else ITEMS
        self._arm(t, rtt.resend_after())

    def can_defer(self) -> bool:
        """Whether a request answered now may be booked later (:meth:`on_request` with ``answered``, in
        order, before any other event): on a link that has shown no loss, in the ITEMS phase and not
        after an unasked run, booking an answered request returns no action (no go-ahead items), so
        the driver may keep it off the receive path (issue 6: the client's work while the vehicle
        works costs the vehicle CPU on a busy machine)."""
        return (self.phase == ITEMS and not self._stalled and self.rtt.stall_rate < LOSSY_STALL_RATE
                and not self.pipeline)

    def on_ack(self, result: int, now: float) -> list:
        """A MISSION_ACK with MAV_MISSION_RESULT ``result``."""
        if self.phase == DONE:
            return []
        if result == MAV_MISSION_INVALID_SEQUENCE:
            self.invalid_sequence_acks += 1  # noise: an early or duplicate item
            return []
        if result == MAV_MISSION_ACCEPTED:
            if self.n == 0 or self.sends[self.n - 1] > 0:
                return self._finish("accepted", result)
            return []  # stale ACK from an earlier transfer
        if result == MAV_MISSION_DENIED and self.probes and self.phase in (ITEMS, FINAL):
            # answer to our probe: still receiving, so the last item has not arrived; resending it is safe
            self.last_progress = now
            if self.phase == FINAL:
                acts = [self._item(self.n - 1, now)]
                self._arm(now, self.rtt.resend_after())
                return acts
            return []
        if result == MAV_MISSION_ERROR and self.tail_resent:
            # ArduPilot answers ERROR to items that arrive after completion: settle by download
            return self._finish("settle", result, self.n - 1, "ERROR after the last item was sent again")
        if self.phase == COUNT:
            if result == MAV_MISSION_ERROR and self.count_errors < COUNT_ERRORS_TOLERATED:
                self.count_errors += 1  # most likely a late answer to an earlier attempt's items
                return []
            return self._finish("failed", result, None, f"MISSION_COUNT {self.n}: {result_text(result)}")
        seq, what = self._culprit()
        return self._finish("failed", result, seq, f"{what}: {result_text(result)}")

    def on_count(self, count: int, now: float) -> list:
        """A MISSION_COUNT (answer to our probe): the vehicle has left the upload.

        After the last item went out: settle by download. Before: the vehicle gave
        up without telling (MAVSDK's server does): this attempt has failed."""
        if self.probes and self.phase in (ITEMS, FINAL):
            if self.sends[self.n - 1] > 0:
                return self._finish("settle", None, None, f"vehicle reports {count} items")
            seq, what = self._culprit()
            return self._finish("failed", None, seq, f"{what}: the vehicle left the upload without an ACK")
        return []

    def on_timer(self, now: float) -> list:
        """Time passed without the awaited message: resend, go ahead unasked, probe, or give up."""
        if self.phase == DONE or self.deadline is None or now < self.deadline:
            return []
        if now - self.last_progress > NO_PROGRESS_TIMEOUT_S:
            seq, what = (None, "no MISSION_REQUEST for MISSION_COUNT") if self.phase == COUNT else self._culprit()
            if self.phase != COUNT:
                what = f"{what}: no answer"
            return self._finish("failed", None, seq, f"{what} within {NO_PROGRESS_TIMEOUT_S:g} s (link lost?)")
        wait = min(self._wait * RESEND_BACKOFF, RESEND_MAX_S)
        self._arm(now, wait)
        if self.phase == COUNT:
            self.count_sends += 1
            return [("count",)]
        if self.phase == ITEMS:
            self._stalled = True
            self._last_run_at = now
            # the vehicle waits for one seq in [highest requested, highest sent + 1]: send that run in order;
            # it takes the one it waits for and the ones after it, the others are INVALID_SEQUENCE noise
            lo = max(self.highest, 0)
            hi = min(self.top + 1, self.n - 1, lo + UNASKED_MAX_BURST - 1)
            tail = self.sends[self.n - 1] > 0  # the last item went out before: the vehicle may be done
            acts = [self._item(s, now) for s in range(lo, hi + 1)]
            self.unasked_sends += len(acts)
            if tail or now - self.last_progress > STALL_PROBE_S:
                self.tail_resent = True
                self.probes += 1
                acts.append(("list",))  # a finished vehicle answers COUNT, a receiving one DENIED
            return acts
        # FINAL: the last item was asked for and sent, no final ACK: is the vehicle still receiving?
        self.probes += 1
        return [("list",)]


# ---------------------------------------------------------------- download engine

LIST = "list"


class DownloadEngine:
    """Ground-driven pipelined download (issue 11 part 2); actions ``("list",)``, ``("request", seq)``, ``("ack",)``."""

    def __init__(self, turnaround: Turnaround | None = None, window: int = DOWNLOAD_WINDOW,
                 no_progress_s: float = NO_PROGRESS_TIMEOUT_S):
        self.rtt = turnaround or Turnaround()
        self.window = int(window)
        self.no_progress_s = no_progress_s
        self.phase = LIST
        self.n: int | None = None
        self.items: dict[int, MissionItem] = {}
        self.asked_at: dict[int, float] = {}
        self.asks: dict[int, int] = {}
        self.next_seq = 0
        self.deadline: float | None = None
        self._wait = 0.0
        self.started = self.last_progress = 0.0
        self.list_sends = 0
        self.list_sent_at = 0.0
        self.error: str | None = None
        self.result: int | None = None
        self.done = False

    def _arm(self, now, wait):
        self._wait = wait
        self.deadline = now + wait

    def _fill(self, now) -> list:
        acts = []
        while self.next_seq < self.n and len(self.asked_at) < self.window:
            s = self.next_seq
            self.next_seq += 1
            if s in self.items:
                continue
            self.asked_at[s] = now
            self.asks[s] = self.asks.get(s, 0) + 1
            acts.append(("request", s))
        return acts

    def _finish(self, error=None, result=None):
        self.done, self.error, self.result, self.deadline, self.phase = True, error, result, None, DONE
        return [] if error else [("ack",)]

    def start(self, now: float) -> list:
        self.started = self.last_progress = self.list_sent_at = now
        self.list_sends = 1
        self._arm(now, self.rtt.resend_after())
        return [("list",)]

    def on_count(self, count: int, now: float) -> list:
        if self.phase != LIST:
            return []
        if self.list_sends == 1:
            self.rtt.add(now - self.list_sent_at)
        self.n = int(count)
        self.last_progress = now
        if self.n == 0:
            return self._finish()
        self.phase = ITEMS
        acts = self._fill(now)
        self._arm(now, self.rtt.resend_after())
        return acts

    def on_item(self, seq: int, item: MissionItem, now: float) -> list:
        if self.phase != ITEMS or not 0 <= seq < self.n or seq in self.items:
            return []
        self.items[seq] = item
        self.asked_at.pop(seq, None)  # no turnaround samples here: pipelined answers include queueing
        self.last_progress = now
        if len(self.items) == self.n:
            return self._finish()
        acts = self._fill(now)
        self._arm(now, self.rtt.resend_after())
        return acts

    def on_ack(self, result: int, now: float) -> list:
        # INVALID_SEQUENCE and ERROR here are late answers to an upload's items (a finished vehicle answers
        # ERROR to items that arrive after completion): noise for a download
        if self.done or result in (MAV_MISSION_INVALID_SEQUENCE, MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR):
            return []
        if result == MAV_MISSION_DENIED:
            self._arm(now, DENIED_RETRY_S)  # busy (an upload still open): ask again shortly
            return []
        return self._finish(f"download: {result_text(result)}", result)

    def on_timer(self, now: float) -> list:
        if self.done or self.deadline is None or now < self.deadline:
            return []
        if now - self.last_progress > self.no_progress_s:
            what = "no MISSION_COUNT for MISSION_REQUEST_LIST" if self.phase == LIST else \
                f"items missing: {sorted(self.asked_at)[:5]}"
            return self._finish(f"download: {what} within {self.no_progress_s:g} s (link lost?)")
        wait = min(max(self._wait, self.rtt.resend_after()) * RESEND_BACKOFF, RESEND_MAX_S)
        if self.phase == LIST:
            self.list_sends += 1
            self._arm(now, wait)
            return [("list",)]
        stale = now - self.rtt.resend_after()
        acts = []
        for s, t in sorted(self.asked_at.items()):
            if t <= stale + 1e-9:
                self.asked_at[s] = now
                self.asks[s] += 1
                acts.append(("request", s))
        self._arm(now, wait)
        return acts


# ---------------------------------------------------------------- comparison

def _param_close(a: float, b: float) -> bool:
    if math.isnan(a):
        return math.isnan(b) or b == 0.0
    if math.isnan(b):
        return False
    return abs(a - b) <= PARAM_ABS_TOLERANCE + PARAM_REL_TOLERANCE * abs(a)


def compare_items(sent: Sequence[MissionItem], got: Sequence[MissionItem], mission_type: int = MISSION_TYPE_MISSION,
                  vehicle_type: str = "copter") -> list[str]:
    """Differences between an uploaded and a downloaded mission, with ArduPilot's tolerances (issue 6 part 2).

    Empty list: the vehicle holds the mission. Allowed: home (mission seq 0)
    replaced; frames 6->3, 5->0, 2->0, 11->10; z to cm; lat/lon +-1e-7 deg;
    copter NAV_WAYPOINT params 2-4 returned as 0; NaN params returned as 0;
    direction and cross-track params returned as flags (:mod:`sitl.mavlink.ardupilot_profile`);
    commands without a location returned with x = y = z = 0 and any frame.
    """
    diffs: list[str] = []
    if len(sent) != len(got):
        diffs.append(f"vehicle holds {len(got)} items, {len(sent)} were sent")
        return diffs
    for seq, (a, b) in enumerate(zip(sent, got)):
        if mission_type == MISSION_TYPE_MISSION and seq == 0:
            continue  # home: the vehicle substitutes its own
        if a.command != b.command:
            diffs.append(f"item {seq}: command {b.command} != {a.command}")
            continue
        if a.command in LOCATION_COMMANDS and _FRAME_NORMAL.get(a.frame, a.frame) != _FRAME_NORMAL.get(b.frame, b.frame):
            diffs.append(f"item {seq}: frame {b.frame} != {a.frame}")
        dropped = {2, 3, 4} if (vehicle_type == "copter" and a.command == CMD_NAV_WAYPOINT) else set()
        flags = returned_params(a.command, a.params)
        for k, (pa, pb, pf) in enumerate(zip(a.params, b.params, flags), start=1):
            if k in dropped and pb == 0.0:
                continue
            if not (_param_close(pa, pb) or pf == pb):
                diffs.append(f"item {seq}: param{k} {pb:g} != {pa:g}")
        if a.command not in LOCATION_COMMANDS and b.x == 0 and b.y == 0 and b.z == 0:
            continue  # ArduPilot stores no location for DO commands
        if abs(a.x - b.x) > XY_TOLERANCE or abs(a.y - b.y) > XY_TOLERANCE:
            diffs.append(f"item {seq}: x,y {b.x},{b.y} != {a.x},{a.y}")
        if not (abs(a.z - b.z) <= Z_TOLERANCE_M or (math.isnan(a.z) and math.isnan(b.z))):
            diffs.append(f"item {seq}: z {b.z:g} != {a.z:g}")
    return diffs


MISSION_ITEM_INT_ID = 73
MISSION_ITEM_INT_CRC_EXTRA = 38
#: MISSION_ITEM_INT's wire layout (MAVLink 2: fields sorted by size, then the extension mission_type):
#: param1-4, x, y, z, seq, command, target_system, target_component, frame, current, autocontinue, mission_type
ITEM_INT_STRUCT = struct.Struct("<ffffiifHHBBBBBB")


def item_payloads(items: Sequence[MissionItem], target_system: int, target_component: int,
                  mission_type: int) -> list[bytes]:
    """MISSION_ITEM_INT payloads (seq = index, current = 0) for every item (MAVLink common.xml).

    Byte for byte what pymavlink's ``mission_item_int_encode(...).pack`` puts
    between header and CRC (trailing zero bytes are stripped later, by
    :class:`sitl.mavlink.link.PreEncoded`). One ``struct.pack`` per item: three times
    faster than filling a numpy structured array from the items (measured:
    0.11 against 0.32 ms for 501 items; filling the array from Python objects
    costs more than the vectorised packing saves). Raises ValueError for x/y
    outside int32 or a param outside float32, as pymavlink's packing would.
    """
    pack = ITEM_INT_STRUCT.pack
    try:
        return [pack(it.param1, it.param2, it.param3, it.param4, int(it.x), int(it.y), it.z, seq, it.command,
                     target_system, target_component, it.frame, 0, it.autocontinue, mission_type)
                for seq, it in enumerate(items)]
    except (struct.error, OverflowError) as exc:
        bad = next((k for k, it in enumerate(items) if not _packs(it)), None)
        raise ValueError(f"mission item {bad}: {exc}") from None


def _packs(it: MissionItem) -> bool:
    try:
        ITEM_INT_STRUCT.pack(it.param1, it.param2, it.param3, it.param4, int(it.x), int(it.y), it.z, 0, it.command,
                             0, 0, it.frame, 0, it.autocontinue, 0)
        return True
    except (struct.error, OverflowError):
        return False


def item_from_msg(msg) -> MissionItem:
    """MISSION_ITEM_INT (or float MISSION_ITEM: lat/lon scaled to 1e7 in global frames) -> MissionItem."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM" and msg.frame in (0, 3, 10):
        x, y = int(round(x * 1e7)), int(round(y * 1e7))
    return MissionItem(command=msg.command, frame=msg.frame, param1=msg.param1, param2=msg.param2,
                       param3=msg.param3, param4=msg.param4, x=int(x), y=int(y), z=float(msg.z),
                       autocontinue=msg.autocontinue, mission_type=getattr(msg, "mission_type", 0))


# ---------------------------------------------------------------- client

@dataclass(frozen=True)
class TransferReport:
    """One successful upload: items, attempts, time, how it was verified, what the engine did."""

    vehicle_id: int
    mission_type: int
    n_items: int
    attempts: int
    elapsed_s: float
    verified: str  # "download" | "ack" (not verified) | "settled" (lost final ACK, download matched)
    invalid_sequence_acks: int = 0
    unasked_sends: int = 0
    statustext: tuple[str, ...] = ()
    turnaround_s: float = 0.0
    notes: tuple[str, ...] = field(default_factory=tuple)


class _Driver:
    """Runs one engine on a VehicleLink: messages drive it from the receive thread, timers from the caller."""

    def __init__(self, client: "MissionClient", engine, mission_type: int, on_msg, answer_first=None,
                 booked=None):
        self.c, self.engine, self.mt, self.on_msg = client, engine, mission_type, on_msg
        self.answer_first = answer_first  # requests: send the answer before taking the lock (upload only)
        self.booked = booked  # deque of (seq, time) answered and not yet booked by the engine (upload only)
        self.cv = threading.Condition()
        self.handle = None
        self._waiting_until = math.inf

    def _book(self) -> None:
        """Book the requests answered on the fast path (in order, with their own times; under ``cv``)."""
        q = self.booked
        if not q:
            return
        pop, batch = q.popleft, []
        try:
            while True:  # (the receive thread may append meanwhile: take what is there now)
                batch.append(pop())
        except IndexError:
            pass
        self.engine.book_answered(batch)

    def run(self, start_actions_fn) -> None:
        v = self.c.vehicle
        me = v.link.source_system

        first = self.answer_first
        requests = ("MISSION_REQUEST", "MISSION_REQUEST_INT")

        def cb(msg):
            t = msg.get_type()
            if t != "STATUSTEXT" and (getattr(msg, "mission_type", 0) != self.mt
                                      or getattr(msg, "target_system", me) not in (me, 0)):
                return
            if t in requests and first is not None:
                answered = getattr(msg, "answered", False)
                if not answered:  # (not through the link's responder: TCP, or pymavlink-parsed)
                    answered = first(msg.seq)
                    if not answered:
                        return
                if answered == BOOK_LATER:
                    return  # answered, and queued for booking
            with self.cv:
                self._book()
                if self.engine.phase == DONE:
                    return
                acts = self.on_msg(msg, time.monotonic())
                self.c._do(acts, self.mt)
                dl = self.engine.deadline
                # wake the timer thread only when it must act sooner (it would steal the GIL per message)
                if self.engine.phase == DONE or (dl is not None and dl < self._waiting_until):
                    self.cv.notify()

        def responder(seq, target_system):
            return (target_system == me or target_system == 0) and first(seq)

        self.handle = v.subscribe(cb, ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT",
                                       "MISSION_ITEM_INT", "MISSION_ITEM", "STATUSTEXT"))
        if first is not None:
            v.set_responder(self.mt, responder, owner=self.handle)
        try:
            with self.cv:
                self.c._do(start_actions_fn(time.monotonic()), self.mt)
                while self.engine.phase != DONE:
                    self._book()
                    dl = self.engine.deadline
                    now = time.monotonic()
                    if dl is not None and now >= dl:
                        self.c._do(self.engine.on_timer(now), self.mt)
                        continue
                    self._waiting_until = math.inf if dl is None else dl
                    self.cv.wait(None if dl is None else dl - now)
        finally:
            if first is not None:
                v.set_responder(self.mt, None)
            v.unsubscribe(self.handle)


class MissionClient:
    """MAVLink mission protocol client for one vehicle (mission, fence, rally).

    Parameters: ``vehicle`` (:class:`sitl.mavlink.link.VehicleLink`), ``retries``
    (whole-upload attempts after the first), ``vehicle_type`` ('copter' or
    'plane', for verification tolerances), ``pipeline`` (opt-in: to an ArduPilot vehicle, by its
    HEARTBEAT, keep :data:`PIPELINE_ITEMS` items in flight ahead of its requests; off, and to other
    autopilots, a clean link sees the plain spec exchange, as issue 11 asks). Attributes after a transfer:
    ``turnaround`` (the running :class:`Turnaround`, shared by all transfers of
    this client), ``statustext_`` (STATUSTEXTs heard during the last transfer).
    """

    def __init__(self, vehicle, retries: int = DEFAULT_UPLOAD_RETRIES, vehicle_type: str = "copter",
                 pipeline: bool = False):
        self.vehicle = vehicle
        self.retries = int(retries)
        self.pipeline = bool(pipeline)
        self.vehicle_type = vehicle_type
        self.turnaround = Turnaround()
        self.statustext_: list[str] = []
        self._items: list = []  # PreEncoded MISSION_ITEM_INT of the upload in progress
        self._n = 0

    # -- wire
    def _prepare(self, items: Sequence[MissionItem], mission_type: int) -> None:
        """Pre-encode every MISSION_ITEM_INT once per upload (issue 6: "item pre-encoded"): payloads in one
        vectorised pass, frames finished at send time with only the sequence number (and signature) added.
        (Building them after MISSION_COUNT has left, while the vehicle handles it, was measured slower:
        the first request then waits for the frames and a thread hand-off.)"""
        v = self.vehicle
        pays = item_payloads(items, v.system_id, v.component_id, mission_type)
        self._items = v.link.preencode_many(MISSION_ITEM_INT_ID, MISSION_ITEM_INT_CRC_EXTRA, pays)
        self._n = len(self._items)

    def _do(self, actions, mission_type: int) -> None:
        v = self.vehicle
        for act in actions:
            kind = act[0]
            if kind == "item":
                v.send_preencoded(self._items[act[1]])
            elif kind == "count":
                v.send(v.mav.mission_count_encode(v.system_id, v.component_id, self._n, mission_type))
            elif kind == "list":
                v.send(v.mav.mission_request_list_encode(v.system_id, v.component_id, mission_type))
            elif kind == "request":
                v.send(v.mav.mission_request_int_encode(v.system_id, v.component_id, act[1], mission_type))
            elif kind == "ack":
                v.send(v.mav.mission_ack_encode(v.system_id, v.component_id, MAV_MISSION_ACCEPTED, mission_type))
            elif kind == "clear":
                v.send(v.mav.mission_clear_all_encode(v.system_id, v.component_id, mission_type))

    # -- one attempt
    def _upload_once(self, items, mission_type) -> UploadEngine:
        info = self.vehicle.info
        ardupilot = info is not None and getattr(info.heartbeat, "autopilot", None) == MAV_AUTOPILOT_ARDUPILOTMEGA
        eng = UploadEngine(len(items), self.turnaround, PIPELINE_ITEMS if ardupilot and self.pipeline else 0)

        def on_msg(msg, now):
            t = msg.get_type()
            if t in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                return eng.on_request(msg.seq, now, answered=True)  # answer_first sent the item already
            if t == "MISSION_ACK":
                return eng.on_ack(msg.type, now)
            if t == "MISSION_COUNT":
                return eng.on_count(msg.count, now)
            if t == "STATUSTEXT":
                self.statustext_.append(msg.text)
            return []

        send = self.vehicle.preencoded_sender()
        booked: deque = deque()

        def answer_first(seq):
            """Every request in range is answered with its item, so send it before any bookkeeping
            (the engine's :meth:`UploadEngine.on_request` is told it was answered); on a clean link
            the booking itself waits (:meth:`UploadEngine.can_defer`)."""
            if 0 <= seq < eng.n and eng.phase != DONE:
                if eng.in_flight(seq):
                    return True  # sent ahead and in flight: the vehicle takes it (the engine books it)
                # (queued before the send: the vehicle is still busy with its own request then, while
                # any work after the send competes with its handling of the item)
                later = DEFER_BOOKING and eng.can_defer()
                if later:
                    booked.append((seq, time.monotonic()))
                send(items_pre[seq])
                return BOOK_LATER if later else True
            return False

        self._prepare(items, mission_type)
        items_pre = self._items
        _Driver(self, eng, mission_type, on_msg, answer_first, booked).run(eng.start)
        return eng

    def download(self, mission_type: int = MISSION_TYPE_MISSION,
                 no_progress_s: float = NO_PROGRESS_TIMEOUT_S) -> tuple[MissionItem, ...]:
        """Download the vehicle's items of one mission type (ground-driven, pipelined). Raises TransferError."""
        eng = DownloadEngine(self.turnaround, no_progress_s=no_progress_s)

        def on_msg(msg, now):
            t = msg.get_type()
            if t == "MISSION_COUNT":
                return eng.on_count(msg.count, now)
            if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
                return eng.on_item(msg.seq, item_from_msg(msg), now)
            if t == "MISSION_ACK":
                return eng.on_ack(msg.type, now)
            if t == "STATUSTEXT":
                self.statustext_.append(msg.text)
            return []

        _Driver(self, eng, mission_type, on_msg).run(eng.start)
        if eng.error:
            raise TransferError(eng.error, vehicle_id=self.vehicle.system_id, mission_type=mission_type,
                                result=eng.result)
        return tuple(eng.items[i] for i in range(eng.n))

    def clear(self, mission_type: int = MISSION_TYPE_MISSION) -> None:
        """MISSION_CLEAR_ALL until ACCEPTED (idempotent, so resending on a lost ACK is safe)."""
        v = self.vehicle
        me = v.link.source_system
        deadline = time.monotonic() + NO_PROGRESS_TIMEOUT_S
        wait = self.turnaround.resend_after()
        while time.monotonic() < deadline:
            ack = v.request(v.mav.mission_clear_all_encode(v.system_id, v.component_id, mission_type),
                            "MISSION_ACK", timeout=wait,
                            predicate=lambda m: getattr(m, "mission_type", 0) == mission_type
                            and m.target_system in (me, 0) and m.type != MAV_MISSION_INVALID_SEQUENCE)
            if ack is not None:
                if ack.type == MAV_MISSION_ACCEPTED:
                    return
                if ack.type != MAV_MISSION_DENIED:
                    raise TransferError(f"clear: {result_text(ack.type)}", vehicle_id=v.system_id,
                                        mission_type=mission_type, result=ack.type)
            wait = min(wait * RESEND_BACKOFF, RESEND_MAX_S)
        raise TransferError(f"clear: no MISSION_ACK within {NO_PROGRESS_TIMEOUT_S:g} s", vehicle_id=v.system_id,
                            mission_type=mission_type)

    def _held(self, mission_type, sent: Sequence[MissionItem] = ()) -> tuple[int | None, str | None]:
        """How many items the vehicle holds after a failed upload, and what they are compared with ``sent``."""
        try:
            got = self.download(mission_type, HELD_QUERY_S)
        except TransferError:
            return None, None
        n, k = len(sent), len(got)
        if not sent or k == 0:
            return k, ("empty" if k == 0 else None)
        if k < n and not compare_items(tuple(sent)[:k], got, mission_type, self.vehicle_type):
            return k, f"a partial mission: the first {k} of the {n} items sent"
        if k == n and not compare_items(sent, got, mission_type, self.vehicle_type):
            return k, "all the items sent, unconfirmed"
        return k, "not the mission sent: an earlier one or a mix"

    def upload(self, items: Sequence[MissionItem], mission_type: int = MISSION_TYPE_MISSION,
               verify: bool = True) -> TransferReport:
        """Upload items (seq = index; mission seq 0 is home), retrying whole uploads; raises TransferError.

        With ``verify``, the mission is downloaded and compared (:func:`compare_items`)
        after the final ACK; a lost final ACK is always settled that way.
        """
        items = tuple(items)
        vid = self.vehicle.system_id
        t0 = time.monotonic()
        self.statustext_ = []
        last: TransferError | None = None
        attempts = 0
        isa = unasked = 0
        for attempt in range(1, self.retries + 2):
            attempts = attempt
            eng = self._upload_once(items, mission_type)
            isa += eng.invalid_sequence_acks
            unasked += eng.unasked_sends
            out = eng.outcome
            how = "ack"
            if out.kind in ("accepted", "settle") and (verify or out.kind == "settle"):
                how = "download" if out.kind == "accepted" else "settled"
                try:
                    got = self.download(mission_type)
                except TransferError as exc:
                    last = TransferError(f"verify: {exc.detail}", vehicle_id=vid, mission_type=mission_type)
                    continue
                diffs = compare_items(items, got, mission_type, self.vehicle_type)
                if diffs:
                    more = f" (+{len(diffs) - 3} more)" if len(diffs) > 3 else ""
                    last = TransferError("verify: " + "; ".join(diffs[:3]) + more, vehicle_id=vid,
                                         mission_type=mission_type)
                    continue
            elif out.kind != "accepted":
                extra = [s for s in self.statustext_ if s]
                msg = out.message + (f" (vehicle says: {extra[-1]!r})" if extra else "")
                last = TransferError(msg, vehicle_id=vid, mission_type=mission_type, seq=out.seq, result=out.result)
                if out.result in ITEM_ERRORS:
                    break  # the same item would fail again
                if attempt <= self.retries:
                    time.sleep(NO_SPACE_PAUSE_S if out.result == MAV_MISSION_NO_SPACE else RETRY_PAUSE_S)
                continue
            return TransferReport(vid, mission_type, len(items), attempt, time.monotonic() - t0, how, isa, unasked,
                                  tuple(self.statustext_), self.turnaround.srtt)
        held, note = self._held(mission_type, items)
        raise TransferError(last.detail if last else "failed", vehicle_id=vid, mission_type=mission_type,
                            seq=last.seq if last else None, result=last.result if last else None,
                            held_items=held, attempts=attempts, held_note=note)

    def upload_vehicle_mission(self, vm: VehicleMission, verify: bool = True) -> list[TransferReport]:
        """Upload a :class:`VehicleMission`: its mission, then fence and rally items if it has any."""
        reports = [self.upload(vm.mission, MISSION_TYPE_MISSION, verify)]
        for mt in (MISSION_TYPE_FENCE, MISSION_TYPE_RALLY):
            if vm.items(mt):
                reports.append(self.upload(vm.items(mt), mt, verify))
        return reports
