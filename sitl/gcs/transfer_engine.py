"""The mission transfer engines: upload and download as state machines (issue 6 part 2, issue 11).

Mission, fence and rally (MAV_MISSION_TYPE 0/1/2) per the MAVLink mission
protocol (https://mavlink.io/en/services/mission.html), with engines that do
not wait for the vehicle on a lossy link (issue 11):

Upload (:class:`UploadEngine`)
  * MISSION_COUNT is resent quickly (a few turnarounds, backing off) until the
    first request arrives; never after that (a new COUNT restarts the upload).
  * Every MISSION_REQUEST / MISSION_REQUEST_INT, duplicate or out of order, is
    answered at once with its item (the driver sends it before the engine hears of
    it: ``on_request(..., answered=True)``); on a link that has shown no loss the
    booking of answered requests may wait and be done in one pass
    (:meth:`UploadEngine.can_defer`, :meth:`UploadEngine.book_answered`).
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

The engines are pure state machines (``on_*(…, now) -> actions``): time is passed in, nothing
is sent; :class:`sitl.gcs.transfer.MissionClient` drives them on a link, and they are
unit-tested on scripted message sequences.
"""

from __future__ import annotations

from dataclasses import dataclass

from sitl.mavlink.protocol import (MISSION_ACCEPTED, MISSION_DENIED, MISSION_ERROR, MISSION_INVALID_SEQUENCE,
                                   MissionItem, result_text)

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
COUNT_ERRORS_TOLERATED = 2  # ERROR acks before the first request taken as late answers to an earlier attempt
NO_PROGRESS_TIMEOUT_S = PROTOCOL_TIMEOUT_S * (PROTOCOL_RETRIES + 1)  # 9 s > ArduPilot's 8 s cancel
DOWNLOAD_WINDOW = 16  # MISSION_REQUEST_INTs outstanding during a download
DENIED_RETRY_S = 0.3  # a busy vehicle (DENIED to REQUEST_LIST/COUNT) is asked again after this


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
        if result == MISSION_INVALID_SEQUENCE:
            self.invalid_sequence_acks += 1  # noise: an early or duplicate item
            return []
        if result == MISSION_ACCEPTED:
            if self.n == 0 or self.sends[self.n - 1] > 0:
                return self._finish("accepted", result)
            return []  # stale ACK from an earlier transfer
        if result == MISSION_DENIED and self.probes and self.phase in (ITEMS, FINAL):
            # answer to our probe: still receiving, so the last item has not arrived; resending it is safe
            self.last_progress = now
            if self.phase == FINAL:
                acts = [self._item(self.n - 1, now)]
                self._arm(now, self.rtt.resend_after())
                return acts
            return []
        if result == MISSION_ERROR and self.tail_resent:
            # ArduPilot answers ERROR to items that arrive after completion: settle by download
            return self._finish("settle", result, self.n - 1, "ERROR after the last item was sent again")
        if self.phase == COUNT:
            if result == MISSION_ERROR and self.count_errors < COUNT_ERRORS_TOLERATED:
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
        if self.done or result in (MISSION_INVALID_SEQUENCE, MISSION_ACCEPTED, MISSION_ERROR):
            return []
        if result == MISSION_DENIED:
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

