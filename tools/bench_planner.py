#!/usr/bin/env python3
"""Planner benchmark (issues 2 and 9): efficiency, certified gap and runtime; scaling.

Tables printed (Markdown):

1. per scenario in missions/ and per T: efficiency (payoff / ideal, Eq. 10),
   runtime, and for methods that report one the gap to the certified
   ``upper_bound`` (issue 9);
2. summary over generated random maps (``--random N``, seeds 1..N) and
   paper-2-like maps (``--paper2 N``): mean / min efficiency per method and T,
   against the paper's GMM-RHC row of Table 2 (68.5 / 85.5 / 88.8 / 94.4 %);
3. ``--scaling``: runtime and peak memory (process RSS) for grids 50..200,
   UAVs 3..20, T 100..2000;
4. ``--stages N``: what each step of ``best`` gains on random maps 1..N
   (mean efficiency and runtime per T, each row adding one step).

Usage::

    python tools/bench_planner.py                       # example scenarios + 5 random + 3 paper-2-like
    python tools/bench_planner.py --random 20 --paper2 5 --methods gmm-rhc,best
    python tools/bench_planner.py --scaling --methods best
    python tools/bench_planner.py --stages 8
"""

from __future__ import annotations

import argparse
import sys
import time
import resource
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missionplan.world.grid import Grid  # noqa: E402
from missionplan.planning.make import available_methods, make_plan  # noqa: E402
from missionplan.core.scenario import load_scenario  # noqa: E402

PAPER_TABLE2 = {100: 68.5, 300: 85.5, 500: 88.8, 700: 94.4}
"""GMM-RHC efficiency (%) of the paper's Table 2."""


def run_one(sc, method, T, grid=None):
    plan = make_plan(sc, method=method, steps=T, grid=grid)
    ub = plan.extra.get("upper_bound")
    return plan.efficiency, plan.runtime_s, (None if ub is None else plan.payoff / ub)


def table_scenarios(paths, methods, steps):
    print("\n## Example scenarios (efficiency %, runtime s; gap = 1 - payoff / upper_bound)\n")
    print("| scenario | method | " + " | ".join(f"T={T}" for T in steps) + " |")
    print("|---|---|" + "---|" * len(steps))
    for p in paths:
        sc = load_scenario(p)
        grid = Grid.from_scenario(sc)
        for m in methods:
            cells = []
            for T in steps:
                eff, rt, cert = run_one(sc, m, T, grid)
                c = f"{eff * 100:.1f} ({rt:.2f}s"
                c += f", gap {(1 - cert) * 100:.1f}%)" if cert is not None else ")"
                cells.append(c)
            print(f"| {sc.name} | {m} | " + " | ".join(cells) + " |", flush=True)


def table_generated(label, scenarios, methods, steps):
    print(f"\n## {label}: {len(scenarios)} maps (mean / min efficiency %, mean runtime s, mean gap %)\n")
    print("| method | " + " | ".join(f"T={T}" for T in steps) + " | mean |")
    print("|---|" + "---|" * (len(steps) + 1))
    for m in methods:
        cells, means = [], []
        for T in steps:
            effs, rts, gaps = [], [], []
            for sc in scenarios:
                eff, rt, cert = run_one(sc, m, T)
                effs.append(eff), rts.append(rt)
                if cert is not None:
                    gaps.append(1 - cert)
            c = f"{np.mean(effs) * 100:.1f} / {np.min(effs) * 100:.1f} ({np.mean(rts):.2f}s"
            c += f", gap {np.mean(gaps) * 100:.1f})" if gaps else ")"
            cells.append(c)
            means.append(np.mean(effs))
        print(f"| {m} | " + " | ".join(cells) + f" | {np.mean(means) * 100:.1f} |", flush=True)
    if label.startswith("paper-2"):
        print("| paper Table 2 GMM-RHC | " + " | ".join(f"{PAPER_TABLE2.get(T, float('nan')):.1f}" for T in steps)
              + f" | {np.mean([PAPER_TABLE2.get(T, np.nan) for T in steps]):.1f} |")


