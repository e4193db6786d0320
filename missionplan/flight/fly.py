"""Fly a mission set: upload + verify, start together, monitor, keep time, report (issue 6 parts 4-7, issue 10).

The API the ``missionplan fly`` and ``missionplan demo`` commands call::

    from missionplan.flight.fly import FlyOptions, fly_mission_set
    report = fly_mission_set("missions/paper-scenario-1", {1: "udpout:127.0.0.1:14561", ...},
                             FlyOptions(timekeeping="speed", report="out/flight-report.json",
                                        tlog="out/flight.tlog"), progress=print)
    report.summary()

Steps: open one :class:`sitl.mavlink.link.Link` per distinct URL (vehicles sharing a
URL are told apart by system id; :class:`sitl.gcs.connections.FleetLinks`); attach the
:class:`sitl.gcs.monitor.FlightMonitor` (it records the ``.tlog`` from the first packet,
the upload included) and ask for its streams (:data:`sitl.gcs.streams.FLIGHT_STREAMS_HZ`);
upload and verify every vehicle concurrently (:class:`sitl.gcs.fleet_upload.FleetUploader`;
a failed vehicle is named, left on the ground and the others fly); set the exporter's
navigation parameters; arm and start
the verified ones together (:func:`sitl.gcs.fleet_start.start_fleet`); run the time
keeper (:mod:`sitl.gcs.timekeeping`) and the live view until every started vehicle
has finished its search, is lost, or the flight's time limit passes; then build
the :class:`sitl.gcs.report.FlightReport` and write the JSON and PNGs.

Time limit: the planned mission (take-off, transit, hold, search) on the
vehicle clock times :data:`FLIGHT_TIME_FACTOR` plus :data:`FLIGHT_TIME_MARGIN_S`,
converted to host time with the observed simulator speedup, unless
``FlyOptions.timeout_s`` (host seconds) says otherwise.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from missionplan.world.geodesy import LocalFrame
from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED
from missionplan.export.mission import VehicleMission
from missionplan.core.plan import Plan
from missionplan.core.scenario import Scenario

from sitl.mavlink.link import VEHICLE_WAIT_S, LinkError, VehicleLink
from sitl.gcs.connections import FleetLinks
from sitl.gcs.monitor import HEARTBEAT_TIMEOUT_S, FlightMonitor, LiveView
from sitl.gcs.report import FlightReport, build_report
from sitl.gcs.fleet_start import ARM_TIMEOUT_S, start_fleet
from sitl.gcs.streams import request_streams
from sitl.gcs.timekeeping import MODES, make_keeper

FLIGHT_TIME_FACTOR = 2.0
"""The flight is given this many times its planned duration (vehicle clock) ..."""
FLIGHT_TIME_MARGIN_S = 60.0
"""... plus this margin (vehicle clock) before the monitor gives up."""
POLL_S = 0.05
"""Host seconds between checks of the monitor loop."""
AFTER_SEARCH_S = 2.0
"""Vehicle-clock seconds the monitor keeps recording after the last search ended."""


@dataclass(frozen=True)
class FlyOptions:
    """How to fly (``missionplan fly`` options). ``report``: JSON path (PNGs beside it, unless ``plots`` False).

    ``clock``: ``plan`` (default) keeps and judges the plan's own clock, cell k at ``k * step_s`` (the
    same as the mission's timeline for ``--timing per-step``; an ``arrival``-timed mission flies one
    speed, which the time keeper then turns into the plan's per-step speeds); ``mission`` keeps the
    exporter's timeline.
    ``replan``: re-plan and re-upload in flight when a vehicle is lost or ``obstacles`` appear
    (:mod:`missionplan.flight.replanner`); ``obstacles``: ``(search_time_s, (Building, ...))`` pairs, added at that
    time of the search; ``mission_options``: the exporter's MissionOptions for the new missions.
    """

    timekeeping: str = "speed"
    clock: str = "plan"
    verify: bool = True
    upload: bool = True
    set_nav_params: bool = True
    nav_params: dict = field(default_factory=dict, hash=False)
    retries: int = 2
    pipeline: bool = False  # items ahead of the requests to ArduPilot vehicles (sitl.gcs.transfer.PIPELINE_ITEMS)
    report: str | Path | None = None
    plots: bool = True
    tlog: str | Path | None = None
    live_view: bool = True
    arm_timeout_s: float = ARM_TIMEOUT_S
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S
    vehicle_wait_s: float = VEHICLE_WAIT_S
    timeout_s: float | None = None
    start_at: float | None = None
    signing_key: bytes | None = field(default=None, repr=False)
    keeper_options: dict = field(default_factory=dict, hash=False)
    replan: bool = False
    replan_methods: tuple[str, ...] | None = None
    mission_options: Any = field(default=None, hash=False, compare=False)
    obstacles: tuple = field(default=(), hash=False)
    on_lost: Callable[[int], None] | None = field(default=None, hash=False, compare=False)

    def __post_init__(self) -> None:
        if self.timekeeping not in MODES:
            raise ValueError(f"timekeeping must be one of {', '.join(MODES)}, got {self.timekeeping!r}")
        if self.clock not in ("plan", "mission"):
            raise ValueError(f"clock must be 'plan' or 'mission', got {self.clock!r}")


class FlightError(Exception):
    """The flight could not be run at all (no vehicle reachable, nothing verified)."""


def fly_missions(plan: Plan, scenario: Scenario, missions: Mapping[int, VehicleMission],
                 connections: Mapping[int, str | VehicleLink], options: FlyOptions | None = None,
                 progress: Callable[[str], None] | None = None) -> FlightReport:
    """Upload, start, monitor and judge a flight of ``missions`` (see the module docstring)."""
    options = options or FlyOptions()
    say = progress or (lambda text: None)
    frame = LocalFrame(scenario.area.origin)
    missions = _missions_to_keep(plan, scenario, missions, options.clock, frame)
    links = FleetLinks({vid: connections[vid] for vid in missions if vid in connections},
                       signing_key=options.signing_key, vehicle_wait_s=options.vehicle_wait_s)
    vehicles, uploads = _open_vehicles(links, missions, say)
    lost_cbs = [options.on_lost] if options.on_lost else []
    monitor = FlightMonitor(missions, frame, tlog=options.tlog, heartbeat_timeout_s=options.heartbeat_timeout_s,
                            on_lost=lost_cbs + [lambda vid: say(f"vehicle {vid}: heartbeat lost")])
    keeper = None
    replanner = None
    try:
        for vid, v in vehicles.items():
            monitor.attach(vid, v)
        request_streams(vehicles, {vid: missions[vid].vehicle_type for vid in vehicles})
        ready = _upload(vehicles, missions, options, uploads, say)
        if options.set_nav_params:
            _set_nav_params(ready, missions, uploads, say, options.nav_params)
        if not ready:
            raise FlightError("no vehicle has a verified mission: " +
                              "; ".join(f"vehicle {vid}: {u.get('error')}" for vid, u in sorted(uploads.items())))
        ready = _start(ready, missions, options, uploads, say)
        keeper = make_keeper(options.timekeeping, monitor, ready, **options.keeper_options)
        if keeper is not None:
            keeper.start()
        replanner = _replanner(plan, scenario, monitor, ready, keeper, options, say)
        _watch(monitor, ready, missions, options, say, replanner)
    finally:
        if replanner is not None:
            replanner.join()
        if keeper is not None:
            keeper.stop()
        monitor.close()
        links.close()
    return _report(plan, scenario, missions, monitor.tracks(), uploads, keeper, replanner, options, say)


def _missions_to_keep(plan: Plan, scenario: Scenario, missions: Mapping[int, VehicleMission], clock: str,
                      frame: LocalFrame) -> dict[int, VehicleMission]:
    """The missions with the timeline the flight keeps and is judged by (``FlyOptions.clock``)."""
    if clock != "plan":
        return dict(missions)
    from sitl.gcs.schedule import plan_clock

    # keep the plan's own clock: cell k at k * step_s (module docstring)
    ids = {v.id for v in plan.vehicles}
    return {vid: plan_clock(vm, plan.vehicle(vid).cells, scenario.step_s, scenario.area.cell_size_m, frame)
            if vid in ids else vm for vid, vm in missions.items()}


def _open_vehicles(links: FleetLinks, missions: Mapping[int, VehicleMission],
                   say: Callable[[str], None]) -> tuple[dict[int, VehicleLink], dict[int, dict]]:
    """Find every connected vehicle, one after the other; returns them and the upload records of the others."""
    vehicles: dict[int, VehicleLink] = {}
    errors: dict[int, str] = {}
    for vid, conn in links.connections.items():
        try:
            vehicles[vid] = links.vehicle(vid)
        except LinkError as exc:
            errors[vid] = str(exc)
            say(f"vehicle {vid}: {exc}")
            continue
        if not isinstance(conn, VehicleLink):
            say(f"vehicle {vid}: connected on {conn} (system {vehicles[vid].system_id})")
    for vid in missions:
        if vid not in links.connections:
            errors[vid] = f"vehicle {vid}: no connection given"
    return vehicles, {vid: {"ok": False, "error": err} for vid, err in errors.items()}


def _upload(vehicles: dict[int, VehicleLink], missions: Mapping[int, VehicleMission], options: FlyOptions,
            uploads: dict[int, dict], say: Callable[[str], None]) -> dict[int, VehicleLink]:
    """Upload and verify the missions concurrently (``uploads`` records each); returns the vehicles that hold theirs."""
    if not options.upload or not vehicles:
        for vid in vehicles:
            uploads[vid] = {"ok": True, "verified": False, "skipped": True}
        return dict(vehicles)
    from sitl.gcs.fleet_upload import FleetUploader
    from sitl.gcs.transfer import MISSION_TYPE_NAMES

    ready = dict(vehicles)
    up = FleetUploader(vehicles, verify=options.verify, retries=options.retries, pipeline=options.pipeline,
                       on_event=lambda vid, text: say(f"vehicle {vid}: {text}"))
    for res in up.upload([missions[vid] for vid in vehicles]):
        uploads[res.vehicle_id] = {
            "ok": res.ok, "error": res.error, "elapsed_s": round(res.elapsed_s, 3),
            "verified": bool(res.ok and options.verify and all(r.verified != "ack" for r in res.reports)),
            "items": {MISSION_TYPE_NAMES[r.mission_type]: r.n_items for r in res.reports},
        }
        if not res.ok:
            ready.pop(res.vehicle_id, None)
    return ready


def _start(ready: dict[int, VehicleLink], missions: Mapping[int, VehicleMission], options: FlyOptions,
           uploads: dict[int, dict], say: Callable[[str], None]) -> dict[int, VehicleLink]:
    """Arm and start the vehicles together; returns those started (FlightError when none)."""
    say(f"arming and starting {len(ready)} vehicle(s)")
    started = start_fleet(ready, missions, arm_timeout_s=options.arm_timeout_s, start_at=options.start_at)
    ready = dict(ready)
    for vid, r in started.items():
        uploads.setdefault(vid, {})["started"] = r.ok
        if not r.ok:
            say(r.message)
            ready.pop(vid, None)
    if not ready:
        raise FlightError("no vehicle started: " + "; ".join(r.message for r in started.values()))
    if options.timekeeping == "speed" and any(
            sum(it.command == CMD_DO_CHANGE_SPEED for it in missions[v].mission) > 2 for v in ready):
        say("note: the missions change speed at their corners (--timing per-step); ArduCopter applies "
            "speed-ups late and every speed item resets the time keeper's, so 'speed' keeps the plan's clock "
            "better with missions exported with --timing arrival")
    return ready


def _replanner(plan: Plan, scenario: Scenario, monitor: FlightMonitor, ready: dict[int, VehicleLink], keeper,
               options: FlyOptions, say: Callable[[str], None]):
    """The in-flight re-planner when the flight re-plans (lost vehicles, new obstacles), else None."""
    if not (options.replan or options.obstacles):
        return None
    from missionplan.flight.replanner import REPLAN_METHODS, InFlightReplanner

    replanner = InFlightReplanner(plan, scenario, monitor, ready, mission_options=options.mission_options,
                                  keeper=keeper, methods=options.replan_methods or REPLAN_METHODS, say=say)
    if options.replan:
        monitor.on_lost.append(replanner.on_lost)
    return replanner


def _report(plan: Plan, scenario: Scenario, missions: dict[int, VehicleMission], tracks: dict, uploads: dict,
            keeper, replanner, options: FlyOptions, say: Callable[[str], None]) -> FlightReport:
    """Judge the flight; write the report JSON (and its figures) when asked."""
    verified = all(u.get("ok") and (u.get("verified") or not options.verify) for u in uploads.values()) \
        and len(uploads) == len(missions)
    extra = {"timekeeping_commands": len(getattr(keeper, "commands_", ()) or ()) if keeper else 0,
             "guided_targets": int(getattr(keeper, "targets_", 0) or 0) if keeper else 0,
             "timekeeping_errors": list(getattr(keeper, "errors_", ()) or ())[:20] if keeper else [],
             "tlog": None if options.tlog is None else str(options.tlog)}
    if replanner is not None:
        extra["replan"] = replanner.events_
    report = build_report(plan, scenario, missions, tracks, timekeeping=options.timekeeping, uploads=uploads,
                          verified=verified, extra=extra,
                          replanned=replanner.plan if replanner is not None and replanner.plan is not plan else None)
    if options.report is not None:
        path = report.save(options.report)
        say(f"report written to {path}")
        from sitl.gcs.report_files import write_report_files

        for p in write_report_files(report, scenario, path):
            say(f"written {p}")
        if options.plots:
            from sitl.gcs.report_figures import write_report_figures

            for p in write_report_figures(report, scenario, path):
                say(f"figure written to {p}")
    return report


def _set_nav_params(ready: dict, missions: Mapping[int, VehicleMission], uploads: dict,
                    say: Callable[[str], None], overrides: dict | None = None) -> None:
    """PARAM_SET (verified by PARAM_VALUE) the exporter's recommended navigation parameters (issue 10 part 2).

    ``overrides`` (ArduPilot name -> value) replace or add to the recommendation.

    A vehicle that refuses them is named and flies with its own settings.
    """
    import threading

    from sitl.gcs.command_client import CommandClient, CommandFailed

    def one(vid: int) -> None:
        params = {**dict(missions[vid].meta.get("nav_params") or {}), **dict(overrides or {})}
        if not params:
            return
        cmd = CommandClient(ready[vid], vehicle_type=missions[vid].vehicle_type)
        done = {}
        try:
            for name, value in params.items():
                done[name] = cmd.param_set(name, float(value))
            say(f"vehicle {vid}: navigation parameters set: "
                + ", ".join(f"{k}={v:g}" for k, v in done.items()))
        except CommandFailed as exc:
            say(f"vehicle {vid}: navigation parameters not all set: {exc}")
            uploads.setdefault(vid, {})["nav_params_error"] = str(exc)
        uploads.setdefault(vid, {})["nav_params"] = done

    threads = [threading.Thread(target=one, args=(vid,), daemon=True) for vid in ready]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def _planned_mission_s(vm: VehicleMission) -> float:
    """Planned duration of a mission from MISSION_START to the end of the search (vehicle clock)."""
    pre = vm.meta.get("search_start_mission_s")
    end = vm.timeline_s[vm.search_seq[1]] if vm.search_seq else None
    times = [t for t in vm.timeline_s if t is not None]
    if end is None:
        end = max(times) if times else 0.0
    return float((pre or 0.0) + end - (min(times) if pre is None and times else 0.0))


def _watch(monitor: FlightMonitor, ready: dict, missions: dict, options: FlyOptions,
           say: Callable[[str], None], replanner=None) -> None:
    """Run until every started vehicle finished its search or was lost, or the time limit passed."""
    obstacles = sorted(options.obstacles, key=lambda o: o[0]) if replanner is not None else []
    view = LiveView(monitor) if options.live_view else None
    limit_vehicle_s = max(_planned_mission_s(missions[vid]) for vid in ready) * FLIGHT_TIME_FACTOR \
        + FLIGHT_TIME_MARGIN_S
    t_host0 = time.time()
    boot0 = {vid: monitor.states[vid].boot_now(t_host0) for vid in ready}
    done_at: float | None = None
    while True:
        now = time.time()
        monitor.check_lost(now)
        if obstacles:
            t0 = monitor.fleet_search_start()
            b = [monitor.fleet_time(v, now) for v in ready]
            b = [x for x in b if x is not None]
            if t0 is not None and b and max(b) - t0 >= obstacles[0][0]:
                at, blds = obstacles.pop(0)
                say(f"new obstacle(s) at search time {at:g} s: re-planning")
                replanner.add_obstacles(tuple(blds))
        if view is not None:
            view.update()
        lost = {vid for vid in monitor.lost() if not monitor.heard(vid, now)}  # a link that came back counts
        active = [vid for vid in ready if vid not in lost and not monitor.search_done(vid)]
        if not active:
            if done_at is None:
                done_at = now
            rate = max((monitor.states[v].rate() for v in ready), default=1.0)
            if now - done_at >= AFTER_SEARCH_S / max(rate, 1e-3):
                break
        if options.timeout_s is not None and now - t_host0 > options.timeout_s:
            say(f"time limit of {options.timeout_s:g} s reached; vehicles still searching: {active}")
            break
        elapsed = []
        for vid in active:
            b, b0 = monitor.states[vid].boot_now(now), boot0.get(vid)
            if b is not None:
                elapsed.append(b - (b0 if b0 is not None else b))
        if options.timeout_s is None and elapsed and min(elapsed) > limit_vehicle_s:
            say(f"flight time limit of {limit_vehicle_s:.0f} s (vehicle clock) reached; still searching: {active}")
            break
        time.sleep(POLL_S)
    if view is not None:
        view.update(force=True)


def fly_mission_set(mission_dir: str | Path, connections: Mapping[int, str | VehicleLink],
                    options: FlyOptions | None = None, progress: Callable[[str], None] | None = None,
                    scenario: Scenario | None = None) -> FlightReport:
    """Fly the mission set in ``mission_dir`` (``missions.json``; exporter format) and judge it."""
    from missionplan.export.missionset import load_mission_set

    ms = load_mission_set(mission_dir)
    scen = scenario if scenario is not None else ms.load_scenario()
    missions = {vm.vehicle_id: vm for vm in ms.vehicles}
    options = options or FlyOptions()
    if options.mission_options is None and ms.options:
        from dataclasses import replace

        from missionplan.export.build import MissionOptions

        known = {k: v for k, v in ms.options.items() if k in MissionOptions.__dataclass_fields__ and k != "homes"}
        options = replace(options, mission_options=MissionOptions(**known))
    return fly_missions(ms.plan, scen, missions, connections, options, progress)
