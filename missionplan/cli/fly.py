"""``missionplan fly MISSIONDIR --connect ID=URL ...``: upload, start, monitor, keep time, report (issue 6 part 7).

Uploads and verifies every vehicle's mission, sets the exporter's recommended
navigation parameters, arms and starts the vehicles together, shows a live
view on stderr while it keeps the plan's clock (``--timekeeping``), records a
``.tlog`` and writes the flight report JSON with its PNGs
(:func:`missionplan.flight.fly.fly_mission_set`). Exit 0 when every mission was verified
and every vehicle finished its search, 1 when the flight ran but did not,
2 on bad input.
"""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "fly"
HELP = "upload a mission set, start the vehicles together, monitor and keep time, write the flight report"


def add_arguments(parser) -> None:
    from missionplan.cli.upload import add_link_arguments
    from sitl.gcs.timekeeping import MODES

    parser.add_argument("missiondir", help="mission set directory (missions.json + vehicle-<id>.plan)")
    add_link_arguments(parser)
    parser.add_argument("--report", metavar="OUT.json",
                        help="flight report JSON (PNGs beside it); default MISSIONDIR/flight-report.json")
    parser.add_argument("--tlog", metavar="FILE", help="telemetry log to record (default: beside the report)")
    parser.add_argument("--timekeeping", choices=MODES, default="speed",
                        help="keep the plan's clock: speed (closed-loop DO_CHANGE_SPEED, default), "
                             "guided (follow the timed trajectory in GUIDED), none")
    parser.add_argument("--clock", choices=("plan", "mission"), default="plan",
                        help="the schedule kept and judged: plan (default: cell k at k x step, whatever the "
                             "mission's --timing) or mission (the exporter's timeline)")
    parser.add_argument("--no-verify", action="store_true", help="do not download the missions back to compare")
    parser.add_argument("--no-upload", action="store_true", help="the vehicles already hold the missions")
    parser.add_argument("--no-nav-params", action="store_true",
                        help="do not set the recommended navigation parameters (WPNAV_*, ANGLE_MAX)")
    parser.add_argument("--no-plots", action="store_true", help="write the report JSON only")
    parser.add_argument("--no-view", action="store_true", help="no live view on stderr")
    parser.add_argument("--timeout", type=float, metavar="S", help="give up after S host seconds of flight")
    parser.add_argument("--arm-timeout", type=float, default=None, metavar="S",
                        help="keep retrying to arm for S host seconds (EKF warm-up; default 90)")
    parser.add_argument("--scenario", metavar="TOML", help="scenario to judge against (default: the mission set's)")
    parser.add_argument("--replan", action="store_true",
                        help="when a vehicle is lost, re-plan the rest of the search for the others and upload "
                             "their new missions in flight (paper Sect. 3.5)")
    parser.add_argument("--obstacles", metavar="FILE",
                        help="TOML of [[buildings]] (as in the scenario) that appear during the flight: the "
                             "vehicles re-plan around them")
    parser.add_argument("--obstacles-at", type=float, default=0.0, metavar="S",
                        help="search time (s) at which --obstacles appear (default 0: at the search start)")


def run(args) -> int:
    from missionplan.core.errors import CommandError
    from missionplan.cli.upload import parse_connect
    from missionplan.core.errors import InputError
    from missionplan.core.scenario import load_scenario
    from missionplan.flight.fly import FlightError, FlyOptions, fly_mission_set
    from sitl.mavlink.signing import load_signing_key
    from sitl.gcs.fleet_start import ARM_TIMEOUT_S

    conns = parse_connect(args.connect)
    if args.retries < 0:
        raise InputError(None, "--retries", "must be >= 0")
    if args.timeout is not None and not args.timeout > 0:
        raise InputError(None, "--timeout", f"must be > 0 seconds, got {args.timeout!r}")
    key = load_signing_key(args.signing_key) if args.signing_key else None
    report = Path(args.report) if args.report else Path(args.missiondir) / "flight-report.json"
    tlog = Path(args.tlog) if args.tlog else report.with_suffix(".tlog")
    scen = load_scenario(args.scenario) if args.scenario else None
    obstacles = ()
    if args.obstacles:
        from missionplan.flight.remaining import load_obstacles

        if not args.obstacles_at >= 0:
            raise InputError(None, "--obstacles-at", f"must be >= 0 seconds, got {args.obstacles_at!r}")
        obstacles = ((float(args.obstacles_at), load_obstacles(args.obstacles)),)
    opts = FlyOptions(timekeeping=args.timekeeping, clock=args.clock, verify=not args.no_verify, upload=not args.no_upload,
                      set_nav_params=not args.no_nav_params, retries=args.retries, pipeline=args.pipeline, report=report,
                      plots=not args.no_plots, tlog=tlog, live_view=not args.no_view,
                      arm_timeout_s=args.arm_timeout if args.arm_timeout is not None else ARM_TIMEOUT_S,
                      vehicle_wait_s=args.wait, timeout_s=args.timeout, signing_key=key,
                      replan=args.replan, obstacles=obstacles)

    def say(text: str) -> None:
        print(f"missionplan fly: {text}", file=sys.stderr, flush=True)

    try:
        rep = fly_mission_set(args.missiondir, conns, opts, progress=say, scenario=scen)
    except FlightError as exc:
        raise CommandError(str(exc), 1) from None
    s = rep.summary()
    lines = [
        f"payoff planned {s['planned_payoff']}, flown on the plan's clock {s['flown_payoff_clock']} "
        f"(ratio {s['payoff_ratio_clock']}), along the path {s['flown_payoff_path']} (ratio {s['payoff_ratio_path']})",
        f"arrival spread {s['arrival_spread_s']} s, max lateness {s['max_lateness_s']} s, "
        f"min separation flown {s['min_separation_flown_m']} m / planned {s['min_separation_planned_m']} m",
        f"fence incursions {s['fence_incursions']}, no-fly incursions {s['nofly_incursions']}, "
        f"lost {s['vehicles_lost'] or 'none'}, verified {s['verified']}, completed {s['completed']}",
    ]
    for ev in rep.extra.get("replan", []):
        if "payoff_with" in ev:
            lines.append(f"re-planned ({ev['reason']}) at step {ev.get('splice_step')}: payoff "
                         f"{ev['payoff_without']:.4f} without, {ev['payoff_with']:.4f} with"
                         + ("" if ev.get("ok") else f" [{ev.get('error', 'upload failed')}]"))
        else:
            lines.append(f"re-planning ({ev['reason']}) failed: {ev.get('error')}")
    for ln in lines:
        print(ln)
    return 0 if (rep.verified and rep.completed) else 1
