"""The plan's clock along a vehicle's search legs: progress, lateness, cross-track error.

A mission is a schedule (issue 10): the exporter stores in
``VehicleMission.timeline_s[i]`` the time, after the search start, at which
item i completes. Between two consecutive NAV waypoints of the search the
vehicle flies one straight leg at a constant planned speed, so the planned
time at any point of a leg is linear in the distance along it.

The vehicle reports which waypoint it is flying to (MISSION_CURRENT), so the
leg is known without guessing where a self-crossing path is being flown: the
vehicle's position is projected on the leg ending at its current item, which
gives the *planned time of its progress* ``tau``; its lateness at search time
``t`` is ``t - tau`` (positive = late). This module only knows the mission
types (``sitl.mavlink.protocol``) and geodesy; it is shared by the live
monitor, the time keeper and the flight report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from missionplan.export.mission import VehicleMission
from missionplan.world.geodesy import LocalFrame


def local_xy(frame: LocalFrame, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """(lat, lon) degrees, any shape -> (..., 2) local metres (x east, y north; spec: Coordinates)."""
    x, y = frame.to_local(np.asarray(lat, dtype=float), np.asarray(lon, dtype=float))
    return np.stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)], axis=-1)


@dataclass(frozen=True)
class SearchSchedule:
    """One vehicle's search legs on the plan's clock (issue 10: "a plan is a schedule").

    ``seqs[j]`` are the mission seqs of the search's NAV waypoints (from
    ``search_seq[0]``, the start cell, to ``search_seq[1]``, the end cell),
    ``xy_m[j]`` their local positions and ``t_s[j]`` their planned completion
    times after the search start (``VehicleMission.timeline_s``).
    """

    vehicle_id: int
    seqs: np.ndarray = field(repr=False)
    xy_m: np.ndarray = field(repr=False)
    t_s: np.ndarray = field(repr=False)
    speed_limit_m_s: float = 0.0

    @classmethod
    def from_mission(cls, vm: VehicleMission, frame: LocalFrame) -> "SearchSchedule":
        """Legs of ``vm``'s search path (``search_seq``) with their ``timeline_s`` times."""
        if vm.search_seq is None:
            raise ValueError(f"vehicle {vm.vehicle_id}: mission has no search_seq")
        first, last = vm.search_seq
        if len(vm.timeline_s) != len(vm.mission):
            raise ValueError(f"vehicle {vm.vehicle_id}: timeline_s has {len(vm.timeline_s)} entries "
                             f"for {len(vm.mission)} items")
        seqs = [s for s in range(first, last + 1)
                if vm.mission[s].is_nav and vm.timeline_s[s] is not None]
        if len(seqs) < 1:
            raise ValueError(f"vehicle {vm.vehicle_id}: no timed NAV items in search_seq {vm.search_seq}")
        # a NAV item without a position (NAV_DELAY holding for the synchronised start) stays where the
        # last positioned item before it put the vehicle
        lat, lon = [], []
        for s in seqs:
            k = s
            while k > 0 and vm.mission[k].x == 0 and vm.mission[k].y == 0:
                k -= 1
            lat.append(vm.mission[k].lat)
            lon.append(vm.mission[k].lon)
        xy = local_xy(frame, np.array(lat), np.array(lon))
        t = np.array([float(vm.timeline_s[s]) for s in seqs])
        arr = np.asarray(seqs, dtype=np.int64)
        for a in (arr, xy, t):
            a.setflags(write=False)
        return cls(vm.vehicle_id, arr, xy, t, float(vm.meta.get("max_speed_m_s", 0.0) or 0.0))

    @property
    def duration_s(self) -> float:
        """Planned search time from the start cell to the end cell."""
        return float(self.t_s[-1] - self.t_s[0])

    def leg_index(self, current_seq: np.ndarray) -> np.ndarray:
        """Index j of the waypoint being flown to for MISSION_CURRENT ``current_seq``.

        DO items between waypoints map to the next waypoint. 0 means the
        vehicle is still flying to the start cell (search not begun),
        ``len(seqs)`` that it is past the end cell.
        """
        return np.searchsorted(self.seqs, np.asarray(current_seq, dtype=np.int64), side="left")

    def project(self, xy: np.ndarray, current_seq: np.ndarray, neighbours: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Planned time of progress ``tau`` and cross-track error (m) of positions on their legs.

        ``xy`` (n, 2) local metres, ``current_seq`` (n,) MISSION_CURRENT.
        The leg is the one ending at the current item, or one of its
        ``neighbours`` on either side when the position lies nearer to it (a
        position report and MISSION_CURRENT sampled a moment apart around a
        corner, or a current item set from the ground in GUIDED).
        ``tau`` is NaN before the search start and after the end cell
        (search time outside the schedule); the cross-track error is the
        distance to the leg's segment (NaN outside the search).
        """
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        j = self.leg_index(current_seq)
        n = len(self.seqs)
        inside = (j >= 1) & (j < n)
        if n < 2:
            nan = np.full(len(xy), np.nan)
            return nan, nan.copy()
        best_d = np.full(len(xy), np.inf)
        tau = np.full(len(xy), np.nan)
        xte = np.full(len(xy), np.nan)
        # the current leg first: a neighbour wins only when strictly nearer
        for off in [0] + [o for k in range(1, neighbours + 1) for o in (-k, k)]:
            jb = np.clip(j + off, 1, n - 1)
            ja = jb - 1
            a, b = self.xy_m[ja], self.xy_m[jb]
            ab = b - a
            l2 = np.einsum("ij,ij->i", ab, ab)
            f = np.where(l2 > 0, np.einsum("ij,ij->i", xy - a, ab) / np.where(l2 > 0, l2, 1.0), 1.0)
            f = np.clip(f, 0.0, 1.0)
            foot = a + f[:, None] * ab
            d = np.hypot(*(xy - foot).T)
            better = d < best_d - 1e-9
            best_d = np.where(better, d, best_d)
            tau = np.where(better, self.t_s[ja] + f * (self.t_s[jb] - self.t_s[ja]), tau)
            xte = np.where(better, d, xte)
        return np.where(inside, tau, np.nan), np.where(inside, xte, np.nan)

    def lateness(self, t_search_s: np.ndarray, xy: np.ndarray, current_seq: np.ndarray) -> np.ndarray:
        """Lateness (s, > 0 late) at search times ``t_search_s`` (issue 10, "along-track progress")."""
        tau, _ = self.project(xy, current_seq)
        return np.asarray(t_search_s, dtype=float) - tau

    def planned_position(self, t_search_s: np.ndarray) -> np.ndarray:
        """Where the schedule puts the vehicle at search time(s) ``t`` ((..., 2) metres, clamped to the ends)."""
        t = np.asarray(t_search_s, dtype=float)
        x = np.interp(t, self.t_s, self.xy_m[:, 0])
        y = np.interp(t, self.t_s, self.xy_m[:, 1])
        return np.stack([x, y], axis=-1)

    def planned_velocity(self, t_search_s: np.ndarray) -> np.ndarray:
        """Planned ground velocity (m/s, (..., 2)) at search time(s) ``t``; zero outside the search."""
        t = np.asarray(t_search_s, dtype=float)
        dt = np.diff(self.t_s)
        if len(dt) == 0:
            return np.zeros(t.shape + (2,))
        vel = np.diff(self.xy_m, axis=0) / np.where(dt > 0, dt, np.inf)[:, None]
        k = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(dt) - 1)
        inside = (t >= self.t_s[0]) & (t < self.t_s[-1])
        return np.where(inside[..., None], vel[k], 0.0)

    def leg_speed(self, j: np.ndarray) -> np.ndarray:
        """Planned ground speed (m/s) of the leg ending at waypoint index j (0 outside)."""
        j = np.asarray(j)
        n = len(self.seqs)
        if n < 2:
            return np.zeros(j.shape)
        jb = np.clip(j, 1, n - 1)
        d = np.hypot(*(self.xy_m[jb] - self.xy_m[jb - 1]).T)
        dt = self.t_s[jb] - self.t_s[jb - 1]
        v = np.where(dt > 0, d / np.where(dt > 0, dt, 1.0), 0.0)
        return np.where((j >= 1) & (j < n), v, 0.0)


def plan_clock(vm: VehicleMission, cells: np.ndarray, step_s: float, cell_size_m: float, frame: LocalFrame,
               shift_s: float = 0.0) -> VehicleMission:
    """``vm`` with the search items' ``timeline_s`` on the plan's own clock: cell k at ``k * step_s`` (+ shift).

    A per-step mission already carries that clock (unchanged then, to rounding);
    an ``arrival``-timed one (one constant speed, diagonal steps as long as
    orthogonal ones in time) gets the times the plan means. Waypoints are matched
    to the plan's cells in order (a path that revisits a cell is matched
    forward); DO items take the time of the waypoint before them.
    """
    from dataclasses import replace

    if vm.search_seq is None or len(vm.timeline_s) != len(vm.mission):
        return vm
    cells = np.asarray(cells, dtype=np.int64)
    first, last = vm.search_seq
    tl = list(vm.timeline_s)
    k = 0
    t_prev = None
    for s in range(first, last + 1):
        it = vm.mission[s]
        if it.is_nav and not (it.x == 0 and it.y == 0):
            xy = local_xy(frame, np.array(it.lat), np.array(it.lon))
            c = np.floor(xy / cell_size_m).astype(np.int64)
            hit = np.flatnonzero((cells[k:] == c).all(axis=1))
            if len(hit) == 0:
                return vm  # not this plan's path: leave the mission's own clock
            k += int(hit[0])
            t_prev = k * step_s + shift_s
            tl[s] = t_prev
        elif tl[s] is not None and t_prev is not None:
            tl[s] = t_prev
    return replace(vm, timeline_s=tuple(tl))
