"""The main job in one call (issue 7): plan, export, fly on simulated autopilots, report.

``run_demo(scenario_path, outdir)`` chains the project's public stages, each
taking plain data in and giving plain data out::

    scenario --make_plan--> plan.json (+ plan.png)
             --export_mission_set--> missions/ (.plan, .waypoints, GeoJSON, missions.json)
             --SimFleet (or ArduPilot SITL)--> vehicles on 127.0.0.1
             --fly_mission_set--> flight-report.json (+ PNGs), flight.tlog

This module is glue only: the algorithms live in the planner, the exporter and
``sitl``. The MAVLink side is imported lazily so planning stays importable
without it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from missionplan.core.errors import InputError
from missionplan.core.scenario import Scenario, load_scenario

DEFAULT_SCENARIO = "paper-scenario-1.toml"
"""The scenario the demo flies when none is given (looked up in ./missions, then beside the package)."""

DEFAULT_SPEEDUP = 50.0
"""Simulation speedup of the built-in autopilots. The paper-scenario-1 search is 500 steps of 5 s
(2,500 s of flight); at 50x the whole demo takes about a minute on a 2-core machine."""

ARDUPILOT_SPEEDUP = 10.0
"""Default speedup on ArduPilot SITL: three SITL instances on a 2-core machine ran at only 25x when
asked for 50x (each at its own rate, so their clocks drift apart); 10-15x holds (docs/ardupilot-sitl.md)."""


@dataclass(frozen=True)
class DemoOptions:
    """Options of ``missionplan demo`` (see ``missionplan demo --help``)."""

    method: str = "gmm-rhc"
    steps: int | None = None
    speedup: float = DEFAULT_SPEEDUP
    sim: str = "builtin"  # "builtin" or "ardupilot"
    timekeeping: str = "speed"
    timing: str = "arrival"  # one speed per vehicle: the in-flight time keeper then sets every leg's speed
    finish: str = "land"
    live_view: bool = True
    ardupilot: str | None = None
    ardupilot_defaults: str | None = None


@dataclass(frozen=True)
class DemoResult:
    """What the demo produced: the flight report summary, the files written, and whether all verified."""

    ok: bool
    summary: dict[str, Any]
    files: tuple[Path, ...]
    elapsed_s: float
    report: Any = field(repr=False, default=None)


def find_default_scenario() -> Path:
    """``missions/paper-scenario-1.toml`` from the current folder or from the project checkout."""
    candidates = [Path.cwd() / "missions" / DEFAULT_SCENARIO,
                  Path(__file__).resolve().parents[1] / "missions" / DEFAULT_SCENARIO]
    for c in candidates:
        if c.is_file():
            return c
    raise InputError(None, "SCENARIO", "no scenario given and none found at " +
                     " or ".join(str(c) for c in candidates))


def run_demo(scenario_path: str | Path | None, outdir: str | Path, options: DemoOptions | None = None,
             progress: Callable[[str], None] | None = None) -> DemoResult:
    """Plan, export, start simulated autopilots, upload + verify, fly together, monitor, report (issue 7)."""
    from missionplan.export.build import DEFAULT_MAX_ITEMS, MissionOptions
    from missionplan.export.missionset import export_mission_set
    from missionplan.planning.make import make_plan

    options = options or DemoOptions()
    say = progress or (lambda text: None)
    t0 = time.monotonic()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    path = Path(scenario_path) if scenario_path else find_default_scenario()
    scenario = load_scenario(path)
    files: list[Path] = []

    say(f"planning {scenario.name} with {options.method} ({len(scenario.vehicles)} UAVs, "
        f"T = {options.steps or scenario.flight.steps})")
    plan = make_plan(scenario, method=options.method, steps=options.steps)
    files.append(plan.save(outdir / "plan.json"))
    from missionplan.world.grid import Grid
    from missionplan.planning.figure import plot_plan

    files.append(plot_plan(plan, Grid.from_scenario(scenario), outdir / "plan.png"))
    say(f"planned: payoff {plan.payoff:.4f}, ideal {plan.ideal_payoff:.4f}, efficiency {plan.efficiency:.1%} "
        f"in {plan.runtime_s:.2f} s")

    mission_dir = outdir / "missions"
    flown_scenario = scenario if options.steps is None else scenario.with_steps(options.steps)
    # ArduPilot SITL copter stores at most 650 items (notes: "Mission protocol")
    max_items = 650 if options.sim == "ardupilot" else DEFAULT_MAX_ITEMS
    export_mission_set(plan, flown_scenario, mission_dir,
                       MissionOptions(timing=options.timing, finish=options.finish, max_items=max_items))
    files.extend(sorted(p for p in mission_dir.iterdir() if p.is_file()))
    say(f"exported missions to {mission_dir}")

    report = _fly(mission_dir, flown_scenario, outdir, options, say)
    files.extend(p for p in sorted(outdir.glob("flight*")) if p.is_file())
    summary = {"planned_efficiency": round(plan.efficiency, 4), **report.summary()}
    return DemoResult(ok=bool(report.verified), summary=summary, files=tuple(files),
                      elapsed_s=time.monotonic() - t0, report=report)


def _fly(mission_dir: Path, scenario: Scenario, outdir: Path, options: DemoOptions, say: Callable[[str], None]):
    from missionplan.flight.fly import FlyOptions, fly_mission_set

    fly_opts = FlyOptions(timekeeping=options.timekeeping, report=outdir / "flight-report.json",
                          tlog=outdir / "flight.tlog", live_view=options.live_view)
    from missionplan.export.build import DEFAULT_MAX_ITEMS
    from missionplan.export.missionset import load_mission_set

    missions = load_mission_set(mission_dir).vehicles
    if options.sim == "ardupilot":
        from sitl.launch.ardupilot_sitl import ArduPilotSITL

        # None falls back to $ARDUPILOT_SITL / $ARDUPILOT_DEFAULTS inside the bridge
        with ArduPilotSITL.from_missions(missions, options.ardupilot, options.ardupilot_defaults,
                                         speedup=options.speedup, workdir=outdir / "sitl") as sitl:
            say("waiting for ArduPilot SITL to be ready (mission storage, EKF)")
            sitl.wait_ready()
            return fly_mission_set(mission_dir, sitl.connections, fly_opts, progress=say, scenario=scenario)

    from sitl.vehicle import SimFleet, VehicleConfig

    # each simulated vehicle boots where its mission's home (seq 0) is
    # each simulated vehicle boots where its mission's home (seq 0) is, and stores as many items as
    # the exporter allows (a typical flight controller's 700; ArduPilot SITL copter takes only 650)
    configs = [VehicleConfig(sysid=vm.vehicle_id, home=(vm.home.lat, vm.home.lon, vm.home.z), seed=vm.vehicle_id,
                             item_limit=DEFAULT_MAX_ITEMS)
               for vm in missions]

    with SimFleet(configs, base_port=0, speedup=options.speedup, seed=scenario.seed) as fleet:
        conns = {v.sysid: f"udpout:127.0.0.1:{v.port}" for v in fleet.vehicles}
        say(f"started {len(conns)} simulated autopilots at {options.speedup:g}x: " +
            ", ".join(f"{vid}={c}" for vid, c in conns.items()))
        return fly_mission_set(mission_dir, conns, fly_opts, progress=say, scenario=scenario)
