"""Plan -> per-vehicle MAVLink missions, fences and rally points (issue 4, Build 2-4; issue 10).

Every vehicle's mission (seq = index; ArduPilot expects home at seq 0)::

    0   NAV_WAYPOINT     planned home (MAV_FRAME_GLOBAL, AMSL)
    1   NAV_TAKEOFF      to the search altitude H
    2   DO_CHANGE_SPEED  transit speed
        -- synchronised start, one of --
    3   NAV_LOITER_TIME  at the start cell, holding until the common search start (default), or
    3   NAV_WAYPOINT     start cell, then
    4   NAV_DELAY        until the UTC time of day ``start_at`` (ArduPilot: param1 -1, params 2-4 h, m, s)
        -- search: search_seq = (the hold item above, the end-cell waypoint) --
        DO_CHANGE_SPEED  wherever the leg speed changes (after the waypoint that starts the leg)
        NAV_WAYPOINT     at every turn cell (collinear runs merged) and at the end cell
        -- finish --
        NAV_LAND | NAV_LOITER_UNLIM | NAV_RETURN_TO_LAUNCH

Altitude: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT at H when every home lies at the
origin's elevation, otherwise MAV_FRAME_GLOBAL_INT at ``origin.alt_amsl_m + H``
so all vehicles fly the same H above the origin. Waypoints sit on cell centres
(spec: Scenario, "Coordinates"). The timeline is seconds after the search
start (negative before it; None where not predicted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from missionplan.core.errors import InputError
from missionplan.core.plan import Plan, VehiclePath
from missionplan.core.scenario import Scenario
from missionplan.export import fence as fence_mod
from missionplan.export import timing as tm
from missionplan.world.geodesy import LocalFrame
from missionplan.world.separation import MIN_SEPARATION_CELLS
from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_DELAY, CMD_NAV_LAND, CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_UNLIM, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_MISSION, MissionItem
from missionplan.export.mission import VehicleMission
from missionplan.export.fence_fit import fit_fence
from missionplan.export.options import (DEFAULT_MAX_ITEMS, FINISHES, VEHICLE_MODELS, VEHICLE_TYPES, MissionOptions,
                                        VehicleModel, landing_s, parse_start_at, pre_search_s, recommended_nav_params)

__all__ = ["DEFAULT_MAX_ITEMS", "FINISHES", "VEHICLE_MODELS", "VEHICLE_TYPES", "MissionBuildError", "MissionBuilder",
           "MissionOptions", "VehicleModel", "build_missions", "parse_start_at"]

LAND_AT_END_CELL_M = 1.0
"""A landing point this close to the end cell's centre is the end cell (no transit leg to it)."""
SPEED_CHANGE_TOLERANCE_M_S = 0.005
"""Leg speeds closer than this share one DO_CHANGE_SPEED."""
FENCE_ALT_MARGIN_M = 30.0
"""Altitude fence (FENCE_ALT_MAX) this far above the search altitude."""
FENCE_TYPE_ALT_MAX_POLYGON = 5.0
"""FENCE_TYPE bits: 1 maximum altitude + 4 polygons/circles (no FENCE_RADIUS circle around home)."""
HOME_ELEVATION_TOLERANCE_M = 0.01
"""Homes within this of the origin's elevation count as sharing it (relative altitudes)."""


class MissionBuildError(InputError):
    """A plan that cannot become a mission under the options (names the plan file and field)."""


@dataclass(frozen=True)
class _Vehicle:
    """Per-vehicle intermediate results of the builder."""

    index: int
    vid: int
    legs: tm.Legs
    speeds: np.ndarray
    times: np.ndarray
    home: tuple[int, int, float]
    home_m: np.ndarray
    pre_s: float
    late_s: float
    land_m: np.ndarray | None = None


