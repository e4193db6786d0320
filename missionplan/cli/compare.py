"""``missionplan compare SCENARIO... -o OUTDIR``: the paper's comparison study (issue 3, "Study")."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from missionplan.study.compare import DEFAULT_STEPS, SchedulerError, Study, write_outputs

NAME = "compare"
HELP = "compare planning methods over scenarios (Table 2, Fig. 8, 9, 11, 12) on a local pool or Dask"


def _numbers(kind: type):
    def parse(text: str) -> tuple:
        try:
            vals = tuple(kind(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
        if not vals:
            raise argparse.ArgumentTypeError("empty list")
        return vals
    return parse


def _names(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``missionplan compare``."""
    parser.add_argument("scenarios", metavar="SCENARIO", nargs="*", type=Path, help="scenario TOML files")
    parser.add_argument("-o", "--out", metavar="OUTDIR", type=Path, required=True, help="folder for table and plots")
    parser.add_argument("--methods", type=_names, default=None,
                        help="comma-separated planner names (default: every registered method)")
    parser.add_argument("--steps", type=_numbers(int), default=DEFAULT_STEPS,
                        help="comma-separated horizons T (default 100,300,500,700)")
    parser.add_argument("--random", type=int, default=0, metavar="N", help="add N generated random scenarios")
    parser.add_argument("--like-paper-2", type=int, default=0, metavar="N",
                        help="add N generated scenarios of the paper-2 preset")
    parser.add_argument("--seed", type=int, default=1, help="seed of the first generated scenario (default 1)")
    parser.add_argument("--cells", type=int, default=50, help="grid side of generated scenarios (default 50)")
    parser.add_argument("--vehicles", type=int, default=3, help="UAVs in generated scenarios (default 3)")
    parser.add_argument("--gs", type=_numbers(float), default=(), help="sweep g_s, e.g. 0.95,0.5,0.2 (Fig. 8)")
    parser.add_argument("--fov", type=_numbers(float), default=(), help="sweep R_s in m, e.g. 50,100,150,200 (Fig. 9)")
    parser.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on this Dask distributed scheduler instead of a local pool")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    """Load and generate the scenarios, run the study, write table + plots; 1 when runs failed."""
    from missionplan.core.errors import CommandError
    from missionplan.study.generate import generate_scenario
    from missionplan.planning.make import available_methods
    from missionplan.core.scenario import load_scenario

    if args.out.exists() and not args.out.is_dir():
        raise CommandError(f"-o {args.out}: exists and is not a folder", 2)
    scenarios = [load_scenario(p) for p in args.scenarios]
    named = [s.name for s in scenarios]
    scenarios += [generate_scenario(args.seed + i, cells=args.cells, vehicles=args.vehicles)
                  for i in range(max(0, args.random))]
    scenarios += [generate_scenario(args.seed + i, cells=args.cells, vehicles=args.vehicles, like="paper-2")
                  for i in range(max(0, args.like_paper_2))]
    if not scenarios:
        raise CommandError("no scenarios: give SCENARIO files, --random N or --like-paper-2 N", 2)
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise CommandError(f"scenario names must differ, got {names}", 2)
    known = available_methods()
    methods = args.methods or tuple(known)
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise CommandError(f"unknown method(s) {', '.join(unknown)} (known: {', '.join(known)})", 2)
    if any(t < 1 for t in args.steps):
        raise CommandError(f"--steps must be >= 1, got {list(args.steps)}", 2)
    study = Study(methods, steps=args.steps, gs=args.gs, fov=args.fov, workers=args.workers,
                  scheduler=args.scheduler, progress=not args.no_progress)
    where = args.scheduler or f"local pool ({args.workers or 'all'} workers)"
    print(f"compare: {len(scenarios)} scenario(s) x {len(methods)} method(s): "
          f"{len(study.make_runs(scenarios))} runs on {where}", file=sys.stderr)
    try:
        study.run(scenarios)
    except SchedulerError as exc:
        raise CommandError(f"--scheduler: {exc}", 2) from None
    note = f"\n{len(study.records_)} runs in {study.wall_s_:.1f} s wall time on {where}.\n"
    paths = write_outputs(args.out, study.records_, fig11_scenarios=named, extra_markdown=note)
    sys.stdout.write((args.out / "table.md").read_text())
    print(f"compare: wrote {', '.join(p.name for p in paths)} to {args.out}", file=sys.stderr)
    for r in study.failed_[:5]:
        print(f"compare: failed: {r.scenario} {r.method} T={r.steps}: {r.error}", file=sys.stderr)
    return 1 if study.failed_ else 0
