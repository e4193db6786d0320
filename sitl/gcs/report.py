"""The flight report: how the flown search compares with the plan (issue 6 part 6, issue 10 part 3).

Input is plain data: the plan, the scenario, every vehicle's
:class:`~sitl.mavlink.protocol.VehicleMission` and the flown
:class:`Track` (from :class:`sitl.gcs.monitor.FlightMonitor`, live or replayed
from a ``.tlog``). Output is a frozen :class:`FlightReport` with a JSON form.

What it measures, per vehicle and for the fleet:

- **search start** ``t0``: when the vehicle completed its start-cell
  waypoint (``search_seq[0]``), minus that item's ``timeline_s``; the
  fleet's plan clock starts at the median ``t0`` (a synchronised start
  makes them equal);
- **arrival** at the end cell: when the along-track progress reached the
  end waypoint (or MISSION_ITEM_REACHED of ``search_seq[1]`` came, if
  earlier; ``arrival_reached_s`` keeps the latter), its lateness against the
  plan clock, and the **spread** (max - min) of the arrival times between
  vehicles;
- **lateness versus time** (issue 10): search time minus the planned time
  of the along-track progress (:mod:`sitl.gcs.schedule`), sampled each second;
- **cross-track error**: distance to the leg being flown;
- **minimum separation** between vehicles, flown (continuous, and at the
  plan's step times) versus planned (cell centres at each step, and the
  straight-line motion between them);
- **fence incursions** (samples outside the inclusion fences or inside an
  exclusion fence of the uploaded geofence) and **no-fly incursions** (inside
  a tall building's footprint, scenario X^R);
- **payoff** (Eq. 8) recomputed with the planner's looks module
  (:func:`missionplan.objective.flown.payoff_of_cells`) from the cells actually flown
  over: on the plan's clock (the vehicle's cell at ``t0 + t * step_s`` for
  t = 0..T-1, the issue 10 measure), and along the flown path whenever it
  was flown (the cell where the vehicle's along-track progress passed each
  planned step t * step_s: off-track flying changes it, lateness does not;
  issue 6), both versus the planned payoff.

MISSION_ITEM_REACHED is a single slot (ArduPilot notes): an item counts as
done when a REACHED of its seq or any later seq arrives, or when
MISSION_CURRENT moves past it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from missionplan.core.fileio import atomic_write_json
from missionplan.world.geodesy import LocalFrame
from sitl.mavlink.protocol import CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
from missionplan.export.mission import VehicleMission
from missionplan.core.plan import Plan
from missionplan.core.scenario import Scenario

from sitl.gcs.schedule import SearchSchedule, local_xy

REPORT_FORMAT = "missionplan-flight-report"
REPORT_VERSION = 1
LATENESS_SAMPLE_S = 1.0
"""Lateness-versus-time series resolution (s of flight clock) stored in the report."""
SEPARATION_SAMPLE_S = 0.5
"""Time resolution of the flown minimum separation (s)."""
TRACK_SAMPLE_S = 2.0
"""Resolution of the flown track stored in the report JSON (s)."""
PROGRESS_TOL_S = 0.5
"""A planned step counts as flown when the progress came this close (s of plan; ~5 m, well inside its cell).

