"""Keep the plan's clock in flight (issue 10 part 2): ``none``, ``speed`` or ``guided``.

A plan is a schedule: UAV k must be over cell c_t at step t. A waypoint
mission alone drifts off it (corners, late speed changes). Two closed loops
run beside the :class:`sitl.gcs.monitor.FlightMonitor`, on the vehicle clock:

``speed`` (default) -- :class:`SpeedKeeper`
    Every :data:`SPEED_PERIOD_S` (and at once when the vehicle starts a new
    leg, because the mission's own DO_CHANGE_SPEED items reset the speed at
    every corner) the vehicle's along-track progress is compared with the
    plan's timeline (:meth:`sitl.gcs.schedule.SearchSchedule.project` gives the
    planned time ``tau`` of where it is; lateness ``l = t - tau``). To be back
    on the clock after a horizon ``H`` it must cover ``H + l`` seconds of plan
    in ``H`` seconds, so the commanded ground speed is
    ``v = v_leg * (1 + l / H)`` clipped to ``[SPEED_MIN_FRACTION * v_leg,
    v_max]`` and sent as MAV_CMD_DO_CHANGE_SPEED (COMMAND_LONG, honoured in
    AUTO; p1 = 1 ground speed, p2 = v, p3 = -1). ArduCopter applies a speed
    increase only about :data:`SPEED_UP_LATENCY_S` later and restarts that
    wait on every new command (and the mission's own speed items at the
    corners do the same), so increases are not re-sent while one is pending
    and each planned speed-up is sent one latency before its corner
    (:class:`SpeedKeeper`). On missions exported with ``--timing arrival``
    (one speed, no speed items at the corners) the keeper sets every leg's
    speed itself and keeps the plan's per-step clock (tools/bench_timekeeping.py).

``guided`` -- :class:`GuidedKeeper`
    The vehicle is switched to GUIDED once its search starts and follows the
    plan's time-stamped trajectory: SET_POSITION_TARGET_GLOBAL_INT with the
    planned position ``GUIDED_LEAD_S`` ahead plus a proportional correction and
    the planned velocity as feed-forward, at :data:`GUIDED_RATE_HZ` (vehicle
    clock; host rate capped at :data:`GUIDED_MAX_HOST_HZ`). Before switching, the
    vehicle's current mission item is kept pointing ahead (MISSION_SET_CURRENT
    to the next search waypoint), and at the end of the search, on a link loss
    reported by the monitor, or on :meth:`stop`, the vehicle is put back into
    AUTO at the right item so losing the ground station never leaves it
    without a mission.

``none`` flies the uploaded mission as it is.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from sitl.mavlink.ardupilot_profile import COPTER_MODES, PLANE_MODES
from sitl.mavlink.protocol import (CMD_DO_CHANGE_SPEED, CMD_DO_SET_MODE, FRAME_GLOBAL_RELATIVE_ALT_INT,
                                   MODE_FLAG_CUSTOM_MODE_ENABLED, TYPEMASK_ACCELERATION_IGNORE, TYPEMASK_YAW_IGNORE)

from sitl.gcs.monitor import FlightMonitor

MODES = ("none", "speed", "guided")

SPEED_PERIOD_S = 1.0
"""Vehicle-clock period of the speed loop (the issue: "each second")."""
SPEED_HORIZON_S = 8.0
"""Time over which the speed loop cancels the lateness (s of vehicle clock)."""
SPEED_MIN_FRACTION = 0.3
"""Never command less than this fraction of the leg's planned speed (keeps the vehicle moving)."""
SPEED_MAX_FACTOR = 1.5
"""Default speed limit as a multiple of the fastest planned leg when the mission names none."""
SPEED_DEADBAND_M_S = 0.05
"""Speeds closer than this count as equal (no command)."""
SPEED_UP_THRESHOLD_M_S = 0.3
"""An increase is worth a command (and its latency) only when at least this large."""
SPEED_UP_LATENCY_S = 5.0
"""Vehicle seconds before a commanded speed increase is in force (ArduCopter re-plans its S-curve and
applies a new speed late in the leg, docs/ardupilot.md; the simulator's calibration)."""
LOOP_POLL_HOST_S = 0.01
"""Host sleep of the keeper thread between checks."""
GUIDED_RATE_HZ = 5.0
"""SET_POSITION_TARGET_GLOBAL_INT rate on the vehicle clock (issue 10: 5 Hz or more)."""
GUIDED_MAX_HOST_HZ = 50.0
"""...capped in host time (a sped-up simulator gets fewer targets per simulated second)."""
GUIDED_LEAD_S = 1.0
"""The position target leads the planned position by at least this much plan time (and by half the
observed interval between targets: a sped-up simulator gets few targets per simulated second)."""
HAND_BACK_RETRY_S = 1.0
"""Vehicle seconds between repeated AUTO hand-backs while the vehicle is heard but not yet in AUTO."""
GUIDED_LEG_WINDOW_S = 10.0
"""The leg a GUIDED vehicle is on is looked for among those planned within this of the plan time."""



