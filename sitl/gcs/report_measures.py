"""The flight report's measures, each a function of plain arrays (issue 6 part 6, issue 10 part 3).

:func:`sitl.gcs.report.build_report` composes them; what each measures is defined in
:mod:`sitl.gcs.report`'s docstring. Positions are local metres (x east, y north) of the
scenario's frame, times seconds of the flight clock unless a name says "plan".
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from missionplan.core.scenario import Scenario
from missionplan.export.mission import VehicleMission
from missionplan.world.geodesy import LocalFrame
from sitl.mavlink.protocol import (CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_FENCE_CIRCLE_INCLUSION,
                                   CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)

from sitl.gcs.schedule import SearchSchedule, local_xy

LATENESS_SAMPLE_S = 1.0
"""Lateness-versus-time series resolution (s of flight clock) stored in the report."""
SEPARATION_SAMPLE_S = 0.5
"""Time resolution of the flown minimum separation (s)."""
SEPARATION_SUBSTEPS = 8
"""Points per plan step on the straight planned motion between cell centres (planned path separation)."""
PLANNED_PATH_POINTS_PER_CELL = 10
"""Points per planned cell on the straight legs checked against the no-fly footprints."""
PROGRESS_TOL_S = 0.5
"""A planned step counts as flown when the progress came this close (s of plan; ~5 m, well inside its cell).

Telemetry is sampled: the last sample before a vehicle switches to its next item
lies a little short of the waypoint."""
MAX_GAP_S = 5.0
"""A track gap longer than this (flight clock) is not interpolated across (no looks there)."""
MAX_EXTRAPOLATION_S = 10.0
"""An arrival is extrapolated at the planned pace at most this far (s of plan) past the last sample."""


# ------------------------------------------------------------------ sampling


def incursions(mask: np.ndarray, t: np.ndarray) -> tuple[int, float]:
    """Number of True runs in ``mask`` and their total duration on clock ``t``."""
    if len(mask) == 0 or not mask.any():
        return 0, 0.0
    m = mask.astype(np.int8)
    starts = np.flatnonzero(np.diff(np.concatenate([[0], m])) == 1)
    dt = np.diff(t, append=t[-1])
    return int(len(starts)), float(dt[mask].sum())


def sample_positions(t_s: np.ndarray, xy: np.ndarray, t_query: np.ndarray, lost_at_s: float | None = None,
                     max_gap_s: float = MAX_GAP_S) -> np.ndarray:
    """Flown position at times ``t_query`` (n, 2); NaN outside the track, in long gaps or after loss."""
    t_query = np.asarray(t_query, dtype=float)
    out = np.full(t_query.shape + (2,), np.nan)
    if len(t_s) == 0:
        return out
    out[..., 0] = np.interp(t_query, t_s, xy[:, 0])
    out[..., 1] = np.interp(t_query, t_s, xy[:, 1])
    k = np.clip(np.searchsorted(t_s, t_query), 1, max(len(t_s) - 1, 1))
    gap = (t_s[k] - t_s[k - 1]) if len(t_s) > 1 else np.zeros(t_query.shape)
    bad = (t_query < t_s[0]) | (t_query > t_s[-1]) | (gap > max_gap_s)
    if lost_at_s is not None:
        bad |= t_query > lost_at_s
    out[bad] = np.nan
    return out


def decimate(t: np.ndarray, dt: float) -> np.ndarray:
    """Indices keeping about one sample per ``dt`` (always the first and last)."""
    if len(t) == 0:
        return np.zeros(0, dtype=np.int64)
    bins = np.floor((t - t[0]) / dt).astype(np.int64)
    keep = np.flatnonzero(np.diff(np.concatenate([[-1], bins])) != 0)
    if keep[-1] != len(t) - 1:
        keep = np.append(keep, len(t) - 1)
    return keep


def cells_of(scenario: Scenario, xy: np.ndarray) -> np.ndarray:
    """Grid cells of positions (n, 2) (spec: floor, clamped into the grid)."""
    a = scenario.area
    c = np.floor(xy / a.cell_size_m).astype(np.int64)
    return np.column_stack([np.clip(c[:, 0], 0, a.cells[0] - 1), np.clip(c[:, 1], 0, a.cells[1] - 1)])


# ------------------------------------------------------------------ fences and no-fly zones


def fence_zones(fence: tuple, frame: LocalFrame) -> tuple[list, list]:
    """Inclusion and exclusion zones of fence items as ``('poly', (n,2))`` / ``('circle', centre, r)`` in metres.

    Polygon vertices come in runs of ``param1`` items (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_*).
    """
    inc, exc = [], []
    i = 0
    items = list(fence)
    while i < len(items):
        it = items[i]
        if it.command in (CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            n = max(int(round(it.param1)), 1)
            run = items[i:i + n]
            poly = local_xy(frame, np.array([v.lat for v in run]), np.array([v.lon for v in run]))
            (inc if it.command == CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION else exc).append(("poly", poly))
            i += n
            continue
        if it.command in (CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            c = local_xy(frame, np.array(it.lat), np.array(it.lon))
            (inc if it.command == CMD_NAV_FENCE_CIRCLE_INCLUSION else exc).append(("circle", c, float(it.param1)))
        i += 1
    return inc, exc


def _inside(zone: tuple, xy: np.ndarray) -> np.ndarray:
    if zone[0] == "circle":
        return np.hypot(*(xy - zone[1]).T) <= zone[2]
    from matplotlib.path import Path as MplPath

    return MplPath(zone[1]).contains_points(xy)


def fence_breaches(fence: tuple, frame: LocalFrame, xy: np.ndarray) -> np.ndarray:
    """Whether each position breaks the geofence: outside every inclusion zone (if any) or inside an exclusion."""
    inc, exc = fence_zones(fence, frame)
    bad = np.zeros(len(xy), dtype=bool)
    if inc:
        ok = np.zeros(len(xy), dtype=bool)
        for z in inc:
            ok |= _inside(z, xy)
        bad |= ~ok
    for z in exc:
        bad |= _inside(z, xy)
    return bad


def nofly_breaches(scenario: Scenario, xy: np.ndarray) -> np.ndarray:
    """Whether each position lies inside a tall building's footprint (X^R) or a blocking ``[[nofly]]`` zone."""
    return scenario.blocked_at(xy[:, 0], xy[:, 1]).reshape(len(xy))


