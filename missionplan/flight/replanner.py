"""In-flight replanning on vehicle loss or new obstacles (issue 8 parts 1-2; paper Sect. 3.5).

:class:`InFlightReplanner` hooks into a flight (``FlyOptions(replan=True)``):
when the monitor reports a vehicle lost (heartbeat timeout), or
:meth:`InFlightReplanner.add_obstacles` is called with new no-fly buildings,
it re-plans the rest of the search for the vehicles still flying and
uploads the new missions in flight; the vehicles carry on in AUTO, no landing.

1. The plan clock now (the fleet's search time) gives the current step; the
   splice step ``k`` lies :data:`REPLAN_BUDGET_S` host seconds ahead (planning
   and upload time, converted with the observed simulator speed) so the
   vehicles have not yet passed it when the new missions arrive.
2. :func:`missionplan.flight.remaining.replan_remaining` (plain data in, a Plan out; the
   planner side) plans steps k..T-1 from the vehicles' plan cells at k with
   the target posterior of the looks so far, with each method of
   ``methods``; the best payoff on the original map wins, and nothing is
   changed when it does not beat carrying on with the old paths.
3. Each vehicle's new path (old cells from the next step to k, then the new
   cells) becomes a mission with the exporter's
   :func:`missionplan.export.build.build_missions`, its timeline shifted onto
   the flight's search clock; it is uploaded and verified (mission items only;
   fence and rally stay), the vehicle's current item is set to the first
   waypoint ahead of it (MAV_CMD_DO_SET_MISSION_CURRENT) and the monitor and
   time keeper switch to the new mission.

``events_`` records every re-planning (the flight report's ``extra.replan``):
trigger, steps, methods tried, payoff with and without (Eq. 8 on the original
map), upload results, host seconds taken.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import replace
from typing import Callable

import numpy as np
from pymavlink.dialects.v20.ardupilotmega import MAV_CMD_DO_SET_MISSION_CURRENT

from sitl.mavlink.protocol import MISSION_TYPE_MISSION
from missionplan.export.mission import VehicleMission
from missionplan.core.plan import Plan, VehiclePath
from missionplan.core.scenario import Building, Scenario, VehicleSpec

REPLAN_BUDGET_S = 3.0
"""Host seconds allowed for planning and uploading: the splice step lies this far ahead (vehicle clock x speed)."""
REPLAN_MIN_STEPS = 3
"""Never splice fewer plan steps ahead than this."""
REPLAN_METHODS = ("gmm-rhc", "rhc")
"""Methods tried in turn (while the budget lasts); the best payoff wins."""


class InFlightReplanner:
    """Re-plan and re-upload in flight (module docstring). Attach with :meth:`on_lost` as a monitor callback.

    Parameters: ``plan``, ``scenario``, ``monitor`` (:class:`sitl.gcs.monitor.FlightMonitor`), ``links``
    (vehicle id -> VehicleLink), ``mission_options`` (the exporter's
    MissionOptions the original missions were made with), ``keeper`` (time keeper
    to reset per vehicle), ``methods``, ``budget_s``, ``say`` (progress lines).
    """

    def __init__(self, plan: Plan, scenario: Scenario, monitor, links: dict, *, mission_options=None,
                 keeper=None, methods: tuple[str, ...] = REPLAN_METHODS, budget_s: float = REPLAN_BUDGET_S,
                 say: Callable[[str], None] | None = None):
        self.plan = plan
        self.scenario = scenario
        self.monitor = monitor
        self.links = dict(links)
        self.mission_options = mission_options
        self.keeper = keeper
        self.methods = tuple(methods)
        self.budget_s = float(budget_s)
        self.say = say or (lambda text: None)
        self.lost: dict[int, int] = {}
        self.buildings: tuple[Building, ...] = ()
        self.events_: list[dict] = []
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []

    # -- triggers
    def on_lost(self, vehicle_id: int) -> None:
        """Monitor callback: vehicle lost; re-plan the others in a worker thread."""
        self._spawn(f"vehicle {vehicle_id} lost", lost_id=vehicle_id)

    def add_obstacles(self, buildings: tuple[Building, ...]) -> None:
        """New no-fly buildings (Sect. 3.5): re-plan every vehicle's remaining path around them."""
        self._spawn(f"{len(buildings)} new obstacle(s)", buildings=tuple(buildings))

    def join(self, timeout: float = 30.0) -> None:
        """Wait for running re-plans."""
        for t in list(self._threads):
            t.join(timeout)

    def _spawn(self, reason: str, lost_id: int | None = None, buildings: tuple = ()) -> None:
        t = threading.Thread(target=self._run, args=(reason, lost_id, buildings), name="replan", daemon=True)
        self._threads.append(t)
        t.start()

    # -- the work
    def _step_now(self) -> tuple[float, float, float] | None:
        """(search time now, vehicle-clock rate, fleet search start) from the monitor."""
        mon = self.monitor
        t0 = mon.fleet_search_start()
        if t0 is None:
            return None
        now = time.time()
        boots = [mon.fleet_time(v, now) for v in mon.missions if v not in self.lost]
        boots = [b for b in boots if b is not None]
        rates = [mon.states[v].rate() for v in mon.missions if v not in self.lost]
        if not boots:
            return None
        return float(np.median(boots)) - t0, float(np.median(rates)) if rates else 1.0, t0

    def _run(self, reason: str, lost_id: int | None, buildings: tuple) -> None:
        with self._lock:  # one re-plan at a time
            ev: dict = {"reason": reason, "ok": False}
            self.events_.append(ev)
            try:
                self._replan(ev, lost_id, buildings)
            except Exception as exc:  # never take the flight down: report it
                ev["error"] = f"{type(exc).__name__}: {exc}"
                self.say(f"re-planning failed: {ev['error']}")

    def _replan(self, ev: dict, lost_id: int | None, buildings: tuple) -> None:
        from missionplan.flight.remaining import replan_remaining

        h0 = time.monotonic()
        now = self._step_now()
        if now is None:
            ev["error"] = "search not started"
            return
        t_search, rate, t0 = now
        step_s = self.scenario.step_s
        T = self.plan.steps
        if lost_id is not None:
            lost_at = self.monitor.states[lost_id].lost_at_boot_s
            looked = T if lost_at is None else int(np.clip(math.floor((lost_at - t0) / step_s) + 1, 0, T))
            self.lost[lost_id] = looked
            ev["lost"] = {"vehicle": lost_id, "looks_before_loss": looked}
        self.buildings = self.buildings + tuple(buildings)
        k_now = int(math.floor(t_search / step_s))
        ahead = max(REPLAN_MIN_STEPS, int(math.ceil(self.budget_s * rate / step_s)))
        k = k_now + ahead
        ev.update(step_now=k_now, splice_step=k, speed=round(rate, 2))
        if k >= T - 2:
            ev["error"] = f"too late to re-plan (splice step {k} of {T})"
            self.say(f"re-planning skipped: {ev['error']}")
            return
        best = None
        tried = []
        for m in self.methods:
            if tried and time.monotonic() - h0 > self.budget_s / 2:
                break
            try:
                r = replan_remaining(self.scenario, self.plan, k, lost=self.lost, new_buildings=self.buildings,
                                     method=m)
            except Exception as exc:
                tried.append({"method": m, "error": str(exc)})
                continue
            tried.append({"method": m, "payoff_with": round(r.payoff_with, 6)})
            if best is None or r.payoff_with > best.payoff_with:
                best = r
        ev["methods"] = tried
        if best is None:
            ev["error"] = "no method could re-plan"
            return
        ev.update(payoff_with=best.payoff_with, payoff_without=best.payoff_without,
                  plan_s=round(time.monotonic() - h0, 3))
        if best.payoff_with <= best.payoff_without and not buildings:
            ev["kept"] = "the old paths collect more; carrying on"
            self.say(f"re-planning at step {k}: payoff {best.payoff_with:.4f} does not beat "
                     f"{best.payoff_without:.4f}; carrying on")
            ev["ok"] = True
            return
        k_start = min(k_now + 1, k)
        missions = self._missions(best, k_start)
        self.say(f"re-planned steps {k}..{T - 1} for vehicles {sorted(missions)} "
                 f"(payoff {best.payoff_without:.4f} -> {best.payoff_with:.4f}); uploading")
        ev["uploads"] = self._upload(missions, k_start)
        self.plan = best.spliced(self.plan)
        ev["ok"] = all(u.get("ok") for u in ev["uploads"].values())
        ev["host_s"] = round(time.monotonic() - h0, 3)

    def _missions(self, result, k_start: int) -> dict[int, VehicleMission]:
        """New missions: the old cells from ``k_start`` to the splice step, then the re-planned ones."""
        from missionplan.export.build import MissionOptions, build_missions

        k = result.step
        T = self.plan.steps
        cs = self.scenario.area.cell_size_m
        step_s = self.scenario.step_s
        specs = {s.id: s for s in self.scenario.vehicles}
        vps, vspecs = [], []
        for v in result.plan.vehicles:
            old = self.plan.vehicle(v.id)
            cells = np.vstack([old.cells[k_start:k], v.cells])
            heads = np.concatenate([old.headings_deg[k_start:k], v.headings_deg])
            vps.append(VehiclePath(v.id, cells, heads))
            c = cells[0]
            spec = specs.get(v.id)
            vspecs.append(VehicleSpec(v.id, (float((c[0] + 0.5) * cs), float((c[1] + 0.5) * cs)),
                                      None if spec is None else spec.end_m, float(heads[0])))
        sub = Plan(self.plan.scenario, self.plan.method + "+replan", T - k_start, tuple(vps), result.payoff_with,
                   result.payoff_with, 1.0, 0.0)
        scen = replace(self.scenario, vehicles=tuple(vspecs), flight=replace(self.scenario.flight, steps=T - k_start),
                       buildings=tuple(self.scenario.buildings) + tuple(self.buildings))
        opts = self.mission_options or MissionOptions()
        homes = {vid: (vm.home.lat, vm.home.lon, vm.home.z) for vid, vm in self.monitor.missions.items()}
        opts = replace(opts, homes={v.id: homes[v.id] for v in vps if v.id in homes} or None)
        from sitl.gcs.schedule import plan_clock

        shift = k_start * step_s
        out = {}
        for vm in build_missions(sub, scen, opts):
            # the new mission's search runs on the flight's clock: its first cell is plan step k_start
            tl = tuple(None if t is None else float(t) + shift for t in vm.timeline_s)
            vm = replace(vm, timeline_s=tl, meta={**vm.meta, "replanned_from_step": k_start})
            out[vm.vehicle_id] = plan_clock(vm, sub.vehicle(vm.vehicle_id).cells, step_s, cs, self.monitor.frame,
                                            shift)
        return out

    def _upload(self, missions: dict[int, VehicleMission], k_start: int) -> dict:
        from sitl.gcs.command_client import CommandClient, CommandFailed
        from sitl.gcs.transfer import MissionClient, TransferError

        results: dict[int, dict] = {}

        def one(vid: int, vm: VehicleMission) -> None:
            v = self.links[vid]
            h = time.monotonic()
            try:
                MissionClient(v, retries=2, vehicle_type=vm.vehicle_type).upload(vm.mission, MISSION_TYPE_MISSION, True)
            except TransferError as exc:
                results[vid] = {"ok": False, "error": str(exc)}
                return
            self.monitor.set_mission(vid, vm)
            if self.keeper is not None and hasattr(self.keeper, "reset"):
                self.keeper.reset(vid)
            seq = self._resume_seq(vid, vm)
            try:
                CommandClient(v, vehicle_type=vm.vehicle_type).command_long(MAV_CMD_DO_SET_MISSION_CURRENT, seq)
                results[vid] = {"ok": True, "items": len(vm.mission), "resume_seq": seq,
                                "upload_s": round(time.monotonic() - h, 3)}
            except CommandFailed as exc:
                results[vid] = {"ok": False, "error": f"uploaded, but set current failed: {exc}"}

        threads = [threading.Thread(target=one, args=(vid, vm), daemon=True) for vid, vm in missions.items()]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return results

    def _resume_seq(self, vid: int, vm: VehicleMission) -> int:
        """The first search waypoint of the new mission planned after the vehicle's progress now."""
        mon = self.monitor
        sc = mon.schedules[vid]
        st = mon.status(vid)
        tau = st.search_t_s if st.search_t_s is not None else sc.t_s[0]
        j = int(np.clip(np.searchsorted(sc.t_s, tau, side="right"), 1, len(sc.seqs) - 1))
        return int(sc.seqs[j])
