#!/usr/bin/env python3
"""Reproduce the paper's comparison study (Sect. 4.2-4.4: Table 2, Fig. 8, 9, 11, 12) into missions/study/.

Scenarios: missions/paper-scenario-2.toml (the paper's scenario 2), one generated
``--like paper-2`` preset and 20 generated random scenarios (50 x 50 cells, 3 UAVs).
Methods: gmm-rhc and the five baselines, with the ideal paths as the bound (and
missionplan's ``best`` planner when registered), at T = 100, 300, 500, 700. Sensor sweeps (g_s = 0.95, 0.5, 0.2; R_s = 50..200 m) on
paper-scenario-2 at T = 100. Prints the tables and the wall time.

    python tools/run_study.py                    # the full study, local pool
    python tools/run_study.py --scheduler tcp://HOST:8786
    python tools/run_study.py --random 3 --steps 100,300 --out /tmp/study   # a quick look
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missionplan.study import figures  # noqa: E402
from missionplan.core.fileio import atomic_savefig, atomic_write_text  # noqa: E402
from missionplan.study.generate import generate_scenario  # noqa: E402
from missionplan.core.scenario import load_scenario  # noqa: E402
from missionplan.study.compare import Study
from missionplan.study.records import SWEEP_BASE, efficiency_table, records_csv, summarise, table_csv, table_markdown

METHODS = ("gmm-rhc", "rhc", "voronoi-rhc", "hill-climbing", "zamboni", "random", "ideal")
"""The paper's six methods and the ideal bound; ``best`` (missionplan's improved planner, not a
paper method) is added when it is registered."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "missions" / "study")
    ap.add_argument("--random", type=int, default=20, help="number of random scenarios (default 20)")
    ap.add_argument("--steps", default="100,300,500,700")
    from missionplan.planning.make import available_methods

    default = METHODS + (("best",) if "best" in available_methods() else ())
    ap.add_argument("--methods", default=",".join(default))
    ap.add_argument("--sweep-steps", type=int, default=100,
                    help="T of the sensor sweeps (default 100: at larger T wide looks find nearly everything)")
    ap.add_argument("--gs", default="0.95,0.5,0.2")
    ap.add_argument("--fov", default="50,100,150,200")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    args = ap.parse_args(argv)

    steps = tuple(int(t) for t in args.steps.split(","))
    methods = tuple(m for m in args.methods.split(",") if m)
    paper2 = load_scenario(ROOT / "missions" / "paper-scenario-2.toml")
    preset = generate_scenario(1, like="paper-2")
    randoms = [generate_scenario(seed) for seed in range(1, args.random + 1)]
    scenarios = [paper2, preset] + randoms
    kw = dict(workers=args.workers, scheduler=args.scheduler)

    t0 = time.monotonic()
    main_study = Study(methods, steps=steps, **kw).run(scenarios)
    t_main = time.monotonic() - t0
    sweep = Study(methods, steps=(args.sweep_steps,), gs=[float(g) for g in args.gs.split(",") if g],
                  fov=[float(r) for r in args.fov.split(",") if r], base=False, **kw).run([paper2])
    t_sweep = time.monotonic() - t0 - t_main

    recs = main_study.records_
    sets = {
        "paper-scenario-2": [r for r in recs if r.scenario == paper2.name],
        "paper2-like preset": [r for r in recs if r.scenario == preset.name],
        f"{len(randoms)} random": [r for r in recs if r.scenario not in (paper2.name, preset.name)],
    }
    where = args.scheduler or f"a local pool of {args.workers or os.cpu_count()} processes"
    md = ["# Comparison study (paper Sect. 4.2-4.4)", "",
          f"Produced by `python tools/run_study.py` on {where}: "
          f"{len(recs)} method runs in {t_main:.0f} s wall time, {len(sweep.records_)} sweep runs in "
          f"{t_sweep:.0f} s. Efficiency = payoff / ideal payoff (Eq. 8, 10); time = planning time of one "
          "plan (one process, while the pool ran others).", ""]
    rows_all = []
    for title, rs in sets.items():
        rows = summarise(rs)
        rows_all += [dict(r, set=title) for r in rows]
        md += [f"## {title}", "", table_markdown(rows)]
    srows = summarise(sweep.records_)
    rows_all += [dict(r, set="paper-scenario-2 sweeps") for r in srows]
    md += ["## Sensor sweeps on paper-scenario-2 (Fig. 8, 9)", "", table_markdown(srows)]
    compact = ["Efficiency (%) of the comparison study (`python tools/run_study.py`, "
               f"{len(recs)} runs in {t_main:.0f} s on {where}):", "",
               "paper-scenario-2 (cf. the paper's Table 2):", "",
               efficiency_table(summarise(sets["paper-scenario-2"])),
               f"{len(randoms)} random scenarios, mean ± std:", "",
               efficiency_table(summarise(sets[f"{len(randoms)} random"]))]
    atomic_write_text(args.out / "summary.md", "\n".join(compact))
    md += ["Figures: `fig11-paper-scenario-2.png` (Fig. 11), `fig11-random.png` (mean over the random "
           "scenarios), `fig12.png` (efficiency per random test, Fig. 12), `fig8.png` (g_s), `fig9.png` (R_s).", ""]
    out = args.out
    text = "\n".join(md)
    atomic_write_text(out / "table.md", text)
    atomic_write_text(out / "table.csv", table_csv(rows_all, extra_fields=("set",)))
    atomic_write_text(out / "records.csv", records_csv(recs + sweep.records_))
    t_max = max(steps)
    atomic_savefig(figures.payoff_versus_time(recs, t_max, scenario=paper2.name), out / "fig11-paper-scenario-2.png",
                   dpi=110)
    rand = sets[f"{len(randoms)} random"]
    if rand:
        atomic_savefig(figures.payoff_versus_time(rand, t_max), out / "fig11-random.png", dpi=110)
        atomic_savefig(figures.efficiency_per_test([r for r in rand if r.sweep == SWEEP_BASE]),
                       out / "fig12.png", dpi=110)
    atomic_savefig(figures.sensor_sweep(sweep.records_, "gs"), out / "fig8.png", dpi=110)
    atomic_savefig(figures.sensor_sweep(sweep.records_, "fov"), out / "fig9.png", dpi=110)
    print(text)
    failed = main_study.failed_ + sweep.failed_
    for r in failed[:10]:
        print(f"FAILED {r.scenario} {r.method} T={r.steps} gs={r.detection_probability} fov={r.fov_radius_m}: "
              f"{r.error}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
