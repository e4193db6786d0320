"""MAVLink mission protocol client: upload, download, clear, verify (issue 6 part 2, issue 11).

:class:`MissionClient` drives the transfer engines (:mod:`sitl.gcs.transfer_engine`) on a
:class:`sitl.mavlink.link.VehicleLink`: messages drive them from the receive thread, timers from
the caller. Every MISSION_REQUEST is answered at once, from the receive thread, with the
pre-encoded MISSION_ITEM_INT (:func:`sitl.mavlink.codec.item_payloads`,
:class:`sitl.mavlink.fastpath.PreEncoded`), sent before any bookkeeping; on a link that has shown
no loss the engine books answered requests later, in one pass (:meth:`UploadEngine.can_defer`,
:meth:`UploadEngine.book_answered`), so nothing follows the send but the return to the socket
(docs/uploads.md "Clean-link speed"). Whole uploads are retried (``retries``) on failures a retry
can cure; on final failure the vehicle is asked what it now holds and the :class:`TransferError`
says so ("vehicle now holds N items"). Verification is :func:`sitl.gcs.verify.compare_items`.

Usage::

    client = MissionClient(vehicle_link, retries=2)
    report = client.upload(items, mission_type=0, verify=True)   # TransferReport
    items = client.download(mission_type=0)                      # tuple[MissionItem]
    client.clear(mission_type=0)
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

from missionplan.export.mission import VehicleMission
from sitl.gcs.transfer_engine import (DONE, NO_PROGRESS_TIMEOUT_S, RESEND_BACKOFF, RESEND_MAX_S, DownloadEngine,
                                      Turnaround, UploadEngine)
from sitl.gcs.verify import compare_items
from sitl.mavlink.codec import MISSION_ITEM_INT_CRC_EXTRA, MISSION_ITEM_INT_ID, item_from_msg, item_payloads
from sitl.mavlink.fastpath import CONSUMED
from sitl.mavlink.protocol import (AUTOPILOT_ARDUPILOTMEGA, MISSION_ACCEPTED, MISSION_DENIED, MISSION_INVALID_SEQUENCE,
                                   MISSION_ITEM_ERRORS, MISSION_NO_SPACE, MISSION_TYPE_FENCE, MISSION_TYPE_MISSION,
                                   MISSION_TYPE_NAMES, MISSION_TYPE_RALLY, MissionItem, result_text)

PIPELINE_ITEMS = 6  # ArduPilot: items kept in flight ahead of its requests from the start (notes: it takes,
# in one loop pass, every item that has arrived in order, and answers any other with the non-terminal
# INVALID_SEQUENCE; answering request by request instead costs one 5.7 ms loop pass per item)
HELD_QUERY_S = 3.0  # after a failure, how long to try finding out what the vehicle holds
DEFAULT_UPLOAD_RETRIES = 2  # whole-upload attempts after the first
RETRY_PAUSE_S = 0.5  # pause before a whole-upload retry (ArduPilot's NO_SPACE right after boot)
NO_SPACE_PAUSE_S = 2.0  # ArduPilot refuses uploads for ~2 s after boot with NO_SPACE

#: a responder's answer meaning "sent, booking queued" (see :meth:`UploadEngine.can_defer`)
BOOK_LATER = CONSUMED
DEFER_BOOKING = True  # book answered requests off the receive path on a clean link (False: book each at once)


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
                v.send(v.mav.mission_ack_encode(v.system_id, v.component_id, MISSION_ACCEPTED, mission_type))
            elif kind == "clear":
                v.send(v.mav.mission_clear_all_encode(v.system_id, v.component_id, mission_type))

    # -- one attempt
    def _upload_once(self, items, mission_type) -> UploadEngine:
        info = self.vehicle.info
        ardupilot = info is not None and getattr(info.heartbeat, "autopilot", None) == AUTOPILOT_ARDUPILOTMEGA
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
                            and m.target_system in (me, 0) and m.type != MISSION_INVALID_SEQUENCE)
            if ack is not None:
                if ack.type == MISSION_ACCEPTED:
                    return
                if ack.type != MISSION_DENIED:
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
                if out.result in MISSION_ITEM_ERRORS:
                    break  # the same item would fail again
                if attempt <= self.retries:
                    time.sleep(NO_SPACE_PAUSE_S if out.result == MISSION_NO_SPACE else RETRY_PAUSE_S)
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