Telemetry is sampled: the last sample before a vehicle switches to its next item
lies a little short of the waypoint."""
MAX_GAP_S = 5.0
"""A track gap longer than this (flight clock) is not interpolated across (no looks there)."""


@dataclass(frozen=True)
class Track:
    """One vehicle's flown telemetry on the flight clock (s), plain arrays.

    ``t_s`` increasing; ``lat``/``lon`` degrees, ``alt_m`` relative to home;
    ``current_seq[i]`` the MISSION_CURRENT in force at sample i (-1 before
    the first); ``reached`` (k, 2) ``[t, seq]`` MISSION_ITEM_REACHED events;
    ``current`` (k, 2) ``[t, seq]`` MISSION_CURRENT changes; ``lost_at_s``
    when the vehicle's heartbeat was lost (None if never); ``statustext``
    ``(t, severity, text)`` tuples; ``epochs`` ``(t, VehicleMission)`` the
    missions uploaded in flight (replanning) and when they took over.
    """

    vehicle_id: int
    t_s: np.ndarray = field(repr=False)
    lat: np.ndarray = field(repr=False)
    lon: np.ndarray = field(repr=False)
    alt_m: np.ndarray = field(repr=False)
    current_seq: np.ndarray = field(repr=False)
    reached: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    current: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    lost_at_s: float | None = None
    statustext: tuple[tuple[float, int, str], ...] = ()
    epochs: tuple = ()

    def since(self, t_s: float) -> "Track":
        """The events from ``t_s`` on (a mission uploaded in flight numbers its items afresh)."""
        from dataclasses import replace

        return replace(self, reached=self.reached[self.reached[:, 0] >= t_s] if len(self.reached) else self.reached,
                       current=self.current[self.current[:, 0] >= t_s] if len(self.current) else self.current)

    def xy(self, frame: LocalFrame) -> np.ndarray:
        """Flown positions in local metres (n, 2)."""
        return local_xy(frame, self.lat, self.lon)

    def done_times(self, n_items: int) -> np.ndarray:
        """Completion time of every seq 0..n_items-1 (inf if never): single-slot REACHED semantics."""
        big = np.full(n_items + 1, np.inf)
        reached = np.full(n_items + 1, np.inf)
        if len(self.reached):
            seq = np.clip(self.reached[:, 1].astype(np.int64), 0, n_items)
            np.minimum.at(reached, seq, self.reached[:, 0])
        # a REACHED of seq s' >= s completes s: reverse cumulative minimum
        by_reached = np.minimum.accumulate(reached[::-1])[::-1]
        cur = big.copy()
        if len(self.current):
            seq = np.clip(self.current[:, 1].astype(np.int64), 0, n_items)
            np.minimum.at(cur, seq, self.current[:, 0])
        # MISSION_CURRENT at s' > s completes s
        after = np.minimum.accumulate(cur[::-1])[::-1]
        by_current = np.concatenate([after[1:], [np.inf]])
        return np.minimum(by_reached, by_current)[:n_items]


@dataclass(frozen=True)
class VehicleReport:
    """Per-vehicle results (see the module docstring for the definitions)."""

    vehicle_id: int
    completed: bool
    lost: bool
    search_start_s: float | None
    arrival_s: float | None
    planned_arrival_s: float | None
    arrival_lateness_s: float | None
    max_lateness_s: float | None
    final_lateness_s: float | None
    cross_track_median_m: float | None
    cross_track_p95_m: float | None
    cross_track_max_m: float | None
    fence_incursions: int
    fence_incursion_s: float
    nofly_incursions: int
    nofly_incursion_s: float
    payoff_flown_clock: float | None
    lateness_t_s: np.ndarray = field(repr=False)
    lateness_s: np.ndarray = field(repr=False)
    track_t_s: np.ndarray = field(repr=False)
    track_xy_m: np.ndarray = field(repr=False)
    planned_xy_m: np.ndarray = field(repr=False)
    flown_cells: np.ndarray = field(repr=False)
    statustext: tuple[str, ...] = ()
    upload: dict[str, Any] = field(default_factory=dict)
    nofly_planned_incursions: int = 0
    arrival_reached_s: float | None = None
    lateness_p95_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON form (arrays as lists, numbers rounded to what matters)."""
        return {
            "id": self.vehicle_id,
            "completed": self.completed,
            "lost": self.lost,
            "search_start_s": _r(self.search_start_s, 3),
            "arrival_s": _r(self.arrival_s, 3),
            "arrival_reached_s": _r(self.arrival_reached_s, 3),
            "planned_arrival_s": _r(self.planned_arrival_s, 3),
            "arrival_lateness_s": _r(self.arrival_lateness_s, 3),
            "max_lateness_s": _r(self.max_lateness_s, 3),
            "lateness_p95_s": _r(self.lateness_p95_s, 3),
            "final_lateness_s": _r(self.final_lateness_s, 3),
            "cross_track_m": {"median": _r(self.cross_track_median_m, 3), "p95": _r(self.cross_track_p95_m, 3),
                              "max": _r(self.cross_track_max_m, 3)},
            "fence_incursions": {"count": self.fence_incursions, "duration_s": _r(self.fence_incursion_s, 2)},
            "nofly_incursions": {"count": self.nofly_incursions, "duration_s": _r(self.nofly_incursion_s, 2),
                                 "planned_path": self.nofly_planned_incursions},
            "payoff_flown_clock": _r(self.payoff_flown_clock, 6),
            "upload": self.upload,
            "statustext": list(self.statustext),
            "lateness": {"t_s": _rl(self.lateness_t_s, 1), "late_s": _rl(self.lateness_s, 3)},
            "track": {"t_s": _rl(self.track_t_s, 2), "x_m": _rl(self.track_xy_m[:, 0], 2),
                      "y_m": _rl(self.track_xy_m[:, 1], 2)},
            "flown_cells_on_plan_clock": self.flown_cells.tolist(),
        }


