"""Extract the reference numbers of the ArduCopter SITL grid flights (issue 10 part 1).

Reads ``tests/data/grid-flight-mission-v1.waypoints`` and the two tlogs of
tests/data/arducopter-grid-flight/ (default and tuned navigation settings)
and writes tests/data/grid_flight_reference.json: per flight the navigation
parameters, the search duration (reaching the start-cell waypoint, seq 2, to
the end-cell waypoint), the planned duration, the lateness per turn, the
median speed at the 45-degree corners and on straights, and every leg's
flown duration. The tests compare the simulator against these numbers (the tlogs,
3.5 MB, are kept in tests/data so that this and tools/bench_mission_timing.py run from a clone).

    python tools/extract_grid_flight.py [DATA_DIR] [--out tests/data/grid_flight_reference.json]

Time is the vehicle's ``time_boot_ms`` (the simulation clock): tlog wall
stamps of MISSION_ITEM_REACHED are mapped onto it through the
GLOBAL_POSITION_INT samples around them. Single-slot MISSION_ITEM_REACHED:
a waypoint followed by a DO_CHANGE_SPEED is reported as the DO item's seq, so
waypoint k's time is that of the first REACHED with seq k or k+1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PLAN_STEP_S = 5.0
CELL_M = 50.0


def read_wpl(path: Path) -> list[list[float]]:
    """QGC WPL 110 rows as [seq, current, frame, cmd, p1..p4, lat, lon, alt, autocontinue]."""
    lines = path.read_text().splitlines()
    assert lines[0].startswith("QGC WPL 110")
    return [[float(v) for v in ln.split("\t")] for ln in lines[1:] if ln.strip()]


def read_tlog(path: Path):
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path))
    gpi_wall, gpi_boot, lat, lon, vx, vy, ralt = [], [], [], [], [], [], []
    reached, params = [], {}
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        t = msg.get_type()
        if t == "GLOBAL_POSITION_INT":
            gpi_wall.append(m.timestamp)
            gpi_boot.append(msg.time_boot_ms / 1000.0)
            lat.append(msg.lat / 1e7)
            lon.append(msg.lon / 1e7)
            vx.append(msg.vx / 100.0)
            vy.append(msg.vy / 100.0)
            ralt.append(msg.relative_alt / 1000.0)
        elif t == "MISSION_ITEM_REACHED":
            reached.append((msg.seq, m.timestamp))
        elif t == "PARAM_VALUE":
            params[msg.param_id] = float(msg.param_value)
    gw, gb = np.array(gpi_wall), np.array(gpi_boot)
    reached_boot = [(s, float(np.interp(w, gw, gb))) for s, w in reached]
    return dict(t=gb, lat=np.array(lat), lon=np.array(lon), speed=np.hypot(vx, vy), ralt=np.array(ralt),
                reached=reached_boot, params=params)


def waypoint_times(reached, wp_seqs) -> dict[int, float]:
    """Time each waypoint was reached (its own REACHED or the DO item's right after it)."""
    first: dict[int, float] = {}
    for s, t in reached:
        first.setdefault(s, t)
    out = {}
    for k in wp_seqs:
        if k in first:
            out[k] = first[k]
        elif k + 1 in first:
            out[k] = first[k + 1]
    return out


def analyse(rows, log) -> dict:
    from pyproj import Geod

    geod = Geod(ellps="WGS84")
    wps = [int(r[0]) for r in rows if int(r[3]) == 16 and int(r[0]) >= 2]
    pos = {int(r[0]): (r[8], r[9]) for r in rows}
    times = waypoint_times(log["reached"], wps)
    first, last = wps[0], wps[-1]
    legs = []
    for a, b in zip(wps, wps[1:]):
        (la, oa), (lb, ob) = pos[a], pos[b]
        _, _, d = geod.inv(oa, la, ob, lb)
        diag = abs(abs(la - lb) * 111e3 - abs(oa - ob) * 91e3) < 5.0 and abs(la - lb) > 1e-6 and abs(oa - ob) > 1e-6
        steps = int(round(d / (CELL_M * (np.sqrt(2) if diag else 1.0))))
        legs.append(dict(from_seq=a, to_seq=b, length_m=round(float(d), 2), steps=steps, diagonal=bool(diag),
                         planned_s=steps * PLAN_STEP_S,
                         flown_s=round(times[b] - times[a], 2) if a in times and b in times else None))
    planned = sum(leg["planned_s"] for leg in legs)
    duration = times[last] - times[first]
    turns = len(wps) - 2
    # speed at the corners: the GLOBAL_POSITION_INT sample closest to each waypoint; straights: legs >= 3 steps
    t, spd = log["t"], log["speed"]
    corner = [float(np.interp(times[k], t, spd)) for k in wps[1:-1] if k in times]
    straight = []
    for leg in legs:
        if leg["steps"] >= 3 and leg["from_seq"] in times and leg["to_seq"] in times:
            mid = 0.5 * (times[leg["from_seq"]] + times[leg["to_seq"]])
            straight.append(float(np.interp(mid, t, spd)) / (np.sqrt(2) if leg["diagonal"] else 1.0))
    keep = ("WPNAV_SPEED", "WPNAV_RADIUS", "WPNAV_ACCEL", "WPNAV_JERK", "ANGLE_MAX")
    return dict(params={k: log["params"][k] for k in keep if k in log["params"]},
                first_seq=first, last_seq=last, duration_s=round(duration, 2), planned_s=planned, turns=turns,
                lateness_per_turn_s=round((duration - planned) / turns, 3),
                corner_speed_median_m_s=round(float(np.median(corner)), 2),
                orthogonal_straight_speed_median_m_s=round(float(np.median(straight)), 2),
                legs=legs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default=str(ROOT / "tests" / "data" / "arducopter-grid-flight"))
    ap.add_argument("--out", default=str(ROOT / "tests" / "data" / "grid_flight_reference.json"))
    args = ap.parse_args(argv)
    from missionplan.core.fileio import atomic_write_json

    data = Path(args.data)
    rows = read_wpl(ROOT / "tests" / "data" / "grid-flight-mission-v1.waypoints")
    out = {"mission": "grid-flight-mission-v1.waypoints", "source": "ArduCopter SITL (ArduPilot master, mid-2025), "
           "quad, speedup 20, one vehicle of three", "flights": {}}
    print(f"{'flight':8} {'search s':>9} {'planned':>8} {'late/turn':>9} {'corner':>7} {'straight':>8}  params")
    for name in ("default", "tuned"):
        res = analyse(rows, read_tlog(data / f"flight-v1-{name}-nav.tlog"))
        out["flights"][name] = res
        print(f"{name:8} {res['duration_s']:9.1f} {res['planned_s']:8.0f} {res['lateness_per_turn_s']:9.3f} "
              f"{res['corner_speed_median_m_s']:7.2f} {res['orthogonal_straight_speed_median_m_s']:8.2f}  "
              f"{res['params']}")
    for f in out["flights"].values():  # compact: one row per leg
        f["leg_columns"] = list(f["legs"][0])
        f["legs"] = [list(leg.values()) for leg in f["legs"]]
    atomic_write_json(args.out, out, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
