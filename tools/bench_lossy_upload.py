"""Uploads through a lossy relay (issue 11, Show): missionplan vs MAVSDK mission_raw vs a request-answering loop.

Setup: ``missionplan sim --ardupilot-like`` in its own process (ArduPilot's
1 s re-request and 8 s cancel, non-atomic uploads), one
:class:`sitl.launch.relay.UdpRelay` per vehicle in another process (loss per
datagram, the same both ways; optionally duplication and jitter), 201 items
(home + take-off + waypoints + RTL), ``--attempts`` attempts per case, each
limited to ``--limit`` seconds. Success = the client reports success AND a
clean download (straight to the vehicle, not through the relay) equals the
mission item for item. Each client gets its own vehicles (a half-finished
upload of one client must not DENY the next).

missionplan's attempts run one after another, each with a fresh client and
``verify=True`` (its time includes its own download through the relay); the
peers' attempts run in parallel (they spend their time waiting for the
vehicle's 1 s re-requests). Times are medians over successful attempts.

    python tools/bench_lossy_upload.py [--attempts 20] [--limit 60] [--cases 10 20 30 30dj]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from upload_peers import (MavsdkGround, clean_download, free_port_block, relay_process, sim_process,  # noqa: E402
                          upload_request_answering, waypoint_mission)

from sitl.mavlink.link import Link  # noqa: E402
from sitl.gcs.transfer import MissionClient, TransferError  # noqa: E402
from sitl.gcs.verify import compare_items  # noqa: E402

CASES = {"10": ("10 %", 0.1, 0.0, 0.0), "20": ("20 %", 0.2, 0.0, 0.0), "30": ("30 %", 0.3, 0.0, 0.0),
         "30dj": ("30 % + 10 % dup + 20 ms jitter", 0.3, 0.1, 20.0)}
CLIENTS = ("missionplan", "MAVSDK mission_raw", "request-answering pymavlink")
N_ITEMS = 201


def attempt_missionplan(url, items, limit):
    t0 = time.monotonic()
    try:
        with Link(url) as link:
            client = MissionClient(link.wait_vehicle(timeout=10), retries=2)
            t0 = time.monotonic()
            client.upload(items, verify=True)
        return True, time.monotonic() - t0, ""
    except TransferError as exc:
        return False, time.monotonic() - t0, str(exc)[:120]
    except Exception as exc:  # noqa: BLE001 - a benchmark reports, it does not crash
        return False, time.monotonic() - t0, f"{type(exc).__name__}: {exc}"[:120]


def attempt_mavsdk(url, items, limit):
    try:
        g = MavsdkGround(url)
    except Exception as exc:  # noqa: BLE001
        return False, 0.0, f"connect: {exc}"[:120]
    try:
        return g.upload(items)
    finally:
        g.close()


def attempt_baseline(url, items, limit):
    try:
        return upload_request_answering(url, items, timeout_s=limit)
    except Exception as exc:  # noqa: BLE001
        return False, 0.0, f"{type(exc).__name__}: {exc}"[:120]


def run_case(key, attempts, limit, seed):
    name, loss, dup, jitter = CASES[key]
    n = attempts * len(CLIENTS)
    base = free_port_block(2 * n)
    vport = lambda k: base + 1 + k  # noqa: E731  vehicle k (0-based) listens here
    rport = lambda k: base + 1 + n + k  # noqa: E731  its relay listens here
    out = {}
    with sim_process(n, base, "--ardupilot-like", "--seed", str(seed)):
        time.sleep(2.5)  # ArduPilot: uploads refused (NO_SPACE) for 2 s after boot
        with relay_process([(rport(k), vport(k)) for k in range(n)], loss, dup, jitter, seed):
            for ci, client in enumerate(CLIENTS):
                ks = range(ci * attempts, (ci + 1) * attempts)
                jobs = [(k, waypoint_mission(N_ITEMS, seed=1000 * ci + k)) for k in ks]
                fn = {0: attempt_missionplan, 1: attempt_mavsdk, 2: attempt_baseline}[ci]

                def one(job):
                    k, items = job
                    ok, dt, note = fn(f"udpout:127.0.0.1:{rport(k)}", items, limit)
                    if ok:
                        try:
                            ok = compare_items(items, clean_download(f"udpout:127.0.0.1:{vport(k)}")) == []
                            note = note if ok else "download differs"
                        except TransferError as exc:
                            ok, note = False, f"clean download: {exc}"
                    return ok, dt, note

                t0 = time.monotonic()
                if ci == 0:
                    res = [one(j) for j in jobs]
                else:
                    with ThreadPoolExecutor(len(jobs)) as pool:
                        res = list(pool.map(one, jobs))
                out[client] = res
                okt = [dt for ok, dt, _ in res if ok]
                print(f"  {name:32s} {client:28s} {len(okt)}/{len(res)} "
                      f"{statistics.median(okt) if okt else float('nan'):.2f} s  ({time.monotonic() - t0:.0f} s)",
                      file=sys.stderr, flush=True)
                fails = [note for ok, _, note in res if not ok]
                if fails:
                    print(f"    failures e.g.: {fails[0]}", file=sys.stderr, flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--attempts", type=int, default=20)
    ap.add_argument("--limit", type=float, default=60.0, help="seconds per attempt")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    results = {k: run_case(k, args.attempts, args.limit, args.seed) for k in args.cases}
    print(f"Upload through a lossy relay, {N_ITEMS} items, {args.attempts} attempts per case, {args.limit:g} s limit; "
          "success = client's success + clean download equal; median time of the successes")
    print("| client | " + " | ".join(CASES[k][0] for k in args.cases) + " |")
    print("|---|" + "---|" * len(args.cases))
    for c in CLIENTS:
        cells = []
        for k in args.cases:
            res = results[k][c]
            okt = [dt for ok, dt, _ in res if ok]
            cells.append(f"{len(okt)}/{len(res)}" + (f", {statistics.median(okt):.1f} s" if okt else ""))
        print(f"| {c} | " + " | ".join(cells) + " |")
    mine = [ok for k in args.cases for ok, _, _ in results[k]["missionplan"]]
    return 0 if all(mine) else 1


if __name__ == "__main__":
    sys.exit(main())