def fence_incursions(fence: tuple, frame: LocalFrame, t_s: np.ndarray, xy: np.ndarray) -> tuple[int, float]:
    """(count, duration) of the flown positions breaking the uploaded geofence (none without a fence)."""
    return incursions(fence_breaches(fence, frame, xy), t_s) if fence else (0, 0.0)


def nofly_incursions(scenario: Scenario, t_s: np.ndarray, xy: np.ndarray) -> tuple[int, float]:
    """(count, duration) of the flown positions inside a tall building's footprint."""
    return incursions(nofly_breaches(scenario, xy), t_s)


def planned_nofly_incursions(scenario: Scenario, planned_xy: np.ndarray) -> int:
    """How often the planned path itself (straight legs between cell centres) clips a tall footprint."""
    fine = np.linspace(0.0, len(planned_xy) - 1.0, PLANNED_PATH_POINTS_PER_CELL * len(planned_xy))
    at = np.arange(len(planned_xy))
    points = np.column_stack([np.interp(fine, at, planned_xy[:, 0]), np.interp(fine, at, planned_xy[:, 1])])
    return incursions(nofly_breaches(scenario, points), fine)[0]


# ------------------------------------------------------------------ the plan's clock


def search_start(vm: VehicleMission, done_s: np.ndarray) -> float | None:
    """Flight-clock search start ``t0``: the start-cell item done (``done_s[search_seq[0]]``) minus its timeline."""
    first = vm.search_seq[0]
    if not math.isfinite(done_s[first]):
        return None
    return float(done_s[first] - (vm.timeline_s[first] or 0.0))


def project_on_schedules(t_s: np.ndarray, xy: np.ndarray, current_seq: np.ndarray,
                         schedules: Sequence[SearchSchedule], takeover_s: Sequence[float]) -> tuple[np.ndarray, ...]:
    """(tau, cross-track) of every sample on the schedule in force at its time (NaN off the search legs).

    ``schedules[i]`` is flown from ``takeover_s[i]`` (the first -inf) until the next one takes over.
    """
    tau, xte = np.full(len(xy), np.nan), np.full(len(xy), np.nan)
    bounds = list(takeover_s) + [math.inf]
    for i, schedule in enumerate(schedules):
        sel = (t_s >= bounds[i]) & (t_s < bounds[i + 1])
        if sel.any():
            tau[sel], xte[sel] = schedule.project(xy[sel], current_seq[sel])
    return tau, xte


def progress_time(t: np.ndarray, tau: np.ndarray, mark: float, since: float, allow_extrapolation: bool,
                  max_extrapolation_s: float = MAX_EXTRAPOLATION_S) -> float | None:
    """Flight-clock time at which the along-track progress first reached planned time ``mark``.

    Interpolated between samples; when the samples stop short of it (the vehicle
    switched to its next item between two position reports) and the item is known
    done, extrapolated at the planned pace from the last sample (at most
    ``max_extrapolation_s`` of plan).
    """
    ok = np.isfinite(tau) & (t >= since)
    if not ok.any():
        return None
    tt, pp = t[ok], np.maximum.accumulate(tau[ok])
    k = int(np.searchsorted(pp, mark - 1e-6, side="left"))
    if k < len(pp):
        if k == 0 or pp[k] <= pp[k - 1]:
            return float(tt[k])
        f = (mark - pp[k - 1]) / (pp[k] - pp[k - 1])
        return float(tt[k - 1] + np.clip(f, 0.0, 1.0) * (tt[k] - tt[k - 1]))
    if allow_extrapolation and mark - pp[-1] <= max_extrapolation_s:
        return float(tt[-1] + (mark - pp[-1]))
    return None


