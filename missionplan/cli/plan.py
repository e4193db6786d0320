"""``missionplan plan SCENARIO -o PLAN.json``: plan a search (spec: Plan; issue 2, "CLI")."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from missionplan.planning.make import available_methods, make_plan
from missionplan.core.scenario import load_scenario

NAME = "plan"
HELP = "plan search paths for a scenario (GMM-RHC by default) and write the plan JSON"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``missionplan plan``."""
    parser.add_argument("scenario", metavar="SCENARIO", type=Path, help="scenario TOML file")
    parser.add_argument("-o", "--out", metavar="PLAN.json", type=Path, required=True, help="plan JSON to write")
    parser.add_argument("--method", default=None,
                        help="planner (default: the scenario's [planner].method, else 'best', missionplan's improved "
                             "planner; 'gmm-rhc' is the paper's); one of "
                             + ", ".join(available_methods()))
    parser.add_argument("--steps", type=int, default=None, metavar="T", help="override flight.steps")
    parser.add_argument("--seed", type=int, default=None, metavar="S", help="override the scenario's seed")
    parser.add_argument("--plot", type=Path, default=None, metavar="PLOT.png",
                        help="also write a figure like the paper's Fig. 5")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("--export", type=Path, default=None, metavar="OUTDIR",
                        help="also export the mission set, as `missionplan export` (options below)")
    from missionplan.cli.export import add_options

    add_options(parser.add_argument_group("export options (with --export)"))


class _Progress:
    """Progress lines on stderr, at most one every ``every`` seconds."""

    def __init__(self, quiet: bool, every: float = 1.0):
        self.quiet, self.every, self.last = quiet, every, time.monotonic()

    def __call__(self, fraction: float, message: str) -> None:
        now = time.monotonic()
        if not self.quiet and now - self.last >= self.every:
            self.last = now
            print(f"  {fraction * 100:5.1f} %  {message}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Load, plan, write the JSON (atomically) and optionally the figure."""
    scen = load_scenario(args.scenario)
    if args.export is not None:
        from missionplan.cli.export import options_from_args

        export_options = options_from_args(args)  # bad export options fail before planning
    if args.steps is not None and args.steps < 1:
        from missionplan.core.errors import InputError

        raise InputError(None, "--steps", f"must be >= 1, got {args.steps}")
    from missionplan.world.grid import Grid

    grid = Grid.from_scenario(scen)
    try:
        plan = make_plan(scen, method=args.method, steps=args.steps, seed=args.seed,
                         progress=_Progress(args.quiet), grid=grid)
    except RuntimeError as exc:          # no collision-free joint move found (Eq. 14): exit 1, one line
        from missionplan.core.errors import CommandError

        raise CommandError(f"{args.scenario}: planning failed: {exc}", 1) from None
    plan.save(args.out)
    if args.export is not None:
        from missionplan.export.missionset import export_mission_set
        from missionplan.cli.export import summary

        ms = export_mission_set(plan, scen, args.export, export_options, plan_path=args.out)
        if not args.quiet:
            print(f"{args.export}/: mission set written\n{summary(ms)}", file=sys.stderr)
    if not args.quiet:
        print(f"{args.out}: {plan.method}, {len(plan.vehicles)} vehicles, T = {plan.steps}, payoff "
              f"{plan.payoff:.4f}, ideal {plan.ideal_payoff:.4f}, efficiency {plan.efficiency * 100:.1f} %, "
              f"{plan.runtime_s:.2f} s", file=sys.stderr)
    if args.plot is not None:
        from missionplan.planning.figure import plot_plan

        plot_plan(plan, grid, args.plot)
        if not args.quiet:
            print(f"{args.plot}: figure written", file=sys.stderr)
    return 0
