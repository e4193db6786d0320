"""Follow every vehicle of a flight: position, mission progress, messages, heartbeat loss (issue 6 part 5).

:class:`FlightMonitor` subscribes to each vehicle's :class:`sitl.mavlink.link.VehicleLink`
(callbacks run in the link's receive thread, so they only append to
per-vehicle state under a lock). It keeps, per vehicle:

- GLOBAL_POSITION_INT samples (lat, lon, relative altitude) stamped with the
  vehicle's clock (``time_boot_ms``) and the host's receive time;
- MISSION_CURRENT changes and MISSION_ITEM_REACHED events, stamped with the
  vehicle clock estimated at reception (neither message carries a time).
  REACHED is a single slot on ArduPilot (two items finishing in one loop
  report only the later seq): :meth:`sitl.gcs.report.Track.done_times` counts
  an item done on a REACHED of it or of any later seq, or on MISSION_CURRENT
  moving past it;
- STATUSTEXT, HEARTBEAT mode/armed state, and heartbeat loss: a vehicle is
  *lost* when no HEARTBEAT arrived for :data:`HEARTBEAT_TIMEOUT_S` of
  vehicle time (at least :data:`HEARTBEAT_TIMEOUT_MIN_HOST_S` host seconds);
  ``on_lost`` callbacks fire once (replanning hooks in there).

The **flight clock** is the vehicles' ``time_boot_ms``. Vehicles that booted
at different moments (separate SITL processes) are aligned to one clock by
their offsets against host time scaled by the observed clock rate; vehicles of
one simulated fleet share a clock already (offsets agree within
:data:`CLOCK_ALIGN_TOL_S`) and are left as they are.

Every packet heard is recorded into a ``.tlog`` (pymavlink/MAVProxy format,
:class:`sitl.mavlink.link.TlogWriter`; replay with
``mavutil.mavlink_connection(path)``), and :func:`tracks_from_tlog` rebuilds
the same tracks from it, so a report can be made again offline.

:class:`LiveView` draws a per-vehicle status (item i of n, search time,
lateness, time to arrival, mode, heartbeat age) on stderr.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from missionplan.world.geodesy import LocalFrame
from missionplan.export.mission import VehicleMission

from sitl.gcs.report import Track
from sitl.mavlink.ardupilot_profile import MODES
from sitl.mavlink.protocol import MAV_TYPE_FIXED_WING, MAV_TYPE_GCS, MODE_FLAG_SAFETY_ARMED
from sitl.gcs.schedule import SearchSchedule, local_xy

HEARTBEAT_TIMEOUT_S = 5.0
"""Vehicle-clock seconds without a HEARTBEAT after which a vehicle counts as lost."""
HEARTBEAT_TIMEOUT_MIN_HOST_S = 1.0
"""...but never fewer host seconds than this (a busy host must not lose a healthy vehicle)."""
CLOCK_ALIGN_TOL_S = 2.0
"""Boot-clock offsets closer than this are one shared clock (a simulated fleet)."""
OFFSET_REFRESH_S = 1.0
"""Host seconds between live re-estimates of the boot-clock offsets (until the search starts)."""
VIEW_INTERVAL_S = 1.0
"""Live view refresh (host seconds) on a terminal; :data:`VIEW_LOG_INTERVAL_S` when stderr is a file."""
VIEW_LOG_INTERVAL_S = 10.0

MONITORED = ("HEARTBEAT", "GLOBAL_POSITION_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "STATUSTEXT")

MODE_NAMES = {vtype: {number: name for name, number in modes.items()} for vtype, modes in MODES.items()}


class VehicleState:
    """Live, mutable state of one vehicle (guarded by the monitor's lock; read via snapshots)."""

    def __init__(self, vehicle_id: int):
        self.vehicle_id = vehicle_id
        self.pos: list[tuple[float, float, float, float, float]] = []  # boot_s, host_s, lat, lon, alt
        self.current: list[tuple[float, int]] = []  # boot_s, seq (changes only)
        self.reached: list[tuple[float, int]] = []  # boot_s, seq
        self.statustext: list[tuple[float, int, str]] = []
        self.mission_total: int | None = None
        self.mission_state: int | None = None
        self.custom_mode: int | None = None
        self.mav_type: int | None = None
        self.armed = False
        self.system_status: int | None = None
        self.last_hb_host: float | None = None
        self.last_hb_boot: float | None = None
        self.last_boot_s: float | None = None
        self.last_host_s: float | None = None
        self.first_boot_s: float | None = None
        self.first_host_s: float | None = None
        self.lost_at_boot_s: float | None = None
        self.heartbeats = 0
        self.epochs: list[tuple[float, VehicleMission]] = []  # missions uploaded in flight: (boot_s, mission)

    # vehicle clock estimated at host time `now`
    def rate(self) -> float:
        """Observed vehicle-clock seconds per host second (the simulator's speedup)."""
        if self.first_host_s is None or self.last_host_s is None or self.last_host_s - self.first_host_s < 0.2:
            return 1.0
        return max((self.last_boot_s - self.first_boot_s) / (self.last_host_s - self.first_host_s), 1e-3)

    def boot_now(self, host_now: float) -> float | None:
        """Vehicle clock (s) now, extrapolated from the last timestamped message."""
        if self.last_boot_s is None:
            return None
        return self.last_boot_s + max(host_now - self.last_host_s, 0.0) * self.rate()

    @property
    def current_seq(self) -> int | None:
        return self.current[-1][1] if self.current else None

    @property
    def last_reached(self) -> int | None:
        return self.reached[-1][1] if self.reached else None

    def mode_name(self) -> str:
        if self.custom_mode is None:
            return "?"
        table = MODE_NAMES["plane" if self.mav_type == MAV_TYPE_FIXED_WING else "copter"]
        return table.get(self.custom_mode, str(self.custom_mode))


@dataclass(frozen=True)
class VehicleStatus:
    """A snapshot of one vehicle for displays and control loops (all times on its clock, s)."""

    vehicle_id: int
    boot_s: float | None
    xy_m: tuple[float, float] | None
    alt_m: float | None
    current_seq: int | None
    mission_total: int | None
    last_reached: int | None
    mode: str
    armed: bool
    heartbeat_age_s: float
    lost: bool
    search_t_s: float | None = None
    lateness_s: float | None = None
    time_to_arrival_s: float | None = None
    search_done: bool = False


class FlightMonitor:
    """Follow vehicles' telemetry during a flight (issue 6 part 5); results via :meth:`tracks`.

    Parameters: ``missions`` (vehicle id -> VehicleMission, for progress
    and lateness), ``frame`` (the scenario's local frame), ``tlog`` (path of
    the telemetry log to record, or None), ``heartbeat_timeout_s`` (vehicle
    clock), ``on_lost`` callbacks ``f(vehicle_id)``.
    Use :meth:`attach` with each vehicle's VehicleLink (or feed messages to
    :meth:`handle`, e.g. from a tlog), then :meth:`close`.
    """

    def __init__(self, missions: dict[int, VehicleMission], frame: LocalFrame, *, tlog: str | Path | None = None,
                 heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
                 on_lost: Iterable[Callable[[int], None]] = ()):
        self.missions = dict(missions)
        self.frame = frame
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.on_lost = list(on_lost)
        self.schedules = {vid: SearchSchedule.from_mission(vm, frame) for vid, vm in self.missions.items()
                          if vm.search_seq is not None and len(vm.timeline_s) == len(vm.mission)}
        self.states = {vid: VehicleState(vid) for vid in self.missions}
        self._lock = threading.Lock()
        self._subs: list[tuple[Any, int]] = []
        self._tlog = None
        self.tlog_path = None if tlog is None else Path(tlog)
        if self.tlog_path is not None:
            from sitl.mavlink.tlog import TlogWriter

            self._tlog = TlogWriter(self.tlog_path)
        self._fleet_t0: float | None = None
        self._t0: dict[int, float] = {}
        self._offsets: tuple[float, dict[int, float]] | None = None  # (host time, offsets) of the last estimate
        self._frozen_offsets: dict[int, float] | None = None
        self.search_epoch: dict[int, int] = {vid: 0 for vid in self.missions}

    # -- wiring
    def attach(self, vehicle_id: int, vlink) -> None:
        """Subscribe to a vehicle's messages on its :class:`sitl.mavlink.link.VehicleLink` (all types, for the tlog)."""
        h = vlink.subscribe(lambda msg, _vid=vehicle_id: self.handle(msg, _vid), None)
        self._subs.append((vlink, h))

    def close(self) -> Path | None:
        """Unsubscribe and finish the tlog (renamed into place); returns its path."""
        for vlink, h in self._subs:
            vlink.unsubscribe(h)
        self._subs.clear()
        if self._tlog is not None:
            empty = self._tlog.packets_ == 0
            path = self._tlog.close()
            self._tlog = None
            if empty:  # nothing heard (no vehicle reached): leave no empty log behind
                path.unlink(missing_ok=True)
                return None
            return path
        return self.tlog_path

    def __enter__(self) -> "FlightMonitor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_mission(self, vehicle_id: int, mission: VehicleMission, host_s: float | None = None) -> float | None:
        """A new mission uploaded in flight (replanning), in force from now; returns the vehicle time of the switch.

        Its ``timeline_s`` must be on the same search clock as the first mission's
        (the search start stays); MISSION_CURRENT / REACHED before the switch
        belong to the old mission.
        """
        sched = SearchSchedule.from_mission(mission, self.frame)
        self.search_start(vehicle_id)  # fix the search start on the old mission's items
        with self._lock:
            st = self.states[vehicle_id]
            b = st.boot_now(time.time() if host_s is None else host_s)
            self.missions[vehicle_id] = mission
            self.schedules[vehicle_id] = sched
            self.search_epoch[vehicle_id] = self.search_epoch.get(vehicle_id, 0) + 1
            st.epochs.append((b if b is not None else 0.0, mission))
            # the current item of the new mission is not known until the vehicle reports it
            st.current.append((b if b is not None else 0.0, -1))
        return b

    # -- message handling (receive thread)
    def handle(self, msg, vehicle_id: int | None = None, host_s: float | None = None) -> None:
        """Take one message (from a link subscription or a log replay; ``host_s`` defaults to now)."""
        mtype = msg.get_type()
        if mtype in ("BAD_DATA", "UNKNOWN"):
            return
        now = time.time() if host_s is None else float(host_s)
        if self._tlog is not None:
            self._tlog.write(msg.get_msgbuf(), now)
        vid = msg.get_srcSystem() if vehicle_id is None else vehicle_id
        st = self.states.get(vid)
        if st is None or mtype not in MONITORED:
            return
        with self._lock:
            if mtype == "GLOBAL_POSITION_INT":
                b = msg.time_boot_ms / 1000.0
                if st.last_boot_s is not None and b < st.last_boot_s - 1.0:
                    return  # a reboot or a stale packet: ignore (monotone clock)
                if st.first_boot_s is None:
                    st.first_boot_s, st.first_host_s = b, now
                st.last_boot_s, st.last_host_s = b, now
                if msg.lat == 0 and msg.lon == 0:
                    return  # no fix yet (ArduPilot reads 0,0 until the EKF has one)
                if st.pos and b <= st.pos[-1][0]:
                    return
                st.pos.append((b, now, msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1000.0))
                return
            b = st.boot_now(now)
            if mtype == "HEARTBEAT":
                if msg.type == MAV_TYPE_GCS:
                    return
                st.heartbeats += 1
                st.last_hb_host, st.last_hb_boot = now, b
                st.custom_mode, st.mav_type, st.system_status = msg.custom_mode, msg.type, msg.system_status
                st.armed = bool(msg.base_mode & MODE_FLAG_SAFETY_ARMED)
            elif mtype == "MISSION_CURRENT":
                st.mission_total = getattr(msg, "total", None)
                st.mission_state = getattr(msg, "mission_state", None)
                if b is not None and (not st.current or st.current[-1][1] != msg.seq):
                    st.current.append((b, int(msg.seq)))
            elif mtype == "MISSION_ITEM_REACHED":
                if b is not None and (not st.reached or st.reached[-1][1] != msg.seq):
                    st.reached.append((b, int(msg.seq)))
            elif mtype == "STATUSTEXT":
                text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
                st.statustext.append((b if b is not None else float("nan"), int(msg.severity), text.rstrip("\x00")))

    # -- heartbeat loss
    def check_lost(self, host_now: float | None = None) -> list[int]:
        """Mark vehicles without a recent HEARTBEAT as lost; returns the newly lost ids (callbacks fired)."""
        now = time.time() if host_now is None else host_now
        newly = []
        with self._lock:
            for vid, st in self.states.items():
                if st.lost_at_boot_s is not None or st.last_hb_host is None:
                    continue
                age_host = now - st.last_hb_host
                limit = max(self.heartbeat_timeout_s / max(st.rate(), 1e-3), HEARTBEAT_TIMEOUT_MIN_HOST_S)
                if age_host > limit:
                    st.lost_at_boot_s = st.last_hb_boot if st.last_hb_boot is not None else st.last_boot_s
                    newly.append(vid)
        for vid in newly:
            for cb in self.on_lost:
                cb(vid)
        return newly

    def lost(self) -> list[int]:
        """Ids of the vehicles lost so far (once lost, a vehicle stays on this list; see :meth:`heard`)."""
        with self._lock:
            return [vid for vid, st in self.states.items() if st.lost_at_boot_s is not None]

    def heard(self, vehicle_id: int, host_now: float | None = None) -> bool:
        """A HEARTBEAT came within the loss timeout (a lost vehicle whose link came back is heard again)."""
        now = time.time() if host_now is None else host_now
        st = self.states[vehicle_id]
        with self._lock:
            if st.last_hb_host is None:
                return False
            limit = max(self.heartbeat_timeout_s / max(st.rate(), 1e-3), HEARTBEAT_TIMEOUT_MIN_HOST_S)
            return now - st.last_hb_host <= limit

    # -- progress
    def search_start(self, vehicle_id: int) -> float | None:
        """Vehicle clock at which this vehicle started its search (completed ``search_seq[0]``)."""
        if vehicle_id in self._t0:
            return self._t0[vehicle_id]
        vm = self.missions[vehicle_id]
        if vm.search_seq is None:
            return None
        first = vm.search_seq[0]
        st = self.states[vehicle_id]
        with self._lock:
            t = None
            for b, s in st.reached:
                if s >= first:
                    t = b
                    break
            for b, s in st.current:
                if s > first and (t is None or b < t):
                    t = b
                    break
        if t is None:
            return None
        self._t0[vehicle_id] = t - float(vm.timeline_s[first] or 0.0)
        return self._t0[vehicle_id]

    def fleet_offsets(self, host_now: float | None = None) -> dict[int, float]:
        """Each vehicle's boot-clock offset onto the common flight clock (:meth:`clock_offsets`; all 0 for
        vehicles sharing one clock), re-estimated at most every :data:`OFFSET_REFRESH_S` host seconds and
        frozen once every vehicle has started its search, so the plan clock's zero stays put."""
        if self._frozen_offsets is not None:
            return self._frozen_offsets
        now = time.time() if host_now is None else host_now
        if self._offsets is None or now - self._offsets[0] >= OFFSET_REFRESH_S:
            self._offsets = (now, self.clock_offsets())
        return self._offsets[1]

    def fleet_time(self, vehicle_id: int, host_now: float) -> float | None:
        """The vehicle's clock now, on the common flight clock (see :meth:`fleet_offsets`)."""
        b = self.states[vehicle_id].boot_now(host_now)
        return None if b is None else b - self.fleet_offsets(host_now).get(vehicle_id, 0.0)

    def fleet_search_start(self) -> float | None:
        """The plan clock's zero on the common flight clock: median search start of the vehicles that
        started (all, once all did). Vehicles booted at different moments (separate SITL processes, a
        real fleet) are put on one clock by their offsets first."""
        if self._fleet_t0 is not None:
            return self._fleet_t0
        offsets = self.fleet_offsets()
        starts = [s - offsets.get(v, 0.0) for v, s in ((v, self.search_start(v)) for v in self.missions)
                  if s is not None]
        if starts and len(starts) == len(self.missions):
            self._fleet_t0 = float(np.median(starts))
            self._frozen_offsets = dict(offsets)
        return float(np.median(starts)) if starts else None

    def status(self, vehicle_id: int, host_now: float | None = None) -> VehicleStatus:
        """A snapshot with progress on the plan's clock (lateness > 0: behind the plan)."""
        now = time.time() if host_now is None else host_now
        st = self.states[vehicle_id]
        t0 = self.fleet_search_start()
        with self._lock:
            boot = st.boot_now(now)
            last = st.pos[-1] if st.pos else None
            cur = st.current_seq
            hb_age = (now - st.last_hb_host) if st.last_hb_host is not None else math.inf
            base = dict(vehicle_id=vehicle_id, boot_s=boot, alt_m=last[4] if last else None, current_seq=cur,
                        mission_total=st.mission_total, last_reached=st.last_reached, mode=st.mode_name(),
                        armed=st.armed, heartbeat_age_s=hb_age, lost=st.lost_at_boot_s is not None)
            sched = self.schedules.get(vehicle_id)
            vm = self.missions[vehicle_id]
        xy = None
        extra: dict[str, Any] = {}
        if last is not None:
            xy = tuple(local_xy(self.frame, np.array(last[2]), np.array(last[3])).tolist())
        if sched is not None and vm.search_seq is not None and t0 is not None and boot is not None:
            t_search = boot - self.fleet_offsets(now).get(vehicle_id, 0.0) - t0
            extra["search_t_s"] = t_search
            done = cur is not None and cur > vm.search_seq[1]
            extra["search_done"] = bool(done or (st.last_reached is not None and st.last_reached >= vm.search_seq[1]))
            if xy is not None and cur is not None and not extra["search_done"]:
                late = sched.lateness(np.array([t_search]), np.array([xy]), np.array([cur]))[0]
                if math.isfinite(late):
                    extra["lateness_s"] = float(late)
                    extra["time_to_arrival_s"] = float(sched.t_s[-1] - t_search + late)
            if "time_to_arrival_s" not in extra and not extra["search_done"]:
                extra["time_to_arrival_s"] = float(sched.t_s[-1] - t_search)
        return VehicleStatus(xy_m=xy, **base, **extra)

    def search_done(self, vehicle_id: int) -> bool:
        """The vehicle completed its end-cell waypoint (``search_seq[1]``)."""
        vm = self.missions[vehicle_id]
        if vm.search_seq is None:
            return False
        last = vm.search_seq[1]
        st = self.states[vehicle_id]
        with self._lock:
            since = st.epochs[-1][0] if st.epochs else -math.inf
            return any(s >= last for b, s in st.reached if b >= since) or \
                any(s > last for b, s in st.current if b >= since)

    # -- results
    def clock_offsets(self) -> dict[int, float]:
        """Per-vehicle offset subtracted from its boot clock to put all vehicles on one flight clock."""
        with self._lock:
            rows = {vid: np.array([(p[0], p[1]) for p in st.pos]) for vid, st in self.states.items() if st.pos}
            rates = [st.rate() for st in self.states.values() if st.pos]
        if not rows:
            return {}
        rate = float(np.median(rates)) if rates else 1.0
        off = {vid: float(np.median(a[:, 0] - rate * a[:, 1])) for vid, a in rows.items()}
        ref = min(off.values())
        if max(off.values()) - ref < CLOCK_ALIGN_TOL_S:
            return {vid: 0.0 for vid in off}
        return {vid: o - ref for vid, o in off.items()}

    def tracks(self) -> dict[int, Track]:
        """Every vehicle's :class:`sitl.gcs.report.Track` on the common flight clock."""
        offsets = self._frozen_offsets if self._frozen_offsets is not None else self.clock_offsets()
        out = {}
        with self._lock:
            for vid, st in self.states.items():
                off = offsets.get(vid, 0.0)
                pos = np.array(st.pos, dtype=float).reshape(-1, 5)
                cur = np.array(st.current, dtype=float).reshape(-1, 2)
                rea = np.array(st.reached, dtype=float).reshape(-1, 2)
                t = pos[:, 0] - off
                cur[:, 0] -= off
                rea[:, 0] -= off
                if len(cur):
                    k = np.searchsorted(cur[:, 0], t, side="right") - 1
                    cseq = np.where(k >= 0, cur[np.clip(k, 0, None), 1], -1).astype(np.int64)
                else:
                    cseq = np.full(len(t), -1, dtype=np.int64)
                out[vid] = Track(
                    vehicle_id=vid, t_s=t, lat=pos[:, 2], lon=pos[:, 3], alt_m=pos[:, 4], current_seq=cseq,
                    reached=rea, current=cur,
                    lost_at_s=None if st.lost_at_boot_s is None else st.lost_at_boot_s - off,
                    statustext=tuple((b - off, sev, txt) for b, sev, txt in st.statustext),
                    epochs=tuple((b - off, vm) for b, vm in st.epochs),
                )
        return out


def tracks_from_tlog(path: str | Path, missions: dict[int, VehicleMission], frame: LocalFrame) -> dict[int, Track]:
    """Rebuild the flown tracks from a recorded ``.tlog`` (pymavlink replay, host times from the log)."""
    from pymavlink import mavutil

    mon = FlightMonitor(missions, frame)
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    try:
        while True:
            msg = conn.recv_match(type=list(MONITORED))
            if msg is None:
                break
            mon.handle(msg, None, getattr(msg, "_timestamp", None))
    finally:
        conn.close()
    return mon.tracks()


class LiveView:
    """Per-vehicle progress on a stream (stderr): item i of n, search time, lateness, ETA, mode, heartbeat.

    On a terminal the block is redrawn in place every :data:`VIEW_INTERVAL_S`;
    on a file or pipe a block is appended every :data:`VIEW_LOG_INTERVAL_S`.
    """

    def __init__(self, monitor: FlightMonitor, stream=None, interval_s: float | None = None):
        self.monitor = monitor
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s if interval_s is not None else (VIEW_INTERVAL_S if self.tty else VIEW_LOG_INTERVAL_S)
        self._last = -math.inf
        self._lines = 0

    def lines(self, host_now: float | None = None) -> list[str]:
        """The text lines of the current view."""
        out = []
        for vid in sorted(self.monitor.missions):
            s = self.monitor.status(vid, host_now)
            n = len(self.monitor.missions[vid].mission) - 1
            item = f"item {min(s.current_seq, n) if s.current_seq is not None else '-'}/{n}"
            t = f"t {s.search_t_s:7.1f} s" if s.search_t_s is not None else "t       -  "
            late = f"late {s.lateness_s:+6.1f} s" if s.lateness_s is not None else "late      -  "
            eta = f"ETA {s.time_to_arrival_s:7.1f} s" if s.time_to_arrival_s is not None else (
                "arrived      " if s.search_done else "ETA       -  ")
            state = "LOST" if s.lost else f"{s.mode}{' armed' if s.armed else ''}"
            hb = f"hb {s.heartbeat_age_s:4.1f} s" if math.isfinite(s.heartbeat_age_s) else "hb    -"
            out.append(f"  vehicle {vid:3d}  {item:>13}  {t}  {late}  {eta}  {state:<13} {hb}")
        return out

    def update(self, force: bool = False) -> None:
        """Redraw (or append) the view if its interval has passed."""
        now = time.monotonic()
        if not force and now - self._last < self.interval_s:
            return
        self._last = now
        lines = self.lines()
        if self.tty and self._lines:
            self.stream.write(f"\x1b[{self._lines}F")
        for ln in lines:
            self.stream.write(("\x1b[2K" if self.tty else "") + ln + "\n")
        self._lines = len(lines)
        self.stream.flush()
