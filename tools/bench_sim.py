"""Capacity of the simulated autopilot: many vehicles, big missions, lossy links (issue 8 load test, issue 5).

    python tools/bench_sim.py [--vehicles 20] [--items 500] [--loss 0.2] [--speedup 1]
    python tools/bench_sim.py --flight [--vehicles 1,3,10]

One SimFleet hosts all vehicles (one thread); one simple retrying client per
vehicle (tests/helpers/sim_client.py, threads in a second process) uploads ``--items``
items with ``--loss`` applied per datagram both ways on the vehicle side, then
downloads and compares. Prints per-upload times, successes, and the CPU the
fleet process used (its loop thread is what scales with the vehicles).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def _clients(ports, items_n, out, timeout):
    from sim_client import SimClient
    from test_sim_smoke import square_mission

    items = square_mission(items_n - 2, leg_m=20.0)
    res = [None] * len(ports)

    clients = [SimClient(port, target=k + 1) for k, port in enumerate(ports)]  # created serially: mavutil's dialect setup is global

    def one(i, port):
        c = clients[i]
        try:
            c.hello(timeout=10)
            t0 = time.monotonic()
            ack = c.upload(items, timeout=timeout)
            t_up = time.monotonic() - t0
            back = c.download(timeout=timeout) if ack == 0 else None
            ok = back is not None and [(b.x, b.y, b.command) for b in back[1:]] == \
                [(it.x, it.y, it.command) for it in items[1:]]
            res[i] = (ack, ok, t_up, time.monotonic() - t0)
        finally:
            c.close()

    ths = [threading.Thread(target=one, args=(i, p)) for i, p in enumerate(ports)]
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    out.put(res)


def flight_bench(counts) -> int:
    """Physics throughput: N vehicles fly the recorded 422-item grid mission in one fleet, as fast as it goes."""
    from missionplan.export.formats.wpl import read_wpl
    from sitl.vehicle import SimFleet, VehicleConfig

    items = read_wpl(ROOT / "tests" / "data" / "grid-flight-mission-v1.waypoints")
    home = (items[0].lat, items[0].lon, items[0].z)
    last = len(items) - 2  # the end-cell waypoint (a LOITER_UNLIM follows)
    print("| vehicles | sim s per vehicle | wall s | achieved speedup | vehicle-sim-s per wall s |")
    print("|---|---|---|---|---|")
    for n in counts:
        cfgs = [VehicleConfig(sysid=k + 1, home=home, telemetry_max_wall_hz=5.0) for k in range(n)]
        with SimFleet(cfgs, base_port=0, speedup=1e5) as fleet:
            for v in fleet.vehicles:
                with v.lock:
                    v.load_mission(items)
                    v.nav.arm()
                    v.nav.start_mission(1)
            t0 = time.monotonic()
            while not all(any(s >= last for _, s in v.reached_log) for v in fleet.vehicles):
                time.sleep(0.01)
            wall = time.monotonic() - t0
            sim = min(v.t for v in fleet.vehicles)
        print(f"| {n} | {sim:.0f} | {wall:.2f} | {sim / wall:.0f}x | {n * sim / wall:.0f} |")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=str, default="20", help="number (with --flight: a list, e.g. 1,3,10)")
    ap.add_argument("--items", type=int, default=500)
    ap.add_argument("--loss", type=float, default=0.2)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--flight", action="store_true", help="physics throughput instead of uploads")
    args, rest = ap.parse_known_args(argv)
    if args.flight:
        return flight_bench([int(x) for x in args.vehicles.split(",")] if args.vehicles != "20" else [1, 3, 10])
    import resource

    from sitl.vehicle import SimFleet, VehicleConfig

    cfg = VehicleConfig()
    args.vehicles = int(args.vehicles)
    with SimFleet(args.vehicles, base_port=0, speedup=args.speedup, seed=1, config=cfg) as fleet:
        for v in fleet.vehicles:
            v.faults.set_all(loss=args.loss)
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        t0 = time.monotonic()
        q = mp.Queue()
        p = mp.Process(target=_clients, args=(fleet.ports, args.items, q, args.timeout))
        p.start()
        res = q.get()
        p.join()
        wall = time.monotonic() - t0
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        errors = fleet.loop_errors + sum(v.stats["errors"] for v in fleet.vehicles)
        rx = sum(v.stats["rx_messages"] for v in fleet.vehicles)
        tx = sum(v.stats["tx_messages"] for v in fleet.vehicles)
    ok = sum(1 for r in res if r and r[0] == 0 and r[1])
    ups = [r[2] for r in res if r]
    print(f"{args.vehicles} vehicles x {args.items} items, loss {args.loss:.0%} each way, speedup {args.speedup:g}")
    print("| uploads verified | upload median / max | wall | fleet CPU | fleet msgs in / out | errors |")
    print("|---|---|---|---|---|---|")
    print(f"| {ok}/{len(res)} | {statistics.median(ups):.1f} s / {max(ups):.1f} s | {wall:.1f} s | "
          f"{cpu:.1f} s ({100 * cpu / wall:.0f} % of a core) | {rx} / {tx} | {errors} |")
    return 0 if ok == len(res) and errors == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
