"""The flight report: how the flown search compares with the plan (issue 6 part 6, issue 10 part 3).

Input is plain data: the plan, the scenario, every vehicle's
:class:`~sitl.mavlink.protocol.VehicleMission` and the flown
:class:`Track` (from :class:`sitl.gcs.monitor.FlightMonitor`, live or replayed
from a ``.tlog``). Output is a frozen :class:`FlightReport` with a JSON form.
:func:`build_report` composes the measures, each a function of plain arrays in
:mod:`sitl.gcs.report_measures`.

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
from missionplan.core.plan import Plan
from missionplan.core.scenario import Scenario
from missionplan.export.mission import VehicleMission
from missionplan.world.geodesy import LocalFrame
from missionplan.world.grid import Grid

from sitl.gcs import report_measures as measure
from sitl.gcs.schedule import SearchSchedule, local_xy

REPORT_FORMAT = "missionplan-flight-report"
REPORT_VERSION = 1
TRACK_SAMPLE_S = 2.0
"""Resolution of the flown track stored in the report JSON (s)."""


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
    track_alt_m: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    path_cells: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2), dtype=np.int64))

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


# ------------------------------------------------------------------ JSON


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


# ------------------------------------------------------------------ the report


@dataclass(frozen=True)
class _Judging:
    """What every vehicle is judged against: the scenario, its frame and grid, the plan's step times."""

    scenario: Scenario
    frame: LocalFrame
    grid: Grid
    step_times: np.ndarray
    fleet_t0: float | None


@dataclass(frozen=True)
class _Flown:
    """One vehicle's report and what the fleet's measures take from it.

    ``at_steps``: flown positions on the plan's clock (NaN where not flown); ``clock_cells`` /
    ``path_cells``: the cells looked from on the plan's clock / along the path (None when the
    plan's clock is unknown or nothing was flown).
    """

    report: VehicleReport
    at_steps: np.ndarray
    clock_cells: np.ndarray | None = None
    path_cells: np.ndarray | None = None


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
    uploads = uploads or {}
    ids = [v.id for v in plan.vehicles if v.id in missions]
    schedules = {vid: SearchSchedule.from_mission(missions[vid], frame) for vid in ids}
    done = {vid: tracks[vid].done_times(len(missions[vid].mission)) for vid in ids if tracks.get(vid) is not None}
    starts = {vid: t for vid, d in done.items() if (t := measure.search_start(missions[vid], d)) is not None}
    judging = _Judging(scenario, frame, Grid.from_scenario(scenario), np.arange(plan.steps) * scenario.step_s,
                       float(np.median(list(starts.values()))) if starts else None)
    shown = replanned or plan
    flown = []
    for vid in ids:
        planned_xy = scenario.area.cell_centre_m(shown.vehicle(vid).cells)
        track = tracks.get(vid)
        if track is None or len(track.t_s) == 0:
            flown.append(_Flown(_unflown_vehicle(vid, planned_xy, uploads.get(vid, {})),
                                np.full((plan.steps, 2), np.nan)))
        else:
            flown.append(_judge_vehicle(judging, missions[vid], schedules[vid], track, done[vid], starts.get(vid),
                                        planned_xy, uploads.get(vid, {})))
    reports = tuple(f.report for f in flown)
    clock_cells = [f.clock_cells for f in flown if f.clock_cells is not None]
    path_cells = [f.path_cells for f in flown if f.path_cells is not None]
    arrivals = [r.arrival_s for r in reports if r.arrival_s is not None]
    planned = np.stack([scenario.area.cell_centre_m(plan.vehicle(vid).cells) for vid in ids])
    sep_plan, sep_plan_path = measure.planned_separations(planned)
    return FlightReport(
        scenario=plan.scenario or scenario.name,
        method=plan.method,
        steps=plan.steps,
        step_s=scenario.step_s,
        timekeeping=timekeeping,
        vehicles=reports,
        search_start_s=judging.fleet_t0,
        arrival_spread_s=measure.arrival_spread(arrivals, len(ids)),
        planned_payoff=float(plan.payoff),
        flown_payoff_clock=float(payoff_of_cells(judging.grid, clock_cells)) if clock_cells else None,
        flown_payoff_path=float(payoff_of_cells(judging.grid, path_cells)) if path_cells else None,
        min_separation_flown_m=_flown_separation(judging, ids, tracks, reports, starts, arrivals),
        min_separation_flown_steps_m=measure.pairwise_min(np.stack([f.at_steps for f in flown])) if flown else None,
        min_separation_planned_m=sep_plan,
        min_separation_planned_path_m=sep_plan_path,
        verified=bool(verified),
        extra=dict(extra or {}),
    )


