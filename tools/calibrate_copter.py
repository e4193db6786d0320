"""Fly the recorded ArduCopter grid mission in the simulator's copter model and compare (issue 10 part 1).

    python tools/calibrate_copter.py

Prints, for the default-nav and tuned-nav settings, the search duration, the
lateness per turn and the mean lateness per leg class (steps, orthogonal or
diagonal) of ArduCopter SITL (tests/data/grid_flight_reference.json, from
tools/extract_grid_flight.py) beside the simulator's, and their ratios.
"""

from __future__ import annotations

import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT / "tests" / "data"


def load_reference() -> dict:
    """tests/data/grid_flight_reference.json with each leg as a dict."""
    ref = json.loads((DATA / "grid_flight_reference.json").read_text())
    for f in ref["flights"].values():
        f["legs"] = [dict(zip(f["leg_columns"], row)) for row in f["legs"]]
    return ref


def simulate(flight: dict, items) -> dict:
    """Fly ``items`` with the flight's navigation parameters; the same metrics as the reference."""
    from sitl.vehicle.offline import fly

    home = (items[0].lat, items[0].lon, items[0].z)
    res = fly(items, home, "copter", params=flight["params"], dt=0.05, max_time_s=4000.0,
              stop_at_seq=flight["last_seq"])
    times = {}
    for t, s in res.reached:
        times.setdefault(s, t)
    wt = {}
    for leg in flight["legs"]:
        for k in (leg["from_seq"], leg["to_seq"]):
            wt[k] = times.get(k, times.get(k + 1))
    legs = [dict(leg, sim_s=wt[leg["to_seq"]] - wt[leg["from_seq"]]) for leg in flight["legs"]]
    duration = wt[flight["last_seq"]] - wt[flight["first_seq"]]
    corner = [float(np.interp(wt[leg["to_seq"]], res.t, res.speed)) for leg in flight["legs"][:-1]]
    return dict(duration_s=duration, lateness_per_turn_s=(duration - flight["planned_s"]) / flight["turns"],
                corner_speed_median_m_s=float(np.median(corner)), legs=legs)


def main() -> int:
    from missionplan.export.formats.wpl import read_wpl

    ref = load_reference()
    items = read_wpl(DATA / ref["mission"])
    print(f"{'flight':8} {'':10} {'search s':>9} {'late/turn s':>11} {'corner m/s':>10}")
    for name, flight in ref["flights"].items():
        t0 = time.perf_counter()
        sim = simulate(flight, items)
        wall = time.perf_counter() - t0
        for label, r in (("ArduPilot", flight), ("simulator", sim)):
            print(f"{name:8} {label:10} {r['duration_s']:9.1f} {r['lateness_per_turn_s']:11.3f} "
                  f"{r['corner_speed_median_m_s']:10.2f}")
        print(f"{name:8} {'ratio':10} {sim['duration_s'] / flight['duration_s']:9.3f} "
              f"{sim['lateness_per_turn_s'] / flight['lateness_per_turn_s']:11.3f} "
              f"{sim['corner_speed_median_m_s'] / flight['corner_speed_median_m_s']:10.3f}   ({wall:.2f} s wall)")
        cls = defaultdict(lambda: [[], []])
        for leg in sim["legs"]:
            key = (min(leg["steps"], 3), leg["diagonal"])
            cls[key][0].append(leg["flown_s"] - leg["planned_s"])
            cls[key][1].append(leg["sim_s"] - leg["planned_s"])
        print("   lateness per leg class (steps, diag): ArduPilot / simulator")
        print("   " + "  ".join(f"{k[0]}{'d' if k[1] else 'o'}:{np.mean(a):5.2f}/{np.mean(b):5.2f}"
                                for k, (a, b) in sorted(cls.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
