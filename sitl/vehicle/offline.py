"""Fly a mission with the simulator's navigator and kinematics, without sockets, as fast as possible.

The same :class:`~sitl.vehicle.navigator.Navigator` a :class:`SimVehicle` runs,
stepped in a loop: for calibration (tools/calibrate_copter.py), predictions and
tests that need a long flight in a fraction of a second.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sitl.vehicle.navigator import MS_COMPLETE, Navigator
from sitl.vehicle.params import Params


class _Recorder:
    def __init__(self):
        self.reached_log: list[tuple[float, int]] = []
        self.texts: list[str] = []
        self.nav: Navigator | None = None

    def reached(self, seq):
        """Record a MISSION_ITEM_REACHED."""
        self.reached_log.append((self.nav.t, seq))

    def text(self, msg, severity):
        """Record a STATUSTEXT."""
        self.texts.append(msg)

    def current(self, seq):
        """MISSION_CURRENT changes are not recorded offline."""
        pass

    def landed(self):
        """Disarm on landing, like the vehicle."""
        if self.nav.armed:
            self.nav.disarm()


@dataclass
class OfflineFlight:
    """Result of :func:`fly`: track samples and MISSION_ITEM_REACHED events (sim seconds)."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    speed: np.ndarray
    reached: list[tuple[float, int]] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    completed: bool = False

    def reached_time(self, seq: int) -> float | None:
        """Time of the first MISSION_ITEM_REACHED for ``seq``."""
        return next((t for t, s in self.reached if s == seq), None)


def fly(items, home, vehicle_type: str = "copter", params: dict | None = None, dt: float = 0.05,
        max_time_s: float = 7200.0, sample_s: float = 0.1, stop_at_seq: int | None = None,
        utc_start: float | None = None) -> OfflineFlight:
    """Arm, start the mission (home at seq 0) and step until it completes, ``stop_at_seq`` is reached
    (MISSION_ITEM_REACHED with that seq or a later one) or ``max_time_s``. ``utc_start``: the simulated
    UNIX time at t = 0 (NAV_DELAY's time of day); the wall clock when None."""
    p = Params(vehicle_type, tuple((params or {}).items()))
    rec = _Recorder()
    nav = Navigator(vehicle_type, p, tuple(home), rec)
    if utc_start is not None:
        nav.clock_utc = lambda: utc_start + nav.t
    rec.nav = nav
    nav.set_items(tuple(items))
    nav.arm()
    nav.start_mission(1)
    ts, la, lo, al, sp = [], [], [], [], []
    every = max(1, int(round(sample_s / dt)))
    k = 0
    while nav.t < max_time_s:
        nav.step(dt)
        k += 1
        if k % every == 0:
            s = nav.state
            ts.append(nav.t)
            la.append(s.lat)
            lo.append(s.lon)
            al.append(s.alt)
            sp.append(s.groundspeed)
        if nav.mission_state == MS_COMPLETE and (nav.task is None):
            break
        if stop_at_seq is not None and rec.reached_log and rec.reached_log[-1][1] >= stop_at_seq:
            break
    return OfflineFlight(np.array(ts), np.array(la), np.array(lo), np.array(al), np.array(sp), rec.reached_log,
                         rec.texts, nav.mission_state == MS_COMPLETE)
