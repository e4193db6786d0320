"""Upload speed on a clean link (issue 6, Show): missionplan vs MAVSDK mission_raw vs pymavlink mavwp (MAVProxy style).

The simulated autopilot runs in its own process (``missionplan sim``, like a
real vehicle: it does not share this process's GIL); the three clients upload
to it in one run, interleaved (the order rotates every round), ``--repeat``
times each. The table gives the median time from MISSION_COUNT to the final
MISSION_ACK (for missionplan: from the call to ``MissionClient.upload``, so its
pre-encoding is inside) and each peer's time as a ratio of missionplan's
(> 1: missionplan is faster). Every upload is checked by a clean download over
one extra link that stays open (a fresh link per check would leave the vehicle
a stale peer to send everything to for 30 s, slowing everyone down).

Each client runs in its own process (``--same-process``: all in this one), as
a ground station application would, connected for the whole run, and has a
vehicle of its own (vehicles 1, 2, 3 of one
``missionplan sim`` process, identical): a vehicle sends every message to
every peer it has heard from, so on a shared vehicle each client also
receives, and spends CPU on, the other clients' traffic, and the first peer to
have connected gets every request a few microseconds before the others.
``--shared-vehicle`` puts all three on vehicle 1 (MAVSDK connects first there).

``--profile`` adds, per client, where the time goes (medians per item, from
kernel receive timestamps taken inside a profiling copy of the vehicle):
the vehicle's own time from an item's arrival to the next request leaving it,
and the client's turnaround from the request leaving the vehicle to the item
reaching it.

With ``--vehicle fast`` the vehicle is instead a minimal mission-protocol
responder (tools/upload_peers.py ``fast-vehicle``: a few microseconds per
item), so the times show the clients' own turnaround; uploads there are
checked by the ACK only (it stores nothing).

    python tools/bench_upload.py [--sizes 51 201 501] [--repeat 15] [--vehicle sim|fast] [--shared-vehicle]
                                 [--same-process] [--profile] [--pipeline]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from upload_peers import (ClientProcess, MavsdkGround, clean_download, close_cache, fast_vehicle_process, free_port_block,  # noqa: E402
                          profiled_sim_process, sim_process, upload_mavproxy_style, upload_missionplan,
                          waypoint_mission)

from sitl.gcs.verify import compare_items  # noqa: E402

CLIENTS = ("missionplan", "MAVSDK mission_raw", "mavwp (MAVProxy style)")


def _quartiles(v):
    q = statistics.quantiles(v, n=4) if len(v) > 1 else [v[0]] * 3
    return q[0], q[2]


def _profile_rows(log_path: Path, windows) -> dict:
    """Per client: median vehicle time (item in -> next request out) and client turnaround (request out -> item in)."""
    events = json.loads(log_path.read_text())
    out: dict = {}
    for client, vid, n, t0, t1 in windows:
        veh, cli = [], []
        last_item = last_req = None
        last_kt = None
        for kind, v, t in events:
            if v != vid or not t0 <= t <= t1:
                continue
            if kind == "item_read":
                if last_kt is not None:
                    d = out.setdefault(("wait", client, n), [])
                    d.append(t - last_kt)
                continue
            if kind == "item":
                last_kt = t
                if last_req is not None:
                    cli.append(t - last_req)
                last_item, last_req = t, None
            elif last_req is None:  # the first copy of a request (the vehicle sends it to every peer)
                last_req = t
                if last_item is not None:
                    veh.append(t - last_item)
        d = out.setdefault((client, n), ([], []))
        d[0].extend(veh)
        d[1].extend(cli)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[51, 201, 501], help="items on the wire (home included)")
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--vehicle", choices=("sim", "fast"), default="sim")
    ap.add_argument("--profile", action="store_true", help="also show vehicle time and client turnaround per item")
    ap.add_argument("--shared-vehicle", action="store_true", help="all clients on one vehicle")
    ap.add_argument("--pipeline", action="store_true", help="missionplan with upload --pipeline (items ahead "
                    "of the requests; the simulated autopilot is ArduPilot-like)")
    ap.add_argument("--same-process", action="store_true", help="all clients in this process (one GIL, shared CPU "
                    "accounting) instead of a process each")
    args = ap.parse_args(argv)
    import time

    from pymavlink import mavutil

    times = {c: {n: [] for n in args.sizes} for c in CLIENTS}
    bad = []
    windows = []
    n_veh = 1 if args.shared_vehicle else 3
    base = free_port_block(n_veh)
    # the vehicle of each client (MAVSDK connects first and gets vehicle 1)
    vid = {c: 1 if args.shared_vehicle else k for c, k in zip(CLIENTS, (3, 1, 2))}
    url = {c: f"udpout:127.0.0.1:{base + vid[c]}" for c in CLIENTS}
    fast = args.vehicle == "fast"
    tmp = tempfile.TemporaryDirectory()
    log_path = Path(tmp.name) / "vehicle-log.json"
    if fast:
        vehicle = fast_vehicle_process(base + 1, n_veh)
    elif args.profile:
        vehicle = profiled_sim_process(n_veh, base, log_path)
    else:
        vehicle = sim_process(n_veh, base)
    with vehicle:
        cache: dict = {}
        check: dict = {}
        if args.same_process:
            mav = MavsdkGround(url["MAVSDK mission_raw"])
            conn = mavutil.mavlink_connection(url["mavwp (MAVProxy style)"], source_system=255,
                                              source_component=190)
        else:
            kinds = {"MAVSDK mission_raw": "mavsdk", "mavwp (MAVProxy style)": "mavwp",
                     "missionplan": "missionplan-pipeline" if args.pipeline else "missionplan"}
            workers = {c: ClientProcess(k, url[c]) for c, k in kinds.items()}  # MAVSDK connects first
        try:
            for r in range(args.repeat):
                for n in args.sizes:
                    order = CLIENTS[r % 3:] + CLIENTS[:r % 3]
                    for c in order:
                        items = waypoint_mission(n, seed=r * 7 + n)
                        t0 = time.time()
                        if not args.same_process:
                            ok, dt, note = workers[c].upload(n, r * 7 + n)
                        elif c == "missionplan":
                            ok, dt, note = upload_missionplan(url[c], items, client_cache=cache, pipeline=args.pipeline)
                        elif c.startswith("MAVSDK"):
                            ok, dt, note = mav.upload(items)
                        else:
                            ok, dt, note = upload_mavproxy_style(url[c], items, conn=conn)
                        windows.append((c, vid[c], n, t0, time.time()))
                        if fast:
                            diffs = [] if ok else ["upload failed"]
                        else:
                            diffs = (compare_items(items, clean_download(url[c], cache=check)) if ok
                                     else ["upload failed"])
                        if diffs:  # (MAVProxy's truncated lat/lon are within compare's 1e-7 deg)
                            bad.append((c, n, note, diffs[:2]))
                        times[c][n].append(dt)
        finally:
            if args.same_process:
                mav.close()
                conn.close()
                close_cache(cache)
            else:
                for w in workers.values():
                    w.close()
            close_cache(check)
    med = {c: {n: statistics.median(v) for n, v in d.items()} for c, d in times.items()}
    what = ("minimal fast responder" if fast else "simulated autopilot") + (
        "; missionplan with --pipeline" if args.pipeline else "")
    where = "one vehicle shared by all clients" if args.shared_vehicle else "a vehicle per client"
    print(f"Upload time, MISSION_COUNT -> final ACK, median (interquartile range, ms) of {args.repeat}; "
          f"{what} in its own process ({where}), UDP loopback")
    print("| client | " + " | ".join(f"{n} items" for n in args.sizes) + " |")
    print("|---|" + "---|" * len(args.sizes))
    for c in CLIENTS:
        cells = []
        for n in args.sizes:
            lo, hi = _quartiles(times[c][n])
            cells.append(f"{med[c][n] * 1000:.1f} ms ({lo * 1000:.0f}-{hi * 1000:.0f})")
        print(f"| {c} | " + " | ".join(cells) + " |")
    for c in CLIENTS[1:]:
        print(f"| {c} / missionplan | " + " | ".join(f"{med[c][n] / med['missionplan'][n]:.2f}x"
                                                    for n in args.sizes) + " |")
    # on a shared machine other jobs add delays of their own: the best of N and the ratio within each
    # round (the clients upload one after the other, milliseconds apart) are steadier than the medians
    for c in CLIENTS:
        print(f"| {c}, best of {args.repeat} | " + " | ".join(f"{min(times[c][n]) * 1000:.1f} ms" for n in args.sizes)
              + " |")
    for c in CLIENTS[1:]:
        print(f"| {c} / missionplan, best | " + " | ".join(
            f"{min(times[c][n]) / min(times['missionplan'][n]):.2f}x" for n in args.sizes) + " |")
        print(f"| {c} / missionplan, median of the per-round ratios | " + " | ".join(
            f"{statistics.median(b / a for a, b in zip(times['missionplan'][n], times[c][n])):.2f}x"
            for n in args.sizes) + " |")
    wins = {c: sum(a < b for n in args.sizes for a, b in zip(times["missionplan"][n], times[c][n]))
            for c in CLIENTS[1:]}
    total = args.repeat * len(args.sizes)
    print("missionplan faster in the same round: " + ", ".join(f"than {c} {w}/{total}" for c, w in wins.items()))
    if args.profile and not fast:
        rows = _profile_rows(log_path, windows)
        print("\nPer item, median over all uploads of a size (us): vehicle = item in -> next request out "
              "(of which the item waited in the vehicle's socket), client = request out -> item in "
              "(kernel timestamps, loopback included)")
        print("| client | " + " | ".join(f"{n} items: vehicle (waited) / client" for n in args.sizes) + " |")
        print("|---|" + "---|" * len(args.sizes))
        for c in CLIENTS:
            cells = []
            for n in args.sizes:
                veh, cli = rows.get((c, n), ([], []))
                wait = rows.get(("wait", c, n), [])
                cells.append(f"{statistics.median(veh) * 1e6:.0f} ({statistics.median(wait) * 1e6:.0f}) / "
                             f"{statistics.median(cli) * 1e6:.0f}" if veh and cli and wait else "-")
            print(f"| {c} | " + " | ".join(cells) + " |")
    tmp.cleanup()
    if bad:
        print("FAILED uploads:", bad)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
