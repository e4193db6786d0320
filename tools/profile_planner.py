#!/usr/bin/env python3
"""Stage times of the GMM-RHC planner (issue 9, "Speed at scale"): where a plan's time goes.

Prints a Markdown table per configuration: CPU milliseconds (best of ``--repeat``)
of the rasterised grid, the GMM fit (Sect. 3.2), priorities and subregion
transfer tables, the Fleet's end/viability tables, the allocation (Sect. 3.3),
the whole plan and its concurrent RHC stepping (Sect. 3.4, ``Fleet.run``), the
certified bound, and make_plan's total. On a shared machine the rows are noisy;
compare checkouts in one sitting.

``--root DIR`` profiles another checkout of missionplan (e.g. an older commit
unpacked with ``git archive``), so before/after tables come from one machine
in one sitting::

    python tools/profile_planner.py                         # 50x50/3/500 and 200x200/20/2000
    python tools/profile_planner.py --root /tmp/old --configs 50,3,500
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def best_of(fn, repeat: int) -> float:
    """Least CPU seconds of ``repeat`` calls (after one warm-up call)."""
    fn()
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return min(out)


def profile(cells: int, nv: int, T: int, repeat: int) -> dict:
    """Stage CPU seconds of gmm-rhc on ``generate_scenario(7, cells, nv, T)`` (same maps as --scaling)."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from missionplan.planning.stages.allocate import Allocator, prioritise, transfer_matrices
    from missionplan.objective.bounds import certified_bound
    from missionplan.planning.stages.decompose import GMMDecomposition
    from missionplan.study.generate import generate_scenario
    from missionplan.world.grid import Grid
    from missionplan.world.reach import ReachTable
    from missionplan.planning.make import make_plan
    from missionplan.planning.methods.gmm_rhc import GMMRHCPlanner
    from missionplan.planning.engine.fleet import Fleet

    sc = generate_scenario(7, cells=cells, vehicles=nv, steps=T)
    out = {}
    with threadpool_limits(1):
        out["grid"] = best_of(lambda: Grid.from_scenario(sc), repeat)
        grid = Grid.from_scenario(sc)
        out["GMM fit"] = best_of(lambda: GMMDecomposition().fit(grid, np.random.default_rng(0)), repeat)
        dec = GMMDecomposition().fit(grid, np.random.default_rng(0))
        pri = prioritise(grid, dec.subregions_)
        out["priorities + region tables"] = best_of(
            lambda: [ReachTable(grid, m) for m in prioritise(grid, dec.subregions_).cells], repeat)
        tables = [ReachTable(grid, m) for m in pri.cells]
        out["end + viability tables"] = best_of(lambda: Fleet(grid, grid.vehicles, T), repeat)
        fleet = Fleet(grid, grid.vehicles, T)
        mats = transfer_matrices(grid, grid.vehicles, tables, pri.cells, fleet.end_tables)
        out["allocation"] = best_of(lambda: Allocator((0.7, 0.3)).fit(*mats, pri.L), repeat)
        planner = GMMRHCPlanner()
        runs = []
        run = Fleet.run

        def timed_run(self, *a, **kw):               # Fleet.run of the plan, timed on its own
            t0 = time.process_time()
            try:
                return run(self, *a, **kw)
            finally:
                runs.append(time.process_time() - t0)

        Fleet.run = timed_run
        try:
            out["whole plan (set-up + stepping)"] = best_of(
                lambda: planner.plan(grid, grid.vehicles, T, np.random.default_rng(0)), repeat)
        finally:
            Fleet.run = run
        out["RHC stepping (Fleet.run)"] = min(runs)
        out["certified bound"] = best_of(lambda: certified_bound(grid, T), repeat)
    out["make_plan total (incl. grid, bound, check)"] = best_of(lambda: make_plan(sc, method="gmm-rhc", steps=T), repeat)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=ROOT, help="missionplan checkout to profile (default: this one)")
    ap.add_argument("--configs", default="50,3,500;200,20,2000", help="cells,UAVs,T;... (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(args.root.resolve()))
    import missionplan

    print(f"\n## gmm-rhc stage CPU ms (best of {args.repeat}; {Path(missionplan.__file__).parent})\n")
    configs = [tuple(int(v) for v in c.split(",")) for c in args.configs.split(";")]
    rows = {}
    for cfg in configs:
        for k, v in profile(*cfg, args.repeat).items():
            rows.setdefault(k, []).append(v)
    print("| stage | " + " | ".join(f"{c}x{c}, {n} UAVs, T={t}" for c, n, t in configs) + " |")
    print("|---|" + "---:|" * len(configs))
    for k, vals in rows.items():
        print(f"| {k} | " + " | ".join(f"{v * 1000:.1f}" for v in vals) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