@dataclass(frozen=True)
class FlightReport:
    """The whole flight judged against the plan (issue 6 part 6; issue 10 part 3)."""

    scenario: str
    method: str
    steps: int
    step_s: float
    timekeeping: str
    vehicles: tuple[VehicleReport, ...]
    search_start_s: float | None
    arrival_spread_s: float | None
    planned_payoff: float
    flown_payoff_clock: float | None
    flown_payoff_path: float | None
    min_separation_flown_m: float | None
    min_separation_flown_steps_m: float | None
    min_separation_planned_m: float | None
    min_separation_planned_path_m: float | None
    verified: bool
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def payoff_ratio_clock(self) -> float | None:
        """Payoff of the looks on the plan's clock over the planned payoff (issue 10 target >= 0.98)."""
        if self.flown_payoff_clock is None or self.planned_payoff <= 0:
            return None
        return self.flown_payoff_clock / self.planned_payoff

    @property
    def payoff_ratio_path(self) -> float | None:
        """Payoff of the cells flown over along the path (any time) over the planned payoff."""
        if self.flown_payoff_path is None or self.planned_payoff <= 0:
            return None
        return self.flown_payoff_path / self.planned_payoff

    @property
    def completed(self) -> bool:
        """Every vehicle reached its end cell."""
        return all(v.completed for v in self.vehicles)

    @property
    def max_lateness_s(self) -> float | None:
        """Largest |lateness| of any vehicle during the search."""
        vals = [v.max_lateness_s for v in self.vehicles if v.max_lateness_s is not None]
        return max(vals) if vals else None

    @property
    def lateness_p95_s(self) -> float | None:
        """Largest per-vehicle 95th percentile of |lateness| (robust to single stale samples)."""
        vals = [v.lateness_p95_s for v in self.vehicles if v.lateness_p95_s is not None]
        return max(vals) if vals else None

    def vehicle(self, vid: int) -> VehicleReport:
        """The report of vehicle ``vid``."""
        for v in self.vehicles:
            if v.vehicle_id == vid:
                return v
        raise KeyError(f"report has no vehicle {vid}")

    def summary(self) -> dict[str, Any]:
        """The headline numbers (what ``missionplan fly`` and ``demo`` print)."""
        return {
            "verified": self.verified,
            "completed": self.completed,
            "vehicles_lost": [v.vehicle_id for v in self.vehicles if v.lost],
            "planned_payoff": _r(self.planned_payoff, 6),
            "flown_payoff_clock": _r(self.flown_payoff_clock, 6),
            "flown_payoff_path": _r(self.flown_payoff_path, 6),
            "payoff_ratio_clock": _r(self.payoff_ratio_clock, 4),
            "payoff_ratio_path": _r(self.payoff_ratio_path, 4),
            "arrival_spread_s": _r(self.arrival_spread_s, 3),
            "max_lateness_s": _r(self.max_lateness_s, 3),
            "lateness_p95_s": _r(self.lateness_p95_s, 3),
            "min_separation_flown_m": _r(self.min_separation_flown_m, 2),
            "min_separation_planned_m": _r(self.min_separation_planned_m, 2),
            "fence_incursions": sum(v.fence_incursions for v in self.vehicles),
            "nofly_incursions": sum(v.nofly_incursions for v in self.vehicles),
            "nofly_incursions_planned_path": sum(v.nofly_planned_incursions for v in self.vehicles),
            **({"replans": [{"reason": e.get("reason"), "ok": e.get("ok"), "splice_step": e.get("splice_step"),
                             "payoff_without": _r(e.get("payoff_without"), 6),
                             "payoff_with_planned": _r(e.get("payoff_with"), 6)}
                            for e in self.extra["replan"]]} if self.extra.get("replan") else {}),
        }

    def to_dict(self) -> dict[str, Any]:
        """The report JSON document."""
        return {
            "format": REPORT_FORMAT,
            "version": REPORT_VERSION,
            "scenario": self.scenario,
            "method": self.method,
            "steps": self.steps,
            "step_s": self.step_s,
            "timekeeping": self.timekeeping,
            "summary": self.summary(),
            "search_start_s": _r(self.search_start_s, 3),
            "separation_m": {
                "flown": _r(self.min_separation_flown_m, 2),
                "flown_at_steps": _r(self.min_separation_flown_steps_m, 2),
                "planned_at_steps": _r(self.min_separation_planned_m, 2),
                "planned_path": _r(self.min_separation_planned_path_m, 2),
            },
            "vehicles": [v.to_dict() for v in self.vehicles],
            **({"extra": _jsonable(self.extra)} if self.extra else {}),
        }

    def save(self, path: str | Path) -> Path:
        """Write the report JSON atomically."""
        return atomic_write_json(path, self.to_dict())


