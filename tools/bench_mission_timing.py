#!/usr/bin/env python3
"""How well do exported missions keep the plan's clock? (issues 4 and 10, conversion side)

1. Fits the per-leg time loss of the recorded ArduCopter SITL flights
   (tests/data: grid-flight-mission-v1.waypoints flown with
   default and tuned navigation parameters) by leg class, the data behind
   ``missionplan.export.timing.ARDUCOPTER_TUNED``.
2. For a plan of a paper scenario, exports the mission variants (per-step,
   per-step + corner compensation, arrival, arrival + compensation) and
   prints item counts, the predicted lateness under the fitted corner model
   and the timeline's gap to the plan's clock.
3. Flies each variant in the simulated autopilot's navigator
   (``sitl.vehicle.navigator``, offline, no sockets) with the recommended
   navigation parameters and prints the flown lateness at the end cell,
   its largest value along the search, and the arrival spread.

Usage::

    python tools/bench_mission_timing.py [--scenario missions/paper-scenario-1.toml] [--no-fly] [--dt 0.1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missionplan.export import timing as tm  # noqa: E402
from missionplan.export.build import MissionBuilder, MissionOptions  # noqa: E402
from missionplan.export.formats import read_wpl  # noqa: E402
from missionplan.world.geodesy import GEOD  # noqa: E402
from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_WAYPOINT  # noqa: E402
from missionplan.planning.make import make_plan  # noqa: E402
from missionplan.core.scenario import load_scenario  # noqa: E402

DATA = ROOT / "tests" / "data" / "arducopter-grid-flight"   # the recorded ArduCopter SITL grid flights


def leg_losses(tlog: Path, wpl: Path) -> np.ndarray:
    """Rows (moves, diagonal, speed rise m/s, loss s) of every search leg flown in ``tlog``."""
    from pymavlink import mavutil

    items = read_wpl(wpl)
    conn = mavutil.mavlink_connection(str(tlog))
    first_current: dict[int, int] = {}
    tb = None
    while True:
        msg = conn.recv_match(type=["MISSION_CURRENT", "GLOBAL_POSITION_INT"])
        if msg is None:
            break
        if msg.get_type() == "GLOBAL_POSITION_INT":
            tb = msg.time_boot_ms
        elif tb is not None:
            first_current.setdefault(msg.seq, tb)
    nav = [s for s, it in enumerate(items) if it.command == CMD_NAV_WAYPOINT and s > 0]
    speed, v = {}, None
    for s, it in enumerate(items):
        if it.command == CMD_DO_CHANGE_SPEED:
            v = it.param2
        speed[s] = v
    rows = []
    for a, b, c in zip(nav[:-2], nav[1:-1], nav[2:]):
        if not {a, b, c} <= set(first_current) or a <= 2:
            continue
        dur = (first_current[c] - first_current[b]) / 1000.0  # flown while MISSION_CURRENT is b
        A, B = items[a], items[b]
        _, _, length = GEOD.inv(A.lon, A.lat, B.lon, B.lat)
        v_leg, v_prev = speed[b - 1], speed[a - 1]
        diag = abs(length / 70.7107 - round(length / 70.7107)) < 0.03 and round(length / 70.7107) > 0 and \
            abs(length / 50 - round(length / 50)) > 0.03
        moves = round(length / (70.7107 if diag else 50.0))
        rows.append((moves, diag, max(v_leg - v_prev, 0.0), dur - length / v_leg))
    return np.array(rows, dtype=float)


def fit_table() -> None:
    wpl = ROOT / "tests" / "data" / "grid-flight-mission-v1.waypoints"
    print("## 1. Loss per leg in the recorded ArduCopter SITL flights (s, flown - planned)\n")
    print("| flight | leg | moves | n | mean | sd | mean / speed rise (s per m/s) |")
    print("|---|---|---|---|---|---|---|")
    for name in ("flight-v1-default-nav.tlog", "flight-v1-tuned-nav.tlog"):
        path = DATA / name
        if not path.is_file():
            print(f"| {name} | (missing) |||||")
            continue
        rows = leg_losses(path, wpl)
        for diag in (0, 1):
            for mv in (1, 2, 3):
                sel = (rows[:, 1] == diag) & (np.minimum(rows[:, 0], 3) == mv)
                if not sel.any():
                    continue
                rise = rows[sel, 2].mean()
                per = f"{rows[sel, 3].mean() / rise:.3f}" if rise > 0 else "-"
                print(f"| {name.split('-')[2]} | {'diagonal' if diag else 'orthogonal'} | {mv}{'+' if mv == 3 else ''} "
                      f"| {int(sel.sum())} | {rows[sel, 3].mean():.3f} | {rows[sel, 3].std():.3f} | {per} |")
        print(f"| {name.split('-')[2]} | all | | {len(rows)} | {rows[:, 3].mean():.3f} | | total {rows[:, 3].sum():.1f} s |")
    m = tm.ARDUCOPTER_TUNED
    print(f"\nARDUCOPTER_TUNED: base {m.base_s} s, rise {m.rise_s_per_m_s} s per m/s (1, 2, 3+ moves)\n")


VARIANTS = {
    "per-step": MissionOptions(),
    "per-step + corners": MissionOptions(corner_loss_s=None),
    "arrival": MissionOptions(timing="arrival"),
    "arrival + corners": MissionOptions(timing="arrival", corner_loss_s=None),
}


def fly_one(vm, dt: float, t_max: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Fly ``vm`` in the simulated navigator; (search start s, search waypoint seqs, their completion times)."""
    from sitl.vehicle.navigator import Navigator
    from sitl.vehicle.params import Params

    class Events:
        def reached(self, seq):
            pass

        def text(self, msg, severity=6):
            pass

        def current(self, seq):
            pass

        def landed(self):
            pass

    params = Params("copter", {k: v for k, v in vm.meta["nav_params"].items()})
    home = vm.mission[0]
    nav = Navigator("copter", params, (home.lat, home.lon, home.z), Events(), clock_utc=lambda: 0.0)
    nav.set_items(vm.mission)
    nav.arm()
    nav.set_mode("GUIDED")
    nav.start_mission()
    done: dict[int, float] = {}
    prev = nav.current
    first, last = vm.search_seq
    while nav.t < t_max and last not in done:
        nav.step(dt)
        if nav.current != prev:
            for s in range(prev, nav.current):
                done.setdefault(s, nav.t)
            prev = nav.current
    seqs = np.array([s for s in range(first, last + 1) if vm.mission[s].is_nav and vm.timeline_s[s] is not None])
    t = np.array([done.get(int(s), np.nan) for s in seqs])
    return done.get(first, np.nan), seqs, t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "missions" / "paper-scenario-1.toml")
    ap.add_argument("--no-fly", action="store_true", help="skip part 3 (the simulated flights)")
    ap.add_argument("--no-fit", action="store_true", help="skip part 1 (the tlog fit)")
    ap.add_argument("--dt", type=float, default=0.1, help="simulation step (s)")
    args = ap.parse_args(argv)
    if not args.no_fit:
        fit_table()
    sc = load_scenario(args.scenario)
    plan = make_plan(sc)
    step = sc.step_s
    print(f"## 2. {sc.name}: {plan.method}, T = {plan.steps}, step {step:g} s (predicted, fitted corner model)\n")
    print("| variant | vehicle | items | speed changes | speeds m/s | timeline vs plan clock, max s | "
          "predicted lateness end / max s |")
    print("|---|---|---|---|---|---|---|")
    built = {}
    for name, opt in VARIANTS.items():
        b = MissionBuilder(opt).build(plan, sc)
        built[name] = b
        for vm in b.missions_:
            m = vm.meta
            print(f"| {name} | {vm.vehicle_id} | {len(vm.mission)} | {m['speed_changes']} | "
                  f"{m['leg_speed_min_m_s']:.2f}-{m['leg_speed_max_m_s']:.2f} | {m['plan_clock_error_max_s']:.1f} | "
                  f"{m['predicted_lateness_end_s']:+.1f} / {m['predicted_lateness_max_s']:.1f} |")
    if args.no_fly:
        return 0
    try:
        import sitl.vehicle.navigator  # noqa: F401
    except Exception as exc:  # the simulator is another module's; report and stop
        print(f"\n(simulated flights skipped: {exc})")
        return 0
    print(f"\n## 3. Flown in sitl.vehicle.navigator (dt {args.dt:g} s, recommended nav params), lateness on the "
          "plan's clock\n")
    print("| variant | vehicle | search took s (planned) | lateness end s | max lateness s | arrival spread s | "
          "wall s |")
    print("|---|---|---|---|---|---|---|")
    for name, b in built.items():
        arrivals = []
        rows = []
        for vp, vm in zip(plan.vehicles, b.missions_):
            t0 = time.perf_counter()
            start, seqs, t = fly_one(vm, args.dt, t_max=2.0 * plan.steps * step + 600)
            legs = tm.merge_legs(vp.cells, sc.area.cell_size_m)
            plan_t = legs.index * step
            flown = t - t[0]
            late = flown - plan_t[:len(flown)] if len(flown) == len(plan_t) else np.full(1, np.nan)
            arrivals.append(t[-1])
            rows.append((vm.vehicle_id, flown[-1], plan_t[-1], late[-1], np.nanmax(np.abs(late)),
                         time.perf_counter() - t0))
        spread = float(np.nanmax(arrivals) - np.nanmin(arrivals))
        for vid, took, planned, lend, lmax, wall in rows:
            print(f"| {name} | {vid} | {took:.1f} ({planned:.0f}) | {lend:+.1f} | {lmax:.1f} | {spread:.1f} | "
                  f"{wall:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
