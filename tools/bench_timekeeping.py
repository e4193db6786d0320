"""Fly a mission set in each time-keeping mode on the simulated autopilot and print the issue 10 table.

    python tools/bench_timekeeping.py [--missions missions/paper-scenario-1] [--speedup 20]
                                      [--modes none,speed,guided] [--out DIR]

Run it on both exports of the paper scenario: ``missions/paper-scenario-1`` (``--timing per-step``:
a DO_CHANGE_SPEED at every speed change, which ArduCopter applies late and which resets the
time keeper's own speed) and ``missions/paper-scenario-1-arrival`` (one speed; the ``speed`` keeper
then sets every leg's speed itself, front-running ArduCopter's late speed-ups).

Targets (issue 10, for ``speed`` and ``guided``): arrival spread <= 2 s,
lateness never above one grid step, payoff on the plan's clock >= 0.98 of
planned, minimum separation >= 0.8 cell. The simulated copter is the
ArduCopter-calibrated model (``sitl/vehicle``), with the exporter's
recommended navigation parameters set by ``fly``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    from missionplan.export.missionset import load_mission_set
    from missionplan.flight.fly import FlyOptions, fly_mission_set
    from sitl.vehicle import SimFleet, VehicleConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", default=str(ROOT / "missions" / "paper-scenario-1"))
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--modes", default="none,speed,guided")
    ap.add_argument("--out", default=None, help="keep reports and figures here")
    args = ap.parse_args(argv)
    ms = load_mission_set(args.missions)
    scen = ms.load_scenario()
    cell = scen.area.cell_size_m
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench-tk-"))
    rows = []
    for mode in args.modes.split(","):
        cfgs = [VehicleConfig(sysid=vm.vehicle_id, home=(vm.home.lat, vm.home.lon, vm.home.z), item_limit=700)
                for vm in ms.vehicles]
        t = time.monotonic()
        with SimFleet(cfgs, base_port=0, speedup=args.speedup, seed=1) as fleet:
            conns = {v.sysid: f"udpout:127.0.0.1:{v.port}" for v in fleet.vehicles}
            r = fly_mission_set(args.missions, conns, FlyOptions(timekeeping=mode, live_view=False,
                                                                 report=out / f"report-{mode}.json",
                                                                 tlog=out / f"flight-{mode}.tlog"))
        host = time.monotonic() - t
        s = r.summary()
        rows.append((mode, s["arrival_spread_s"], s["max_lateness_s"], s["payoff_ratio_clock"], s["payoff_ratio_path"],
                     None if r.min_separation_flown_m is None else r.min_separation_flown_m / cell,
                     r.min_separation_planned_m / cell,
                     max((v.cross_track_p95_m or 0.0) for v in r.vehicles), s["nofly_incursions"], host))
        print(f"{mode}: done in {host:.0f} s", file=sys.stderr)
    print(f"\n{ms.scenario_name}: {len(ms.vehicles)} vehicles, T = {ms.plan.steps}, step {ms.step_s:g} s, "
          f"simulated copter at speedup {args.speedup:g} (reports in {out})\n")
    print("| time keeping | arrival spread (s) | max lateness (s) | payoff on plan clock / planned | "
          "payoff along path / planned | min separation flown (cells) | planned (cells) | cross-track p95 (m) | "
          "no-fly incursions | host time (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        mode, spread, late, rc, rp, sep, sep_p, xte, nofly, host = row
        print(f"| {mode} | {spread:.2f} | {late:.1f} | {rc:.3f} | {rp:.3f} | {sep:.2f} | {sep_p:.2f} | {xte:.1f} | "
              f"{nofly} | {host:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