# ------------------------------------------------------------------ helpers


def _r(v: float | None, nd: int) -> float | None:
    if v is None or not math.isfinite(v):
        return None
    return round(float(v), nd)


def _rl(a: np.ndarray, nd: int) -> list:
    a = np.round(np.asarray(a, dtype=float), nd)
    return [None if not math.isfinite(x) else float(x) for x in a]


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def _runs(mask: np.ndarray, t: np.ndarray) -> tuple[int, float]:
    """Number of True runs in ``mask`` and their total duration on clock ``t``."""
    if len(mask) == 0 or not mask.any():
        return 0, 0.0
    m = mask.astype(np.int8)
    starts = np.flatnonzero(np.diff(np.concatenate([[0], m])) == 1)
    dt = np.diff(t, append=t[-1])
    return int(len(starts)), float(dt[mask].sum())


def sample_track(track: Track, frame: LocalFrame, t_query: np.ndarray, max_gap_s: float = MAX_GAP_S) -> np.ndarray:
    """Flown local position at times ``t_query`` (n, 2); NaN outside the track, in long gaps or after loss."""
    t_query = np.asarray(t_query, dtype=float)
    out = np.full(t_query.shape + (2,), np.nan)
    if len(track.t_s) == 0:
        return out
    xy = track.xy(frame)
    out[..., 0] = np.interp(t_query, track.t_s, xy[:, 0])
    out[..., 1] = np.interp(t_query, track.t_s, xy[:, 1])
    k = np.clip(np.searchsorted(track.t_s, t_query), 1, max(len(track.t_s) - 1, 1))
    gap = (track.t_s[k] - track.t_s[k - 1]) if len(track.t_s) > 1 else np.zeros(t_query.shape)
    bad = (t_query < track.t_s[0]) | (t_query > track.t_s[-1]) | (gap > max_gap_s)
    if track.lost_at_s is not None:
        bad |= t_query > track.lost_at_s
    out[bad] = np.nan
    return out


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
    """Whether each position lies inside a tall building's footprint (X^R)."""
    bad = np.zeros(len(xy), dtype=bool)
    for b in scenario.buildings:
        if scenario.tall(b):
            bad |= b.contains(xy[:, 0], xy[:, 1])
    return bad


def _pairwise_min(pos: np.ndarray) -> float | None:
    """Minimum pairwise distance over time of positions (V, n, 2), ignoring NaN."""
    if pos.shape[0] < 2:
        return None
    i, j = np.triu_indices(pos.shape[0], 1)
    d = np.hypot(*(pos[i] - pos[j]).transpose(2, 0, 1))
    d = d[np.isfinite(d)]
    return float(d.min()) if d.size else None