class _Timeline:
    """Mission items in order with their timeline: seconds after the search start, None where not predicted.

    ``search_start_mission_s``: the search start on the mission clock (s after MISSION_START), None when the
    search starts at a UTC time (``start_at``): the items before it then have no predicted time.
    """

    def __init__(self, search_start_mission_s: float | None):
        self.search_start_mission_s = search_start_mission_s
        self.items: list[MissionItem] = []
        self.times: list[float | None] = []

    def add(self, item: MissionItem, t: float | None) -> int:
        """Append ``item`` done at search time ``t``; returns its seq."""
        self.items.append(item)
        self.times.append(None if t is None else float(t))
        return len(self.items) - 1

    def add_mission_time(self, item: MissionItem, t_mission_s: float) -> int:
        """Append ``item`` done at mission time ``t_mission_s`` (before the search)."""
        start = self.search_start_mission_s
        return self.add(item, None if start is None else t_mission_s - start)


class MissionBuilder:
    """Build every vehicle's mission, fence and rally points from a plan (module doc).

    ``MissionBuilder(options).build(plan, scenario, plan_path=None)`` sets
    ``missions_`` (list of :class:`VehicleMission`), ``zones_`` (fence zones,
    local metres), ``warnings_`` (list of str), ``frame_`` (the
    :class:`LocalFrame`), ``search_start_utc_``, ``arrival_spread_s_``
    (spread of the predicted arrivals at the end cells, mission clock) and
    ``min_separation_m_`` (closest predicted approach of two vehicles during
    the search, :func:`timing.min_separation`).
    """

    def __init__(self, options: MissionOptions | None = None):
        self.options = options or MissionOptions()

    # -------------------------------------------------------------- checks
    def _fail(self, field: str | None, msg: str) -> MissionBuildError:
        return MissionBuildError(self._plan_path, field, msg)

    def _check(self, plan: Plan, scenario: Scenario) -> dict[int, int]:
        if not plan.flyable:
            raise self._fail("flyable", f"the plan is not flyable (method {plan.method!r}: its ideal paths jump "
                                        "between cells); export needs a plan whose cells are lattice moves")
        spec_of = {v.id: i for i, v in enumerate(scenario.vehicles)}
        lx, ly = scenario.area.cells
        for i, v in enumerate(plan.vehicles):
            if v.id not in spec_of:
                raise self._fail(f"vehicles[{i}].id", f"vehicle {v.id} is not in scenario {scenario.name!r} "
                                                      f"(ids {sorted(spec_of)})")
            c = v.cells
            out = np.flatnonzero((c[:, 0] < 0) | (c[:, 0] >= lx) | (c[:, 1] < 0) | (c[:, 1] >= ly))
            if out.size:
                k = int(out[0])
                raise self._fail(f"vehicles[{i}].cells[{k}]", f"{c[k].tolist()} lies outside the {lx}x{ly} grid")
            if len(c) < 2:
                raise self._fail(f"vehicles[{i}].cells", "a path needs at least 2 cells")
        if plan.scenario and plan.scenario != scenario.name:
            self.warnings_.append(f"plan was made for scenario {plan.scenario!r}, exporting with {scenario.name!r}")
        return spec_of

    # -------------------------------------------------------------- build
    def build(self, plan: Plan, scenario: Scenario, plan_path: str | Path | None = None) -> "MissionBuilder":
        """Build the missions; raises :class:`MissionBuildError` when the plan cannot be flown as asked."""
        self._plan_path = None if plan_path is None else str(plan_path)
        self.warnings_: list[str] = []
        opt = self.options
        spec_of = self._check(plan, scenario)
        frame = LocalFrame(scenario.area.origin)
        origin = scenario.area.origin
        transit_v = min(opt.transit_speed_m_s or scenario.flight.speed_m_s, opt.max_speed)
        start_at = parse_start_at(opt.start_at)
        homes = self._homes(plan, scenario, spec_of, frame)
        relative = all(abs(a - origin.alt_amsl_m) <= HOME_ELEVATION_TOLERANCE_M for _, a in homes.values())
        alt_frame = FRAME_GLOBAL_RELATIVE_ALT_INT if relative else FRAME_GLOBAL_INT
        alt = scenario.flight.altitude_m if relative else origin.alt_amsl_m + scenario.flight.altitude_m
        vehicles = [self._vehicle(i, vp, plan.steps, scenario, frame, homes[vp.id], transit_v)
                    for i, vp in enumerate(plan.vehicles)]
        zones, fence_items = self._fence(plan, scenario, frame, vehicles)
        self._check_homes(vehicles, zones[0])
        t0 = max(v.pre_s for v in vehicles) + opt.sync_margin_s
        missions = [self._mission(v, scenario, frame, alt_frame, alt, transit_v, t0, start_at, fence_items)
                    for v in vehicles]
        self.min_separation_m_ = self._check_separation(vehicles, scenario)
        unsafe = [w for w in self.warnings_ if w.startswith("UNSAFE")]
        if opt.strict and unsafe:
            raise self._fail(None, f"--strict: {unsafe[0]}" + (f" (and {len(unsafe) - 1} more)" if len(unsafe) > 1
                                                                else ""))
        self.frame_ = frame
        self.zones_ = zones
        self.missions_ = missions
        self.altitude_frame_ = "relative" if relative else "amsl"
        self.search_start_utc_ = opt.start_at
        arrivals = [vm.meta["arrival_mission_s"] for vm in missions]
        self.arrival_spread_s_ = float(max(arrivals) - min(arrivals)) if start_at is None else 0.0
        if self.arrival_spread_s_ > scenario.step_s:
            raise self._fail(None, f"predicted arrivals spread {self.arrival_spread_s_:.2f} s, more than one "
                                   f"control period ({scenario.step_s:g} s)")
        return self

    def _homes(self, plan: Plan, scenario: Scenario, spec_of: dict[int, int],
               frame: LocalFrame) -> dict[int, tuple[np.ndarray, float]]:
        """{vehicle id: (home in local metres, home altitude AMSL)}: the given homes, else each start at the origin."""
        homes = {}
        for vp in plan.vehicles:
            spec = scenario.vehicles[spec_of[vp.id]]
            if self.options.homes and vp.id in self.options.homes:
                lat, lon, alt = self.options.homes[vp.id]
                hx, hy = frame.to_local(lat, lon)
                homes[vp.id] = (np.array([float(hx), float(hy)]), float(alt))
            elif spec.launch is not None:
                hx, hy = frame.to_local(*spec.launch)
                homes[vp.id] = (np.array([float(hx), float(hy)]), float(scenario.area.origin.alt_amsl_m))
            else:
                homes[vp.id] = (np.asarray(spec.start_m, dtype=float), float(scenario.area.origin.alt_amsl_m))
        return homes

    def _vehicle(self, i: int, vp: VehiclePath, steps: int, scenario: Scenario, frame: LocalFrame,
                 home: tuple[np.ndarray, float], transit_v: float) -> _Vehicle:
        """One vehicle's legs, leg speeds (corner-compensated), waypoint times and time before the search."""
        opt, model = self.options, self.options.model
        vmax = opt.max_speed
        try:
            legs = tm.merge_legs(vp.cells, scenario.area.cell_size_m)
        except ValueError as exc:
            raise self._fail(f"vehicles[{i}].cells", str(exc)) from None
        speeds = tm.leg_speeds(legs, opt.timing, steps, scenario.step_s)
        times = tm.waypoint_times(legs, speeds)
        self._check_speeds(i, vp.id, legs, speeds, vmax, model, scenario)
        cm = opt.corner_model
        speeds = tm.compensate_corners(legs, speeds, cm, transit_v, model.min_speed_m_s, vmax, opt.timing)
        late = 0.0
        if cm != tm.NO_CORNER_LOSS:
            late = float(tm.flown_times(legs, speeds, cm, transit_v)[-1] - times[-1])
            if late > 0.5:
                self.warnings_.append(f"vehicle {vp.id}: corner compensation within {vmax:g} m/s leaves "
                                      f"{late:.1f} s of predicted lateness at the end cell")
        home_m, home_alt = home
        start_m = scenario.area.cell_centre_m(legs.cells[0])
        dist = float(np.hypot(*(start_m - home_m)))
        pre = pre_search_s(model, scenario.flight.altitude_m, dist, transit_v)
        hlat, hlon = frame.to_int(home_m[0], home_m[1])
        spec = next(s for s in scenario.vehicles if s.id == vp.id)
        land = None
        if spec.land is not None:
            land = np.array([float(c) for c in frame.to_local(*spec.land)])
            if float(np.hypot(*(land - scenario.area.cell_centre_m(legs.cells[-1])))) < LAND_AT_END_CELL_M:
                land = None
        return _Vehicle(i, vp.id, legs, speeds, times, (int(hlat), int(hlon), home_alt), home_m, pre, late, land)

    def _check_homes(self, vehicles: list[_Vehicle], inclusion: fence_mod.FenceZone) -> None:
        """Warn about homes outside the inclusion fence, shared launch points and a plane landing with no approach."""
        opt = self.options
        fence = inclusion.geometry()
        for v in vehicles:
            if not fence.covers(shapely.Point(v.home_m)):
                self.warnings_.append(f"vehicle {v.vid}: home lies outside the inclusion fence (area + "
                                      f"{inclusion.margin_m:g} m): the fence would be breached at take-off")
        shared: dict[tuple[int, int], list[int]] = {}
        for v in vehicles:
            shared.setdefault(v.home[:2], []).append(v.vid)
        for ids in (ids for ids in shared.values() if len(ids) > 1):
            self.warnings_.append(f"vehicles {', '.join(map(str, ids))} share one launch point: take them off one "
                                  "after another (each holds at its start cell until the common search start)")
        if opt.vehicle_type == "plane" and opt.finish == "land":
            self.warnings_.append("plane: --finish land descends onto the end cell from the search altitude with no "
                                  "approach leg; prefer --finish rtl or loiter and land from the ground station")

    def _fence(self, plan: Plan, scenario: Scenario, frame: LocalFrame,
               vehicles: list[_Vehicle]) -> tuple[Any, tuple[MissionItem, ...]]:
        """The fence zones around every path flown (home included) and their fence items."""
        paths = [np.vstack([v.home_m, scenario.area.cell_centre_m(plan.vehicles[v.index].cells)]
                           + ([v.land_m] if v.land_m is not None else [])) for v in vehicles]

        def describe(j: int, k: int) -> str:
            v = vehicles[j]
            c = plan.vehicles[v.index].cells
            if k == 0:
                return f"vehicle {v.vid} on its transit from home to the start cell"
            if k >= len(c):
                return f"vehicle {v.vid} on its transit from the end cell to its landing point"
            return f"vehicle {v.vid} between steps {k} and {k + 1} ({c[k - 1].tolist()} -> {c[k].tolist()})"

        zones, warnings = fence_mod.fence_zones(scenario, paths, self.options.fence_margin_m,
                                                self.options.building_margin_m, describe, frame)
        keepout = shapely.union_all([shapely.LineString(p).buffer(fence_mod.CLEARANCE_SLACK_M) for p in paths
                                     if len(p) > 1])
        zones, fitted = fit_fence(zones, self.options.fence_storage, keepout)
        self.warnings_.extend(warnings + fitted)
        return zones, fence_mod.fence_items(zones, frame)

    def _check_separation(self, vehicles: list[_Vehicle], scenario: Scenario) -> float:
        """The closest predicted approach of two vehicles on the missions' timeline; UNSAFE below the planners'."""
        cell = scenario.area.cell_size_m
        sep, sep_t, (a, b) = tm.min_separation([scenario.area.cell_centre_m(v.legs.cells) for v in vehicles],
                                               [v.times for v in vehicles])
        if len(vehicles) > 1 and sep < MIN_SEPARATION_CELLS * cell:
            k = int(sep_t // scenario.step_s)
            self.warnings_.append(f"UNSAFE: vehicles {vehicles[a].vid} and {vehicles[b].vid} come within {sep:.1f} m "
                                  f"of each other {sep_t:.1f} s into the search (less than {MIN_SEPARATION_CELLS:g} "
                                  f"cell; near steps {k + 1}-{k + 2}, e.g. crossing diagonals) on the mission's "
                                  "timeline")
        return sep

    def _check_speeds(self, i: int, vid: int, legs: tm.Legs, speeds: np.ndarray, vmax: float, model: VehicleModel,
                      scenario: Scenario) -> None:
        top = float(speeds.max()) if speeds.size else 0.0
        low = float(speeds.min()) if speeds.size else 0.0
        if self.options.timing == "per-step" and top > vmax + 1e-9:
            arrival = tm.arrival_speed(legs, self._steps_of(legs), scenario.step_s)
            ok_cruise = scenario.flight.speed_m_s * vmax / top
            raise self._fail(f"vehicles[{i}]",
                             f"vehicle {vid}: per-step timing needs {top:.2f} m/s on diagonal legs, over --max-speed "
                             f"{vmax:g} m/s; set flight.speed_m_s <= {math.floor(ok_cruise * 100) / 100:g} m/s, "
                             f"or raise --max-speed to {math.ceil(top * 100) / 100:g}, or use --timing arrival "
                             f"(needs {arrival:.2f} m/s)")
        if self.options.timing == "arrival" and top > vmax + 1e-9:
            raise self._fail(f"vehicles[{i}]", f"vehicle {vid}: arrival timing needs {top:.2f} m/s, over --max-speed "
                                               f"{vmax:g} m/s; raise --max-speed to {math.ceil(top * 100) / 100:g} "
                                               "or lower flight.speed_m_s")
        if low < model.min_speed_m_s - 1e-9:
            raise self._fail(f"vehicles[{i}]", f"vehicle {vid}: a leg needs {low:.2f} m/s, below the {model.name}'s "
                                               f"minimum {model.min_speed_m_s:g} m/s")

    def _predicted(self, v: _Vehicle, scenario: Scenario, transit_v: float) -> dict[str, Any]:
        """Predicted lateness on the plan's clock under the vehicle type's corner model (issue 10), and the
        largest gap between the mission's own timeline and the plan's clock (0 for per-step timing)."""
        model = self.options.model.corner_model
        plan_t = v.legs.index * scenario.step_s
        flown = tm.flown_times(v.legs, v.speeds, model, transit_v)
        return {"lateness_model": model.name,
                "predicted_lateness_end_s": round(float(flown[-1] - plan_t[-1]), 3),
                "predicted_lateness_max_s": round(float(np.max(np.abs(flown - plan_t))), 3),
                "plan_clock_error_max_s": round(float(np.max(np.abs(v.times - plan_t))), 3)}

    @staticmethod
    def _steps_of(legs: tm.Legs) -> int:
        return int(legs.index[-1]) + 1

    def _mission(self, v: _Vehicle, scenario: Scenario, frame: LocalFrame, alt_frame: int, alt: float,
                 transit_v: float, t0: float, start_at: tuple[int, int, int] | None,
                 fence_items: tuple[MissionItem, ...]) -> VehicleMission:
        """One vehicle's mission (module docstring), checked against the turn limit and ``max_items``."""
        opt = self.options
        H = scenario.flight.altitude_m
        wp_m = scenario.area.cell_centre_m(v.legs.cells)
        lat, lon = frame.to_int(wp_m[:, 0], wp_m[:, 1])
        hold = 0.0 if start_at else float(max(round(t0 - v.pre_s), 0))
        search_start = v.pre_s + hold  # mission clock (s after MISSION_START), loiter mode
        items = _Timeline(None if start_at else search_start)
        first = self._start_items(items, v, H, alt_frame, alt, transit_v, hold, (int(lat[0]), int(lon[0])), start_at)
        last, changes = self._search_items(items, v, alt_frame, alt, lat, lon, transit_v)
        self._finish_item(items, v, H, alt_frame, alt, (int(lat[-1]), int(lon[-1])), wp_m[-1], transit_v,
                          frame)
        load = self._check_turns(v)
        meta = self._meta(v, scenario, transit_v, hold, search_start, start_at, changes, load)
        rally = fence_mod.rally_items(wp_m[-1:], frame, H + scenario.area.origin.alt_amsl_m - v.home[2])
        vm = VehicleMission(vehicle_id=v.vid, mission=tuple(items.items), fence=fence_items, rally=rally,
                            vehicle_type=opt.vehicle_type, cruise_speed_m_s=float(transit_v),
                            timeline_s=tuple(items.times), search_seq=(first, last), meta=meta)
        if len(vm.mission) > opt.max_items:
            raise self._fail(f"vehicles[{v.index}]",
                             f"vehicle {v.vid}: the mission needs {len(vm.mission)} items (home included), over "
                             f"the autopilot's limit --max-items {opt.max_items}; its path has "
                             f"{v.legs.count} legs (turns) and {changes} speed changes"
                             + ("; --timing arrival needs no speed changes" if opt.timing == "per-step" else ""))
        return vm

    def _speed_item(self, speed_m_s: float) -> MissionItem:
        return MissionItem(CMD_DO_CHANGE_SPEED, FRAME_MISSION, param1=float(self.options.model.speed_type),
                           param2=round(float(speed_m_s), 3), param3=-1.0)

    def _start_items(self, items: _Timeline, v: _Vehicle, H: float, alt_frame: int, alt: float, transit_v: float,
                     hold: float, start_xy: tuple[int, int], start_at: tuple[int, int, int] | None) -> int:
        """Home, take-off, transit speed and the synchronised start; returns the seq of the start item."""
        model = self.options.model
        hlat, hlon, halt = v.home
        t_takeoff = H / model.climb_rate_m_s
        items.add(MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL, x=hlat, y=hlon, z=halt), None)
        items.add_mission_time(MissionItem(CMD_NAV_TAKEOFF, alt_frame, param1=model.takeoff_pitch_deg, x=hlat, y=hlon,
                                           z=alt), t_takeoff)
        items.add_mission_time(self._speed_item(transit_v), t_takeoff)
        sx, sy = start_xy
        if start_at is None:
            return items.add(MissionItem(CMD_NAV_LOITER_TIME, alt_frame, param1=hold, x=sx, y=sy, z=alt), 0.0)
        items.add(MissionItem(CMD_NAV_WAYPOINT, alt_frame, x=sx, y=sy, z=alt), None)
        h, m, s = start_at
        return items.add(MissionItem(CMD_NAV_DELAY, FRAME_MISSION, param1=-1.0, param2=float(h), param3=float(m),
                                     param4=float(s)), 0.0)

    def _search_items(self, items: _Timeline, v: _Vehicle, alt_frame: int, alt: float, lat: np.ndarray,
                      lon: np.ndarray, transit_v: float) -> tuple[int, int]:
        """One waypoint per leg, a speed change where the leg speed changes; returns (end-cell seq, speed changes)."""
        current = transit_v
        changes = 0
        last = -1
        for k in range(v.legs.count):  # one item (or two) per leg: the mission is a list of items
            s = float(v.speeds[k])
            if abs(s - current) > SPEED_CHANGE_TOLERANCE_M_S:
                items.add(self._speed_item(s), float(v.times[k]))
                current = s
                changes += 1
            last = items.add(MissionItem(CMD_NAV_WAYPOINT, alt_frame, x=int(lat[k + 1]), y=int(lon[k + 1]), z=alt),
                             float(v.times[k + 1]))
        return last, changes

    def _finish_item(self, items: _Timeline, v: _Vehicle, H: float, alt_frame: int, alt: float,
                     end_xy: tuple[int, int], end_m: np.ndarray, transit_v: float, frame: LocalFrame) -> None:
        """Land on (or at the vehicle's landing point), loiter over or return from the end cell (``--finish``)."""
        opt, model = self.options, self.options.model
        arrival = float(v.times[-1])
        ex, ey = end_xy
        if opt.finish == "land" and v.land_m is not None:  # the vehicle's landing point (a road, the launch site)
            lx, ly = (int(c) for c in frame.to_int(v.land_m[0], v.land_m[1]))
            leg = float(np.hypot(*(v.land_m - end_m)))
            over = arrival + tm.transit_time_s(leg, transit_v, model.accel_m_s2)
            items.add(MissionItem(CMD_NAV_WAYPOINT, alt_frame, x=lx, y=ly, z=alt), over)
            items.add(MissionItem(CMD_NAV_LAND, alt_frame, x=lx, y=ly, z=0.0),
                      arrival + landing_s(model, H, leg, transit_v))
        elif opt.finish == "land":
            items.add(MissionItem(CMD_NAV_LAND, alt_frame, x=ex, y=ey, z=0.0), arrival + H / model.descent_rate_m_s)
        elif opt.finish == "loiter":
            items.add(MissionItem(CMD_NAV_LOITER_UNLIM, alt_frame, x=ex, y=ey, z=alt), None)
        else:
            back = float(np.hypot(*(end_m - v.home_m)))
            items.add(MissionItem(CMD_NAV_RETURN_TO_LAUNCH, FRAME_MISSION),
                      arrival + tm.transit_time_s(back, transit_v, model.accel_m_s2) + H / model.descent_rate_m_s)

    def _check_turns(self, v: _Vehicle) -> tm.TurnLoad:
        """The turns' load; MissionBuildError when a 45-deg turn needs more lean or bank than the vehicle has."""
        model = self.options.model
        load = tm.turn_load(v.legs, v.speeds)
        limit = tm.GRAVITY_M_S2 * math.tan(math.radians(model.max_tilt_deg))
        if load.max_lateral_accel_m_s2 > limit:
            raise self._fail(f"vehicles[{v.index}]",
                             f"vehicle {v.vid}: a 45-deg turn needs {load.max_lateral_accel_m_s2:.2f} m/s^2 lateral "
                             f"acceleration (radius {load.min_radius_m:.1f} m), more than the {model.name}'s "
                             f"{limit:.2f} m/s^2 ({model.max_tilt_deg:g} deg); lower the speed")
        return load

    def _meta(self, v: _Vehicle, scenario: Scenario, transit_v: float, hold: float, search_start: float,
              start_at: tuple[int, int, int] | None, changes: int, load: tm.TurnLoad) -> dict[str, Any]:
        """The mission's ``meta``: timing, speeds, turns, predictions, recommended parameters."""
        opt, model = self.options, self.options.model
        H = scenario.flight.altitude_m
        arrival = float(v.times[-1])
        top = float(v.speeds.max()) if v.speeds.size else transit_v
        return {
            "timing": opt.timing, "finish": opt.finish, "step_s": scenario.step_s,
            "hold_s": hold, "pre_search_s": None if start_at else round(v.pre_s, 3),
            "search_start_mission_s": None if start_at else round(search_start, 3),
            "search_start_utc": opt.start_at,
            "arrival_s": arrival, "arrival_mission_s": None if start_at else round(search_start + arrival, 3),
            "legs": v.legs.count, "speed_changes": changes,
            "leg_speed_min_m_s": round(float(v.speeds.min()), 3), "leg_speed_max_m_s": round(top, 3),
            "path_length_m": round(float(v.legs.length_m.sum()), 1),
            "max_lateral_accel_m_s2": round(load.max_lateral_accel_m_s2, 3),
            "max_bank_deg": round(load.max_bank_deg, 2), "min_turn_radius_m": round(load.min_radius_m, 2),
            "max_speed_m_s": opt.max_speed, "vehicle_mav_type": model.mav_type,
            "corner_model": opt.corner_model.name, "compensated_lateness_end_s": round(v.late_s, 3),
            **self._predicted(v, scenario, transit_v),
            "nav_params": recommended_nav_params(opt, transit_v, max(top, transit_v), load.min_radius_m),
            "fence_params": {"FENCE_TYPE": FENCE_TYPE_ALT_MAX_POLYGON,
                             "FENCE_ALT_MAX": round(H + scenario.area.origin.alt_amsl_m - v.home[2]
                                                    + FENCE_ALT_MARGIN_M, 1)},
        }


def build_missions(plan: Plan, scenario: Scenario, options: MissionOptions | None = None,
                   plan_path: str | Path | None = None) -> list[VehicleMission]:
    """Every vehicle's :class:`VehicleMission` for ``plan`` (issue 4; see :class:`MissionBuilder`)."""
    return MissionBuilder(options).build(plan, scenario, plan_path).missions_