def arrival(t_s: np.ndarray, tau: np.ndarray, end_plan_s: float, since_s: float,
            reached_s: float | None) -> float | None:
    """Arrival at the end cell: when the progress reached its planned time ``end_plan_s``, or its REACHED, if earlier."""
    t_progress = progress_time(t_s, tau, end_plan_s, since_s, allow_extrapolation=reached_s is not None)
    candidates = [x for x in (reached_s, t_progress) if x is not None]
    return min(candidates) if candidates else None


def lateness_series(t_s: np.ndarray, tau: np.ndarray, clock0: float) -> tuple[np.ndarray, np.ndarray]:
    """(search time, lateness) each :data:`LATENESS_SAMPLE_S` over the samples on the search legs."""
    late = (t_s - clock0) - tau
    ok = np.isfinite(late)
    if ok.sum() < 2:
        return np.array([]), np.array([])
    grid_t = np.arange(t_s[0], t_s[-1] + 1e-9, LATENESS_SAMPLE_S)
    values = np.interp(grid_t, t_s[ok], late[ok])
    inside = (grid_t >= t_s[ok][0]) & (grid_t <= t_s[ok][-1])
    return grid_t[inside] - clock0, values[inside]


def at_progress(t: np.ndarray, xy: np.ndarray, tau: np.ndarray, marks: np.ndarray) -> np.ndarray:
    """Flown positions where the along-track progress ``tau`` (planned time) first reached each of ``marks``.

    NaN for marks never reached. The progress is made monotone (running maximum) so a
    vehicle that drifts back on a leg is not counted twice.
    """
    ok = np.isfinite(tau)
    out = np.full((len(marks), 2), np.nan)
    if ok.sum() < 1:
        return out
    pp, xx = np.maximum.accumulate(tau[ok]), xy[ok]
    marks = np.asarray(marks, dtype=float) - PROGRESS_TOL_S
    k = np.searchsorted(pp, marks, side="left")
    hit = k < len(pp)
    kk = np.clip(k, 0, len(pp) - 1)
    prev = np.clip(kk - 1, 0, None)
    span = pp[kk] - pp[prev]
    f = np.where(span > 0, (marks - pp[prev]) / np.where(span > 0, span, 1.0), 1.0)
    f = np.clip(np.where(kk == 0, 1.0, f), 0.0, 1.0)
    pos = xx[prev] + f[:, None] * (xx[kk] - xx[prev])
    out[hit] = pos[hit]
    return out


def cells_along_path(scenario: Scenario, t_s: np.ndarray, xy: np.ndarray, tau: np.ndarray,
                     step_times: np.ndarray) -> np.ndarray:
    """The cells flown over, whenever: where the along-track progress passed each planned step time."""
    pos = at_progress(t_s, xy, tau, step_times)
    return cells_of(scenario, pos[np.all(np.isfinite(pos), axis=1)])


def finite_cells(scenario: Scenario, positions: np.ndarray) -> np.ndarray:
    """Grid cells of the positions that are known (rows with NaN left out)."""
    return cells_of(scenario, positions[np.all(np.isfinite(positions), axis=1)])


# ------------------------------------------------------------------ the fleet


def pairwise_min(pos: np.ndarray) -> float | None:
    """Minimum pairwise distance over time of positions (V, n, 2), ignoring NaN."""
    if pos.shape[0] < 2:
        return None
    i, j = np.triu_indices(pos.shape[0], 1)
    d = np.hypot(*(pos[i] - pos[j]).transpose(2, 0, 1))
    d = d[np.isfinite(d)]
    return float(d.min()) if d.size else None


def planned_separations(planned: np.ndarray) -> tuple[float | None, float | None]:
    """Planned minimum separation of cell centres (V, T, 2): at the step times, and along the straight motion
    between them (:data:`SEPARATION_SUBSTEPS` points per step)."""
    steps = planned.shape[1]
    sub = SEPARATION_SUBSTEPS
    frac = np.arange(steps * sub - sub + 1) / sub
    path = np.stack([np.column_stack([np.interp(frac, np.arange(steps), p[:, 0]),
                                      np.interp(frac, np.arange(steps), p[:, 1])]) for p in planned])
    return pairwise_min(planned), pairwise_min(path)


def separation_times(t_from: float, t_to: float) -> np.ndarray:
    """The flight-clock times the flown separation is sampled at."""
    return np.arange(t_from, t_to + 1e-9, SEPARATION_SAMPLE_S)


def searching_positions(t_s: np.ndarray, xy: np.ndarray, lost_at_s: float | None, t_query: np.ndarray,
                        start_s: float, end_s: float) -> np.ndarray:
    """Flown positions at ``t_query``, NaN outside the vehicle's search (``start_s`` .. ``end_s``)."""
    p = sample_positions(t_s, xy, t_query, lost_at_s)
    p[(t_query < start_s) | (t_query > end_s)] = np.nan
    return p


def arrival_spread(arrivals: Sequence[float], n_vehicles: int) -> float | None:
    """Max - min of the arrival times, when every vehicle arrived."""
    if not arrivals or len(arrivals) != n_vehicles:
        return None
    return max(arrivals) - min(arrivals)