def _judge_vehicle(judging: _Judging, vm: VehicleMission, schedule: SearchSchedule, track: Track, done: np.ndarray,
                   start_s: float | None, planned_xy: np.ndarray, upload: dict) -> _Flown:
    """Every per-vehicle measure of one flown track (module docstring)."""
    from missionplan.objective.flown import payoff_of_cells

    scenario, frame = judging.scenario, judging.frame
    xy = track.xy(frame)
    # missions uploaded in flight (replanning) take over at their epoch times
    takeover = [-math.inf] + [float(t) for t, _ in track.epochs]
    schedules = [schedule] + [SearchSchedule.from_mission(m, frame) for _, m in track.epochs]
    vm_last = track.epochs[-1][1] if track.epochs else vm
    done_last = track.since(takeover[-1]).done_times(len(vm_last.mission)) if track.epochs else done
    end_seq = vm_last.search_seq[1]
    end_plan_s = float(vm_last.timeline_s[end_seq] or 0.0)
    t_reached = float(done_last[end_seq]) if math.isfinite(done_last[end_seq]) else None
    # the plan's clock: the fleet's start (synchronised), else this vehicle's own
    clock0 = judging.fleet_t0 if judging.fleet_t0 is not None else start_s
    planned_arrival = None if clock0 is None else clock0 + end_plan_s
    tau, xte = measure.project_on_schedules(track.t_s, xy, track.current_seq, schedules, takeover)
    t_arrival = measure.arrival(track.t_s, tau, end_plan_s, takeover[-1], t_reached)
    if clock0 is not None:
        late_t, late = measure.lateness_series(track.t_s, tau, clock0)
        xte_ok = xte[np.isfinite(xte)]
        at_steps = measure.sample_positions(track.t_s, xy, clock0 + judging.step_times, track.lost_at_s)
        clock_cells = measure.finite_cells(scenario, at_steps)
        path_cells = measure.cells_along_path(scenario, track.t_s, xy, tau, judging.step_times)
        payoff_clock = float(payoff_of_cells(judging.grid, [clock_cells]))
    else:
        late_t, late, xte_ok = np.array([]), np.array([]), np.array([])
        at_steps, clock_cells, path_cells = np.full((len(judging.step_times), 2), np.nan), None, None
        payoff_clock = None
    fence_count, fence_s = measure.fence_incursions(vm.fence, frame, track.t_s, xy)
    nofly_count, nofly_s = measure.nofly_incursions(scenario, track.t_s, xy)
    keep = measure.decimate(track.t_s, TRACK_SAMPLE_S)
    report = VehicleReport(
        vehicle_id=vm.vehicle_id,
        completed=t_arrival is not None,
        lost=track.lost_at_s is not None and t_arrival is None,
        search_start_s=start_s,
        arrival_s=t_arrival,
        arrival_reached_s=t_reached,
        planned_arrival_s=planned_arrival,
        arrival_lateness_s=None if t_arrival is None or planned_arrival is None else t_arrival - planned_arrival,
        max_lateness_s=float(np.max(np.abs(late))) if len(late) else None,
        lateness_p95_s=float(np.percentile(np.abs(late), 95)) if len(late) else None,
        final_lateness_s=float(late[-1]) if len(late) else None,
        cross_track_median_m=float(np.median(xte_ok)) if len(xte_ok) else None,
        cross_track_p95_m=float(np.percentile(xte_ok, 95)) if len(xte_ok) else None,
        cross_track_max_m=float(np.max(xte_ok)) if len(xte_ok) else None,
        fence_incursions=fence_count,
        fence_incursion_s=fence_s,
        nofly_incursions=nofly_count,
        nofly_incursion_s=nofly_s,
        nofly_planned_incursions=measure.planned_nofly_incursions(scenario, planned_xy),
        payoff_flown_clock=payoff_clock,
        lateness_t_s=late_t,
        lateness_s=late,
        track_t_s=track.t_s[keep],
        track_xy_m=xy[keep],
        track_alt_m=np.asarray(track.alt_m, dtype=float)[keep],
        path_cells=path_cells if path_cells is not None else np.zeros((0, 2), dtype=np.int64),
        planned_xy_m=planned_xy,
        flown_cells=clock_cells if clock_cells is not None else np.zeros((0, 2), dtype=np.int64),
        statustext=tuple(f"{t:.1f} s [{sev}] {txt}" for t, sev, txt in track.statustext),
        upload=dict(upload),
    )
    return _Flown(report, at_steps, clock_cells, path_cells)


def _unflown_vehicle(vid: int, planned_xy: np.ndarray, upload: dict) -> VehicleReport:
    """The report of a vehicle with no telemetry at all: lost, nothing measured."""
    empty = np.zeros(0)
    return VehicleReport(
        vehicle_id=vid, completed=False, lost=True, search_start_s=None, arrival_s=None, planned_arrival_s=None,
        arrival_lateness_s=None, max_lateness_s=None, final_lateness_s=None, cross_track_median_m=None,
        cross_track_p95_m=None, cross_track_max_m=None, fence_incursions=0, fence_incursion_s=0.0,
        nofly_incursions=0, nofly_incursion_s=0.0, payoff_flown_clock=None, lateness_t_s=empty, lateness_s=empty,
        track_t_s=empty, track_xy_m=np.zeros((0, 2)), planned_xy_m=planned_xy,
        flown_cells=np.zeros((0, 2), dtype=np.int64), upload=dict(upload))


def _flown_separation(judging: _Judging, ids: list[int], tracks: dict[int, Track], reports: tuple[VehicleReport, ...],
                      starts: dict[int, float], arrivals: list[float]) -> float | None:
    """Flown minimum separation while the vehicles search (from the fleet's start to the last arrival)."""
    t0 = judging.fleet_t0
    if t0 is None or len(ids) < 2:
        return None
    t_end = max(arrivals) if arrivals else t0 + len(judging.step_times) * judging.scenario.step_s
    t = measure.separation_times(t0, t_end)
    positions = []
    for vid, report in zip(ids, reports):
        track = tracks.get(vid)
        if track is None or len(track.t_s) == 0:
            continue
        end = report.arrival_s if report.arrival_s is not None else np.inf
        positions.append(measure.searching_positions(track.t_s, track.xy(judging.frame), track.lost_at_s, t,
                                                     starts.get(vid, t0), end))
    return measure.pairwise_min(np.stack(positions)) if len(positions) > 1 else None
