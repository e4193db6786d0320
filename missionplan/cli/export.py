"""``missionplan export PLAN.json --scenario S -o OUTDIR``: plan -> mission set directory (issue 4).

Writes missions.json, plan.json, vehicle-<id>.plan (QGroundControl),
vehicle-<id>.waypoints (Mission Planner) and search.geojson; see
:mod:`missionplan.export.missionset` for the format.
"""

from __future__ import annotations

import argparse
import datetime
import sys

from missionplan.export.build import DEFAULT_MAX_ITEMS, FINISHES, VEHICLE_TYPES, MissionOptions, parse_start_at
from missionplan.export.missionset import export_mission_set
from missionplan.export.timing import TIMINGS
from missionplan.core.plan import Plan
from missionplan.core.scenario import load_scenario

NAME = "export"
HELP = "turn a plan into MAVLink missions, geofences and GCS files (QGC .plan, .waypoints, GeoJSON)"


def add_options(p: argparse.ArgumentParser) -> None:
    """The mission options shared by ``export`` and ``plan --export``."""
    p.add_argument("--timing", choices=TIMINGS, default="per-step",
                   help="per-step: leg speeds keep every step's time (default); arrival: one speed per vehicle")
    p.add_argument("--finish", choices=FINISHES, default="land", help="after the end cell (default land)")
    p.add_argument("--vehicle", choices=VEHICLE_TYPES, default="copter", help="vehicle type (default copter)")
    p.add_argument("--max-speed", type=float, default=None, metavar="M_S",
                   help="vehicle speed limit in m/s (default 15 copter, 22 plane)")
    p.add_argument("--start-at", default=None, metavar="HH:MM:SS",
                   help="start the search at this UTC time of day (NAV_DELAY) instead of a computed hold")
    p.add_argument("--max-items", type=int, default=DEFAULT_MAX_ITEMS, metavar="N",
                   help=f"autopilot mission item limit, home included (default {DEFAULT_MAX_ITEMS})")
    p.add_argument("--corner-loss", default="0", metavar="S|auto",
                   help="corner compensation: seconds lost per turn, or 'auto': the vehicle model's fitted "
                        "corner model (copter: ArduCopter SITL, tuned nav); default 0 = none")
    p.add_argument("--fence-margin", type=float, default=None, metavar="M",
                   help="inclusion fence margin (m; default 50 around the grid, 0 on a scenario's [area] boundary)")
    p.add_argument("--fence-storage", type=int, default=None, metavar="BYTES",
                   help="the autopilot's fence storage; zones are merged to fit it (default ArduPilot's: 560 bytes "
                        "copter, 672 plane, on boards with 16 KB of storage)")
    p.add_argument("--building-margin", type=float, default=10.0, metavar="M",
                   help="safety margin around tall buildings (m)")
    p.add_argument("--strict", action="store_true",
                   help="refuse plans whose segments enter a tall building or bring two vehicles within 0.8 cell")


def options_from_args(args: argparse.Namespace) -> MissionOptions:
    """MissionOptions from parsed arguments (see :func:`add_options`)."""
    from missionplan.core.errors import InputError

    loss = str(args.corner_loss).strip().lower()
    if loss == "auto":
        corner = None
    else:
        try:
            corner = float(loss)
        except ValueError:
            raise InputError(None, "--corner-loss", f"must be seconds or 'auto', got {args.corner_loss!r}") from None
    return MissionOptions(timing=args.timing, finish=args.finish, vehicle_type=args.vehicle,
                          max_speed_m_s=args.max_speed, start_at=args.start_at, max_items=args.max_items,
                          corner_loss_s=corner, fence_margin_m=args.fence_margin,
                          fence_storage_bytes=args.fence_storage,
                          building_margin_m=args.building_margin, strict=args.strict)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("plan", metavar="PLAN.json", help="plan file (contract: scenario-and-plan.md)")
    p.add_argument("--scenario", required=True, metavar="S.toml", help="the scenario the plan was made for")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="mission set directory to write")
    add_options(p)


def summary(ms) -> str:
    """One line per vehicle: items, legs, speeds, predicted arrival; plus spread and warnings."""
    lines = []
    for v in ms.vehicles:
        m = v.meta
        arr = m.get("arrival_mission_s")
        lines.append(f"vehicle {v.vehicle_id}: {len(v.mission)} mission items ({m.get('legs')} legs, "
                     f"{m.get('speed_changes')} speed changes), {len(v.fence)} fence, {len(v.rally)} rally; "
                     f"speeds {m.get('leg_speed_min_m_s')}-{m.get('leg_speed_max_m_s')} m/s, "
                     f"max lateral {m.get('max_lateral_accel_m_s2')} m/s^2; arrival "
                     + (f"{arr:.1f} s after start" if arr is not None else f"{m.get('arrival_s'):.1f} s after "
                        f"{ms.search_start_utc} UTC"))
    sep = ms.min_separation_m
    lines.append(f"predicted arrival spread {ms.arrival_spread_s:.2f} s (step {ms.step_s:g} s)"
                 + (f"; closest approach of two vehicles {sep:.1f} m" if sep is not None else ""))
    lines.extend(f"warning: {w}" for w in ms.warnings)
    return "\n".join(lines)


def start_at_lead_s(start_at: str, now_utc: datetime.datetime | None = None) -> float:
    """Seconds from ``now_utc`` (default: now) until the next ``HH:MM:SS`` UTC (NAV_DELAY waits for it)."""
    now = now_utc or datetime.datetime.now(datetime.timezone.utc)
    h, m, sec = parse_start_at(start_at)
    target = now.replace(hour=h, minute=m, second=sec, microsecond=0)
    if target < now:
        target += datetime.timedelta(days=1)
    return (target - now).total_seconds()


def run(args: argparse.Namespace) -> int:
    options = options_from_args(args)
    scenario = load_scenario(args.scenario)
    plan = Plan.load(args.plan)
    ms = export_mission_set(plan, scenario, args.output, options, plan_path=args.plan)
    print(f"wrote {ms.directory}/ ({len(ms.vehicles)} vehicles)")
    print(summary(ms))
    if options.start_at:
        lead = start_at_lead_s(options.start_at)
        print(f"the search starts at {options.start_at} UTC, {lead / 60:.1f} min from now: start the missions "
              "early enough for every vehicle to reach its start cell by then")
    sys.stdout.flush()
    return 0
