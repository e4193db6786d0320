"""``missionplan demo [SCENARIO] [-o OUTDIR] [--speedup 50 (10 on SITL)] [--sim builtin|ardupilot]`` (issue 7).

Plans the scenario (default ``missions/paper-scenario-1.toml``), exports the
missions, starts one simulated autopilot per vehicle, uploads and verifies,
starts them together, monitors with the live view, writes the flight report
and plots into OUTDIR and prints a short summary. Exit code 0 only when every
flight was verified.
"""

from __future__ import annotations

import sys

from missionplan.flight.demo import ARDUPILOT_SPEEDUP, DEFAULT_SPEEDUP, DemoOptions, run_demo

NAME = "demo"
HELP = "the main job: plan, export, fly on simulated autopilots, report"


def add_arguments(parser) -> None:
    parser.add_argument("scenario", nargs="?", default=None, help="scenario TOML (default missions/paper-scenario-1.toml)")
    parser.add_argument("-o", "--outdir", default="demo-out", help="output folder (default demo-out)")
    parser.add_argument("--speedup", type=float, default=None,
                        help=f"simulation speedup (default {DEFAULT_SPEEDUP:g}; {ARDUPILOT_SPEEDUP:g} with --sim ardupilot)")
    parser.add_argument("--sim", choices=("builtin", "ardupilot"), default="builtin",
                        help="built-in simulated autopilots (default) or ArduPilot SITL")
    parser.add_argument("--ardupilot", default=None, metavar="PATH", help="arducopter binary (or $ARDUPILOT_SITL)")
    parser.add_argument("--defaults", default=None, metavar="PARMFILE", help="SITL parameter file (or $ARDUPILOT_DEFAULTS)")
    parser.add_argument("--method", default="gmm-rhc", help="planning method (default gmm-rhc, the paper's)")
    parser.add_argument("--steps", type=int, default=None, help="plan T steps instead of the scenario's")
    parser.add_argument("--timekeeping", choices=("none", "speed", "guided"), default="speed",
                        help="in-flight time keeping (default speed)")
    parser.add_argument("--timing", choices=("arrival", "per-step"), default="arrival",
                        help="mission timing (default arrival: one speed per vehicle, the in-flight time keeper "
                             "sets each leg's speed; per-step puts a DO_CHANGE_SPEED at every speed change)")
    parser.add_argument("--no-live", action="store_true", help="no live view (plain progress lines)")


def run(args) -> int:
    def say(text: str) -> None:
        print(f"[demo] {text}", file=sys.stderr, flush=True)

    if args.speedup is None:
        args.speedup = ARDUPILOT_SPEEDUP if args.sim == "ardupilot" else DEFAULT_SPEEDUP
    if args.speedup <= 0:
        from missionplan.core.errors import InputError

        raise InputError(None, "--speedup", f"must be positive, got {args.speedup:g}")
    opts = DemoOptions(method=args.method, steps=args.steps, speedup=args.speedup, sim=args.sim,
                       timekeeping=args.timekeeping, timing=args.timing, live_view=not args.no_live and sys.stderr.isatty(),
                       ardupilot=args.ardupilot, ardupilot_defaults=args.defaults)
    result = run_demo(args.scenario, args.outdir, opts, progress=say)
    s = result.summary
    print(f"\nmissionplan demo: {'OK' if result.ok else 'NOT VERIFIED'} in {result.elapsed_s:.0f} s")
    for key, value in s.items():
        print(f"  {key:28s} {value}")
    print(f"  files written ({len(result.files)}) in {args.outdir}:")
    for p in result.files:
        print(f"    {p}")
    return 0 if result.ok else 1
