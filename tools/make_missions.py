#!/usr/bin/env python3
"""Regenerate the mission sets of the paper scenarios in missions/ and print their figures (issue 4).

For each ``missions/paper-scenario-*.toml`` (copies of ../shared/scenarios/paper-*,
copied when missing):
plan it with the scenario's method (GMM-RHC) and seed, then export

- ``missions/<name>/``          per-step timing (the default export), and
- ``missions/<name>-arrival/``  arrival timing (one speed per vehicle, about half the items),

each a mission set directory (missionplan.export.missionset). Prints one
table row per vehicle: mission items (home included), legs, speed changes,
fence/rally items, predicted arrival after MISSION_START, and the arrival
spread per set. Usage::

    python tools/make_missions.py [--only paper-scenario-1] [--out missions] [--max-items 700]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missionplan.export.build import DEFAULT_MAX_ITEMS, MissionOptions  # noqa: E402
from missionplan.export.missionset import export_mission_set  # noqa: E402
from missionplan.planning.make import make_plan  # noqa: E402
from missionplan.core.scenario import load_scenario  # noqa: E402

TIMINGS = {"": "per-step", "-arrival": "arrival"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", default=None, metavar="NAME", help="scenario name(s) to redo")
    ap.add_argument("--out", type=Path, default=ROOT / "missions", help="where the sets go (default missions/)")
    ap.add_argument("--max-items", type=int, default=DEFAULT_MAX_ITEMS)
    args = ap.parse_args(argv)
    shared = ROOT.parent / "shared" / "scenarios"
    for src in sorted(shared.glob("paper-*")) if shared.is_dir() else []:  # the source of the scenarios
        dst = ROOT / "missions" / src.name
        if not dst.exists():
            shutil.copyfile(src, dst)
            print(f"<!-- copied {src} -> {dst} -->", file=sys.stderr)
        elif dst.read_bytes() != src.read_bytes():
            print(f"<!-- note: {dst.name} differs from {src} (kept) -->", file=sys.stderr)
    scenarios = sorted((ROOT / "missions").glob("paper-scenario-*.toml"))
    if args.only:
        scenarios = [s for s in scenarios if s.stem in args.only]
    print("| scenario | timing | vehicle | items | legs | speed changes | fence | rally | "
          "speeds m/s | max lat. acc. m/s^2 | arrival s | spread s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for path in scenarios:
        sc = load_scenario(path)
        t = time.perf_counter()
        plan = make_plan(sc)
        print(f"<!-- {sc.name}: {plan.method}, T = {plan.steps}, payoff {plan.payoff:.4f}, "
              f"planned in {time.perf_counter() - t:.1f} s -->", file=sys.stderr)
        for suffix, timing in TIMINGS.items():
            out = args.out / f"{sc.name}{suffix}"
            ms = export_mission_set(plan, sc, out, MissionOptions(timing=timing, max_items=args.max_items))
            for vm in ms.vehicles:
                m = vm.meta
                print(f"| {sc.name} | {timing} | {vm.vehicle_id} | {len(vm.mission)} | {m['legs']} | "
                      f"{m['speed_changes']} | {len(vm.fence)} | {len(vm.rally)} | "
                      f"{m['leg_speed_min_m_s']:.2f}-{m['leg_speed_max_m_s']:.2f} | "
                      f"{m['max_lateral_accel_m_s2']:.2f} | {m['arrival_mission_s']:.1f} | "
                      f"{ms.arrival_spread_s:.2f} |")
            for w in ms.warnings:
                print(f"<!-- {out.name}: warning: {w} -->", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