@dataclass(frozen=True)
class SpeedCommand:
    """One DO_CHANGE_SPEED decided by the loop (for logs and tests)."""

    vehicle_id: int
    boot_s: float
    lateness_s: float
    speed_m_s: float


def speed_for_lateness(lateness_s: float, leg_speed_m_s: float, max_speed_m_s: float,
                       horizon_s: float = SPEED_HORIZON_S) -> float:
    """Ground speed cancelling ``lateness_s`` over ``horizon_s`` (issue 10 ``speed``): ``v_leg (1 + l / H)``, clipped."""
    v = leg_speed_m_s * (1.0 + lateness_s / horizon_s)
    return float(np.clip(v, SPEED_MIN_FRACTION * leg_speed_m_s, max_speed_m_s))


class _Keeper:
    """A thread per fleet that runs a control step for every vehicle on its vehicle clock."""

    period_s = SPEED_PERIOD_S

    def __init__(self, monitor: FlightMonitor, links: dict, *, max_speed_m_s: dict[int, float] | None = None):
        self.monitor = monitor
        self.links = dict(links)
        self.max_speed = {}
        for vid, sc in monitor.schedules.items():
            vm = monitor.missions[vid]
            fastest = float(np.max(sc.leg_speed(np.arange(1, len(sc.seqs))))) if len(sc.seqs) > 1 else vm.cruise_speed_m_s
            given = (max_speed_m_s or {}).get(vid) or sc.speed_limit_m_s or 0.0
            self.max_speed[vid] = float(given) if given > 0 else SPEED_MAX_FACTOR * max(fastest, vm.cruise_speed_m_s)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.commands_: list = []
        self.errors_: list[str] = []

    def start(self) -> "_Keeper":
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._finish()

    def _finish(self) -> None:
        pass

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.time()
            for vid in list(self.links):
                try:
                    self.step(vid, now)
                except Exception as exc:  # a control step must not kill the loop
                    self.errors_.append(f"vehicle {vid}: {exc!r}")
            self._stop.wait(LOOP_POLL_HOST_S)

    def step(self, vid: int, host_now: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class SpeedKeeper(_Keeper):
    """Closed-loop DO_CHANGE_SPEED time keeping (issue 10 part 2, ``speed``); see the module docstring.

    ArduCopter (and the simulator calibrated on it) applies a speed *increase*
    only :data:`SPEED_UP_LATENCY_S` after the command (a new S-curve), and
    restarts that wait on every new command; a *decrease* acts at once; the
    mission's own DO_CHANGE_SPEED items do the same at the corners. The loop
    therefore keeps a model of the speed in force and of a pending increase,
    never re-sends an increase while one is pending, sends decreases at once,
    and front-runs the next planned speed-up: it sends the next leg's speed
    :data:`SPEED_UP_LATENCY_S` before that corner (when no planned slow-down
    lies in between), so it is in force when the leg begins.

    Attributes: ``commands_`` (every :class:`SpeedCommand` sent), ``errors_``.
    """

    def __init__(self, monitor: FlightMonitor, links: dict, *, horizon_s: float = SPEED_HORIZON_S,
                 period_s: float = SPEED_PERIOD_S, max_speed_m_s: dict[int, float] | None = None,
                 latency_s: float | None = None):
        super().__init__(monitor, links, max_speed_m_s=max_speed_m_s)
        self.horizon_s = float(horizon_s)
        self.period_s = float(period_s)
        self.latency_s = SPEED_UP_LATENCY_S if latency_s is None else float(latency_s)
        self._next: dict[int, float] = {}
        self._leg: dict[int, int] = {}
        self._v: dict[int, float] = {}  # speed request in force (model)
        self._pending: dict[int, tuple[float, float] | None] = {}  # (vehicle time in force, speed)
        self._do: dict[int, dict[int, float]] = {vid: self._do_table(vid) for vid in monitor.schedules}

    def _do_table(self, vid: int) -> dict[int, float]:
        """Leg j -> the speed the mission's DO_CHANGE_SPEED items set when leg j begins."""
        sc = self.monitor.schedules[vid]
        vm = self.monitor.missions[vid]
        table = {}
        for j in range(1, len(sc.seqs)):
            sp = [it.param2 for it in vm.mission[int(sc.seqs[j - 1]) + 1:int(sc.seqs[j])]
                  if it.command == CMD_DO_CHANGE_SPEED and it.param2 > 0]
            if sp:
                table[j] = float(sp[-1])
        return table

    def reset(self, vid: int) -> None:
        """The vehicle got a new mission in flight (replanning): start over on its legs."""
        self._do[vid] = self._do_table(vid)
        for d in (self._leg, self._next, self._pending):
            d.pop(vid, None)

    def _apply_mission_items(self, vid: int, j_from: int, j_to: int, boot_s: float) -> None:
        """The mission's DO_CHANGE_SPEED items executed at the corners j_from+1..j_to (vehicle semantics)."""
        for j in range(j_from + 1, j_to + 1):
            x = self._do[vid].get(j)
            if x is None:
                continue
            x = min(x, self.max_speed[vid])
            if x <= self._v[vid] + SPEED_DEADBAND_M_S:
                self._v[vid], self._pending[vid] = x, None
            else:
                self._pending[vid] = (boot_s + self.latency_s, x)

    def _desired(self, vid: int, j: int, lateness_s: float) -> float:
        sc = self.monitor.schedules[vid]
        v_leg = float(sc.leg_speed(np.array([j]))[0])
        return speed_for_lateness(lateness_s, v_leg, self.max_speed[vid], self.horizon_s) if v_leg > 0 else 0.0

    def decide(self, vid: int, host_now: float) -> SpeedCommand | None:
        """The speed command due now for vehicle ``vid`` (None: nothing to send)."""
        mon = self.monitor
        s = mon.status(vid, host_now)
        sc = mon.schedules.get(vid)
        if sc is None or s.lost or s.boot_s is None or s.lateness_s is None or s.current_seq is None:
            return None
        b, late = s.boot_s, s.lateness_s
        j = int(sc.leg_index(np.array([s.current_seq]))[0])
        n = len(sc.seqs)
        if not 1 <= j < n:
            return None
        prev = self._leg.get(vid)
        if prev is None and vid in self._v:  # a new mission (reset): the speed in force stays
            pass
        elif prev is None:  # first look: the leg's planned speed is in force
            self._v[vid] = min(float(sc.leg_speed(np.array([j]))[0]) or self.max_speed[vid], self.max_speed[vid])
            self._pending[vid] = None
        elif j > prev:
            self._apply_mission_items(vid, prev, j, b)
        new_leg = prev != j
        self._leg[vid] = j
        pend = self._pending.get(vid)
        if pend is not None and b >= pend[0]:
            self._v[vid], self._pending[vid], pend = pend[1], None, None
        if not new_leg and b < self._next.get(vid, -math.inf):
            return None
        self._next[vid] = b + self.period_s
        target = self._desired(vid, j, late)
        # front-run the next planned speed-up that begins about one latency from now
        tau = s.search_t_s - late  # planned time of the vehicle's progress
        for k in range(j + 1, n):
            lead = sc.t_s[k - 1] - tau  # planned time to the corner where leg k begins
            if lead > self.latency_s + 2 * self.period_s:
                break
            x = self._do[vid].get(k)
            v_k = self._desired(vid, k, late)
            if x is not None and x < self._desired(vid, k - 1, late) - SPEED_DEADBAND_M_S:
                break  # the mission slows down at that corner first: it would cancel a front-run increase
            if v_k > self._desired(vid, k - 1, late) + SPEED_UP_THRESHOLD_M_S:
                if lead >= self.latency_s:
                    target = max(target, v_k)  # in force when leg k begins
                break
            if v_k < self._desired(vid, k - 1, late) - SPEED_DEADBAND_M_S or x is not None:
                break  # a slow-down (sent at that corner) or the mission's own speed item comes first
        v_now = self._v[vid]
        if target < v_now - SPEED_DEADBAND_M_S:
            self._v[vid], self._pending[vid] = target, None  # a decrease acts at once
        elif target > v_now + SPEED_UP_THRESHOLD_M_S and pend is None:
            self._pending[vid] = (b + self.latency_s, target)
        else:
            return None
        return SpeedCommand(vid, b, late, target)

    def step(self, vid: int, host_now: float) -> None:
        cmd = self.decide(vid, host_now)
        if cmd is None:
            return
        v = self.links[vid]
        v.send(v.mav.command_long_encode(vid, v.component_id, CMD_DO_CHANGE_SPEED, 0,
                                         1, cmd.speed_m_s, -1, 0, 0, 0, 0))
        self.commands_.append(cmd)


class GuidedKeeper(_Keeper):
    """Trajectory following in GUIDED (issue 10 part 2, ``guided``); see the module docstring."""

    def __init__(self, monitor: FlightMonitor, links: dict, *, rate_hz: float = GUIDED_RATE_HZ,
                 lead_s: float = GUIDED_LEAD_S, max_speed_m_s: dict[int, float] | None = None):
        super().__init__(monitor, links, max_speed_m_s=max_speed_m_s)
        self.rate_hz = float(rate_hz)
        self.lead_s = float(lead_s)
        self._next_boot: dict[int, float] = {}
        self._next_host: dict[int, float] = {}
        self._guided: dict[int, bool] = {}
        self._handed_back: dict[int, int | None] = {}
        self._insist_due: dict[int, float] = {}
        self.hand_backs_ = 0
        self._leg: dict[int, int] = {}
        self._current_sent: dict[int, int] = {}
        self._current_due: dict[int, float] = {}
        self._last_target: dict[int, float] = {}
        self._gap: dict[int, float] = {}
        self.targets_ = 0

    def reset(self, vid: int) -> None:
        """The vehicle got a new mission in flight (replanning): find its leg afresh."""
        for d in (self._leg, self._current_sent, self._current_due):
            d.pop(vid, None)

    def _modes(self, vid: int) -> tuple[int, int]:
        plane = self.monitor.missions[vid].vehicle_type == "plane"
        modes = PLANE_MODES if plane else COPTER_MODES
        return modes["GUIDED"], modes["AUTO"]

    def _set_mode(self, vid: int, mode: int) -> None:
        v = self.links[vid]
        v.send(v.mav.command_long_encode(vid, v.component_id, CMD_DO_SET_MODE, 0,
                                         MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0))

    def _set_current(self, vid: int, seq: int) -> None:
        v = self.links[vid]
        v.send(v.mav.mission_set_current_encode(vid, v.component_id, int(seq)))

    def _progress_leg(self, vid: int, xy: tuple[float, float] | None, t: float) -> int:
        """Index j of the waypoint the vehicle is flying to (it never goes back).

        Among the legs planned within :data:`GUIDED_LEG_WINDOW_S` of search time
        ``t`` (a time-kept vehicle is near its planned leg; a self-crossing path
        is not confused), the leg nearest the vehicle's position.
        """
        sc = self.monitor.schedules[vid]
        n = len(sc.seqs)
        prev = self._leg.get(vid, 1)
        if n < 2:
            return prev
        lo = int(np.clip(np.searchsorted(sc.t_s, t - GUIDED_LEG_WINDOW_S, side="right"), 1, n - 1))
        hi = int(np.clip(np.searchsorted(sc.t_s, t + GUIDED_LEG_WINDOW_S, side="right"), 1, n - 1))
        lo = max(lo, prev)
        if xy is None or hi < lo:
            j = max(prev, min(hi, n - 1))
        else:
            p = np.asarray(xy, dtype=float)
            d = [_seg_dist(p, sc.xy_m[k - 1], sc.xy_m[k]) for k in range(lo, hi + 1)]
            j = lo + int(np.argmin(d))
        self._leg[vid] = j
        return j

    def _keep_current(self, vid: int, j: int, boot_s: float, reported: int | None) -> None:
        """MISSION_SET_CURRENT to the waypoint being flown to: AUTO resumes there (on hand-back or link loss)."""
        sc = self.monitor.schedules[vid]
        seq = int(sc.seqs[min(j, len(sc.seqs) - 1)])
        if self._current_sent.get(vid) != seq or (reported != seq and boot_s >= self._current_due.get(vid, 0.0)):
            self._set_current(vid, seq)
            self._current_sent[vid] = seq
            self._current_due[vid] = boot_s + 1.0

    def hand_back(self, vid: int) -> None:
        """AUTO at the waypoint the vehicle is flying to: the uploaded mission resumes there.

        Sent a few times at once (a lossy link), then again every :data:`HAND_BACK_RETRY_S` of
        vehicle time while the vehicle is heard and still not in AUTO (a link that came back).
        """
        if vid in self._handed_back:
            return
        sc = self.monitor.schedules[vid]
        j = self._leg.get(vid)
        if j is None:
            self._handed_back[vid] = None
            return  # never taken over: the vehicle is still on its mission
        seq = int(sc.seqs[min(j, len(sc.seqs) - 1)])
        _, auto = self._modes(vid)
        self._handed_back[vid] = seq
        for _ in range(3):  # fire a few times: commands may be lost on a lossy link
            self._set_current(vid, seq)
            self._set_mode(vid, auto)
        self.hand_backs_ += 1

    def _insist(self, vid: int, host_now: float) -> None:
        seq = self._handed_back.get(vid)
        st = self.monitor.states[vid]
        _, auto = self._modes(vid)
        if seq is None or st.custom_mode == auto or st.last_hb_host is None or host_now - st.last_hb_host > 1.0:
            return
        b = st.boot_now(host_now)
        if b is None or b < self._insist_due.get(vid, -math.inf):
            return
        self._insist_due[vid] = b + HAND_BACK_RETRY_S
        self._set_current(vid, seq)
        self._set_mode(vid, auto)

    def step(self, vid: int, host_now: float) -> None:
        if vid in self._handed_back:
            self._insist(vid, host_now)
            return
        mon = self.monitor
        s = mon.status(vid, host_now)
        sc = mon.schedules[vid]
        if s.lost:
            self.hand_back(vid)
            return
        if s.search_t_s is None or s.boot_s is None or s.search_t_s < sc.t_s[0]:
            return
        if s.boot_s < self._next_boot.get(vid, -math.inf) or host_now < self._next_host.get(vid, -math.inf):
            return
        self._next_boot[vid] = s.boot_s + 1.0 / self.rate_hz
        self._next_host[vid] = host_now + 1.0 / GUIDED_MAX_HOST_HZ
        last = self._last_target.get(vid)
        if last is not None and s.boot_s > last:  # vehicle time between our targets (EWMA)
            gap = self._gap.get(vid, s.boot_s - last)
            self._gap[vid] = 0.8 * gap + 0.2 * (s.boot_s - last)
        self._last_target[vid] = s.boot_s
        # a target is held until the next one: lead it by half that interval so it is right on average
        lead = max(self.lead_s, 0.5 * self._gap.get(vid, 0.0))
        t = s.search_t_s
        guided, _ = self._modes(vid)
        if vid not in self._leg:
            self._leg[vid] = int(np.clip(np.searchsorted(sc.t_s, t, side="right"), 1, max(len(sc.seqs) - 1, 1)))
        j = self._progress_leg(vid, s.xy_m, t)
        if t >= sc.t_s[-1]:
            self._leg[vid] = len(sc.seqs) - 1
            self.hand_back(vid)  # the plan is over: AUTO finishes at the end cell and lands
            return
        self._keep_current(vid, j, s.boot_s, s.current_seq)
        if not self._guided.get(vid):
            self._set_mode(vid, guided)
            self._guided[vid] = True
        target = sc.planned_position(np.array(t + lead))
        vel = sc.planned_velocity(np.array(t + lead))
        lat, lon = mon.frame.to_geodetic(np.array(target[0]), np.array(target[1]))
        alt = float(mon.missions[vid].mission[int(sc.seqs[-1])].z)
        v = self.links[vid]
        mask = TYPEMASK_ACCELERATION_IGNORE | TYPEMASK_YAW_IGNORE  # position + velocity
        v.send(v.mav.set_position_target_global_int_encode(
            int(s.boot_s * 1000) & 0xFFFFFFFF, vid, v.component_id, FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
            int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), alt,
            float(vel[1]), float(vel[0]), 0.0,  # NED: vx north, vy east
            0.0, 0.0, 0.0, 0.0, 0.0))
        self.targets_ += 1

    def _finish(self) -> None:
        for vid in list(self.links):
            if self._guided.get(vid) and vid not in self._handed_back:
                try:
                    self.hand_back(vid)
                except Exception as exc:
                    self.errors_.append(f"vehicle {vid}: hand back: {exc!r}")


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    f = float(np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-9), 0.0, 1.0))
    return float(np.hypot(*(p - (a + f * ab))))


def make_keeper(mode: str, monitor: FlightMonitor, links: dict, **kwargs) -> _Keeper | None:
    """The time keeper for ``--timekeeping MODE`` (None for ``none``)."""
    if mode == "none":
        return None
    if mode == "speed":
        return SpeedKeeper(monitor, links, **kwargs)
    if mode == "guided":
        return GuidedKeeper(monitor, links, **kwargs)
    raise ValueError(f"timekeeping must be one of {', '.join(MODES)}, got {mode!r}")