def cells_of(scenario: Scenario, xy: np.ndarray) -> np.ndarray:
    """Grid cells of positions (n, 2) (spec: floor, clamped into the grid)."""
    a = scenario.area
    c = np.floor(xy / a.cell_size_m).astype(np.int64)
    return np.column_stack([np.clip(c[:, 0], 0, a.cells[0] - 1), np.clip(c[:, 1], 0, a.cells[1] - 1)])


def _progress_time(t: np.ndarray, tau: np.ndarray, mark: float, since: float, allow_extrapolation: bool,
                   max_extrapolation_s: float = 10.0) -> float | None:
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


def _at_progress(t: np.ndarray, xy: np.ndarray, tau: np.ndarray, marks: np.ndarray) -> np.ndarray:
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


# ------------------------------------------------------------------ the report


def build_report(plan: Plan, scenario: Scenario, missions: dict[int, VehicleMission], tracks: dict[int, Track],
                 *, timekeeping: str = "none", uploads: dict[int, dict] | None = None,
                 verified: bool = True, extra: dict[str, Any] | None = None,
                 replanned: Plan | None = None) -> FlightReport:
    """Judge a flight (issue 6 part 6, issue 10 part 3); see the module docstring for every measure.

    ``replanned``: the plan as re-planned in flight (drawn as the planned track); the
    planned payoff and separations stay those of ``plan``.
    """
    from missionplan.objective.flown import payoff_of_cells

    frame = LocalFrame(scenario.area.origin)
    step_s = scenario.step_s
    steps = plan.steps
    uploads = uploads or {}
    ids = [v.id for v in plan.vehicles if v.id in missions]

    # per-vehicle search start on the flight clock
    t0: dict[int, float] = {}
    done: dict[int, np.ndarray] = {}
    sched: dict[int, SearchSchedule] = {}
    for vid in ids:
        vm = missions[vid]
        sched[vid] = SearchSchedule.from_mission(vm, frame)
        tr = tracks.get(vid)
        if tr is None:
            continue
        done[vid] = tr.done_times(len(vm.mission))
        first = vm.search_seq[0]
        ts = done[vid][first]
        if math.isfinite(ts):
            t0[vid] = float(ts - (vm.timeline_s[first] or 0.0))
    fleet_t0 = float(np.median(list(t0.values()))) if t0 else None

    vreports = []
    clock_cells: list[np.ndarray] = []
    path_cells: list[np.ndarray] = []
    arrivals = []
    step_times = np.arange(steps) * step_s
    flown_at_steps = []
    for vid in ids:
        vm = missions[vid]
        sc = sched[vid]
        tr = tracks.get(vid)
        planned_xy = scenario.area.cell_centre_m((replanned or plan).vehicle(vid).cells)
        if tr is None or len(tr.t_s) == 0:
            vreports.append(_empty_vehicle(vid, planned_xy, uploads.get(vid, {})))
            flown_at_steps.append(np.full((steps, 2), np.nan))
            continue
        xy = tr.xy(frame)
        # missions uploaded in flight (replanning) take over at their epoch times
        epochs = [(-math.inf, vm)] + [(float(t), m) for t, m in tr.epochs]
        scheds = [sc] + [SearchSchedule.from_mission(m, frame) for _, m in epochs[1:]]
        vm_last = epochs[-1][1]
        done_last = done[vid] if len(epochs) == 1 else tr.since(epochs[-1][0]).done_times(len(vm_last.mission))
        last = vm_last.search_seq[1]
        t_reached = float(done_last[last]) if math.isfinite(done_last[last]) else None
        vt0 = t0.get(vid)
        # the plan's clock: the fleet's start (synchronised), else this vehicle's own
        clock0 = fleet_t0 if fleet_t0 is not None else vt0
        planned_arr = None if clock0 is None else clock0 + float(vm_last.timeline_s[last] or 0.0)
        tau, xte = np.full(len(xy), np.nan), np.full(len(xy), np.nan)
        bounds = [e[0] for e in epochs] + [math.inf]
        for i, sch_i in enumerate(scheds):
            sel = (tr.t_s >= bounds[i]) & (tr.t_s < bounds[i + 1])
            if sel.any():
                tau[sel], xte[sel] = sch_i.project(xy[sel], tr.current_seq[sel])
        # arrival at the end cell: when the progress reached the end waypoint (or its REACHED came first)
        t_prog = _progress_time(tr.t_s, tau, float(vm_last.timeline_s[last] or 0.0), bounds[-2],
                                allow_extrapolation=t_reached is not None)
        cands = [x for x in (t_reached, t_prog) if x is not None]
        t_arr = min(cands) if cands else None
        arr_late = None if (t_arr is None or planned_arr is None) else t_arr - planned_arr
        if t_arr is not None:
            arrivals.append(t_arr)
        # lateness and cross-track on the legs
        if clock0 is not None:
            late = (tr.t_s - clock0) - tau
            ok = np.isfinite(late)
            grid_t = np.arange(tr.t_s[0], tr.t_s[-1] + 1e-9, LATENESS_SAMPLE_S)
            lt = np.interp(grid_t, tr.t_s[ok], late[ok]) if ok.sum() >= 2 else np.array([])
            if ok.sum() >= 2:
                inside = (grid_t >= tr.t_s[ok][0]) & (grid_t <= tr.t_s[ok][-1])
                lat_t, lat_v = grid_t[inside] - clock0, lt[inside]
            else:
                lat_t, lat_v = np.array([]), np.array([])
            xte_ok = xte[np.isfinite(xte)]
        else:
            lat_t, lat_v, xte_ok = np.array([]), np.array([]), np.array([])
        # incursions during the whole flown track
        f_cnt, f_dur = _runs(fence_breaches(vm.fence, frame, xy), tr.t_s) if vm.fence else (0, 0.0)
        n_cnt, n_dur = _runs(nofly_breaches(scenario, xy), tr.t_s)
        # the planned path itself (straight legs between cell centres) may clip a footprint corner
        fine = np.linspace(0.0, len(planned_xy) - 1.0, 10 * len(planned_xy))
        pfine = np.column_stack([np.interp(fine, np.arange(len(planned_xy)), planned_xy[:, 0]),
                                 np.interp(fine, np.arange(len(planned_xy)), planned_xy[:, 1])])
        n_plan, _ = _runs(nofly_breaches(scenario, pfine), fine)
        # looks on the plan's clock
        pay_clock = None
        cells_clock = np.zeros((0, 2), dtype=np.int64)
        if clock0 is not None:
            pos = sample_track(tr, frame, clock0 + step_times)
            flown_at_steps.append(pos)
            good = np.all(np.isfinite(pos), axis=1)
            cells_clock = cells_of(scenario, pos[good])
            clock_cells.append(cells_clock)
            pay_clock = float(payoff_of_cells(scenario, [cells_clock]))
            # the cells flown over, whenever: where the along-track progress passed each planned step
            pos_path = _at_progress(tr.t_s, xy, tau, step_times)
            path_cells.append(cells_of(scenario, pos_path[np.all(np.isfinite(pos_path), axis=1)]))
        else:
            flown_at_steps.append(np.full((steps, 2), np.nan))
        keep = _decimate(tr.t_s, TRACK_SAMPLE_S)
        vreports.append(VehicleReport(
            vehicle_id=vid,
            completed=t_arr is not None,
            arrival_reached_s=t_reached,
            lost=tr.lost_at_s is not None and t_arr is None,
            search_start_s=vt0,
            arrival_s=t_arr,
            planned_arrival_s=planned_arr,
            arrival_lateness_s=arr_late,
            max_lateness_s=float(np.max(np.abs(lat_v))) if len(lat_v) else None,
            final_lateness_s=float(lat_v[-1]) if len(lat_v) else None,
            cross_track_median_m=float(np.median(xte_ok)) if len(xte_ok) else None,
            cross_track_p95_m=float(np.percentile(xte_ok, 95)) if len(xte_ok) else None,
            cross_track_max_m=float(np.max(xte_ok)) if len(xte_ok) else None,
            fence_incursions=f_cnt, fence_incursion_s=f_dur,
            nofly_incursions=n_cnt, nofly_incursion_s=n_dur,
            payoff_flown_clock=pay_clock,
            lateness_t_s=lat_t, lateness_s=lat_v,
            track_t_s=tr.t_s[keep], track_xy_m=xy[keep],
            planned_xy_m=planned_xy,
            flown_cells=cells_clock,
            statustext=tuple(f"{t:.1f} s [{sev}] {txt}" for t, sev, txt in tr.statustext),
            upload=dict(uploads.get(vid, {})),
            nofly_planned_incursions=n_plan,
            lateness_p95_s=float(np.percentile(np.abs(lat_v), 95)) if len(lat_v) else None,
        ))

    flown_clock = float(payoff_of_cells(scenario, clock_cells)) if clock_cells else None
    flown_cells = float(payoff_of_cells(scenario, path_cells)) if path_cells else None

    # separations
    planned = np.stack([scenario.area.cell_centre_m(plan.vehicle(vid).cells) for vid in ids])
    sep_plan = _pairwise_min(planned)
    sub = 8
    frac = np.arange(steps * sub - sub + 1) / sub
    planned_path = np.stack([np.column_stack([np.interp(frac, np.arange(steps), p[:, 0]),
                                              np.interp(frac, np.arange(steps), p[:, 1])]) for p in planned])
    sep_plan_path = _pairwise_min(planned_path)
    sep_steps = _pairwise_min(np.stack(flown_at_steps)) if flown_at_steps else None
    sep_flown = None
    if fleet_t0 is not None and len(ids) > 1:
        t_hi = max(arrivals) if arrivals else fleet_t0 + steps * step_s
        grid_t = np.arange(fleet_t0, t_hi + 1e-9, SEPARATION_SAMPLE_S)
        pos = []
        for vid in ids:
            tr = tracks.get(vid)
            if tr is None or len(tr.t_s) == 0:
                continue
            p = sample_track(tr, frame, grid_t)
            vt0 = t0.get(vid, fleet_t0)
            vr = next(v for v in vreports if v.vehicle_id == vid)
            t_end = vr.arrival_s if vr.arrival_s is not None else np.inf
            p[(grid_t < vt0) | (grid_t > t_end)] = np.nan  # only while searching
            pos.append(p)
        if len(pos) > 1:
            sep_flown = _pairwise_min(np.stack(pos))

    spread = (max(arrivals) - min(arrivals)) if len(arrivals) == len(ids) and arrivals else None
    return FlightReport(
        scenario=plan.scenario or scenario.name,
        method=plan.method,
        steps=steps,
        step_s=step_s,
        timekeeping=timekeeping,
        vehicles=tuple(vreports),
        search_start_s=fleet_t0,
        arrival_spread_s=spread,
        planned_payoff=float(plan.payoff),
        flown_payoff_clock=flown_clock,
        flown_payoff_path=flown_cells,
        min_separation_flown_m=sep_flown,
        min_separation_flown_steps_m=sep_steps,
        min_separation_planned_m=sep_plan,
        min_separation_planned_path_m=sep_plan_path,
        verified=bool(verified),
        extra=dict(extra or {}),
    )


def _decimate(t: np.ndarray, dt: float) -> np.ndarray:
    """Indices keeping about one sample per ``dt`` (always the first and last)."""
    if len(t) == 0:
        return np.zeros(0, dtype=np.int64)
    bins = np.floor((t - t[0]) / dt).astype(np.int64)
    keep = np.flatnonzero(np.diff(np.concatenate([[-1], bins])) != 0)
    if keep[-1] != len(t) - 1:
        keep = np.append(keep, len(t) - 1)
    return keep


def _empty_vehicle(vid: int, planned_xy: np.ndarray, upload: dict) -> VehicleReport:
    e = np.zeros(0)
    return VehicleReport(vid, False, True, None, None, None, None, None, None, None, None, None, 0, 0.0, 0, 0.0,
                         None, e, e, e, np.zeros((0, 2)), planned_xy, np.zeros((0, 2), dtype=np.int64),
                         (), dict(upload))