def table_scaling(methods, configs):
    from missionplan.study.generate import generate_scenario

    print("\n## Scaling (wall and CPU seconds of make_plan incl. bound; peak RSS of the process so far)\n")
    print("| method | cells | UAVs | T | wall s | CPU s | peak RSS MiB | efficiency % | gap to bound % |")
    print("|---|---|---|---|---|---|---|---|---|")
    for m in methods:
        for cells, nv, T in configs:
            sc = generate_scenario(7, cells=cells, vehicles=nv, steps=T)
            t0, c0 = time.perf_counter(), time.process_time()
            plan = make_plan(sc, method=m, steps=T)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024      # process peak RSS, MiB
            print(f"| {m} | {cells}x{cells} | {nv} | {T} | {wall:.2f} | {cpu:.2f} | {peak:.0f} | "
                  f"{plan.efficiency * 100:.1f} | {plan.extra['optimality_gap'] * 100:.1f} |", flush=True)


STAGES = (
    ("variants (restarted GMM-RHC)", dict(label_rounds=0, constructs=(), windows=())),
    ("+ window DP, two cycles (last session's best)", dict(label_rounds=0, constructs=(), windows="two")),
    ("variants + label descent", dict(constructs=(), windows=())),
    ("+ label constructs", dict(windows=())),
    ("+ window DP (best)", dict()),
)
"""Rows of the ``--stages`` table: BestPlanner keyword arguments."""


def table_stages(n_maps, steps):
    from missionplan.study.generate import generate_scenario
    from missionplan.objective.payoff_model import ideal_payoff, payoff_of_paths
    from missionplan.planning.methods.best import WINDOWS, BestPlanner

    print(f"\n## What each step of best gains: {n_maps} random maps (mean efficiency %, mean runtime s)\n")
    print("| steps | " + " | ".join(f"T={T}" for T in steps) + " | mean |")
    print("|---|" + "---|" * (len(steps) + 1))
    maps = []
    for s in range(1, n_maps + 1):
        sc = generate_scenario(s)
        maps.append((sc, Grid.from_scenario(sc)))
    rows = [("gmm-rhc", None)] + list(STAGES)
    for label, kw in rows:
        cells, means = [], []
        for T in steps:
            effs, rts = [], []
            for sc, grid in maps:
                ideal = ideal_payoff(grid, T)
                if kw is None:
                    plan = make_plan(sc, method="gmm-rhc", steps=T, grid=grid, bound=False)
                    effs.append(plan.efficiency), rts.append(plan.runtime_s)
                    continue
                args = dict(kw)
                if args.get("windows") == "two":
                    args["windows"] = WINDOWS * 2
                t0 = time.perf_counter()
                out = BestPlanner(sc.planner, **args).plan(grid, grid.vehicles, T, np.random.default_rng(sc.seed))
                rts.append(time.perf_counter() - t0)
                effs.append(payoff_of_paths(grid, out.paths) / ideal)
            cells.append(f"{np.mean(effs) * 100:.1f} ({np.mean(rts):.2f}s)")
            means.append(np.mean(effs))
        print(f"| {label} | " + " | ".join(cells) + f" | {np.mean(means) * 100:.1f} |", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default=None, help="comma-separated (default: gmm-rhc and best when registered)")
    ap.add_argument("--steps", default="100,300,500,700")
    ap.add_argument("--random", type=int, default=5, help="generated random maps (seeds 1..N)")
    ap.add_argument("--paper2", type=int, default=3, help="generated paper-2-like maps")
    ap.add_argument("--no-examples", action="store_true", help="skip the missions/*.toml table")
    ap.add_argument("--scaling", action="store_true", help="print the scaling table only")
    ap.add_argument("--stages", type=int, default=0, metavar="N",
                    help="print only the table of what each step of best gains, on random maps 1..N")
    args = ap.parse_args(argv)
    known = available_methods()
    methods = args.methods.split(",") if args.methods else [m for m in ("gmm-rhc", "best") if m in known]
    steps = [int(s) for s in args.steps.split(",")]
    if args.stages:
        table_stages(args.stages, steps)
        return 0
    if args.scaling:
        configs = [(50, 3, 100), (50, 3, 500), (100, 5, 1000), (100, 10, 1000), (200, 10, 2000), (200, 20, 2000)]
        table_scaling(methods, configs)
        return 0
    if not args.no_examples:
        table_scenarios(sorted((ROOT / "missions").glob("*.toml")), methods, steps)
    from missionplan.study.generate import generate_scenario

    if args.random:
        table_generated("random maps", [generate_scenario(s) for s in range(1, args.random + 1)], methods, steps)
    if args.paper2:
        table_generated("paper-2-like maps", [generate_scenario(100 + s, like="paper-2")
                                              for s in range(1, args.paper2 + 1)], methods, steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
