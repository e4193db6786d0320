#!/usr/bin/env python3
"""ArduPilot SITL bridge benchmark (issue 7.2): time to ready, readiness overhead, tear-down.

Against ``tests/helpers/fake_arducopter.py`` by default (its boot stages are set by
``--storage`` and ``--ekf`` in sim seconds, see the notes' "Running SITL"), or
real SITL with ``--ardupilot PATH --defaults PARM``. Prints a Markdown table
per fleet size: wall time from launch to TCP connect, first HEARTBEAT,
mission storage ready and EKF ready (median over ``--repeat`` runs and
instances), the time past the autopilot's own EKF time (fake only: ready -
ekf/speedup: process start-up plus detection), NO_SPACE probe refusals, and
the clock rate each instance achieved while waiting (vehicle seconds per wall second, lowest-highest),
and the tear-down time (SIGTERM until every process is gone).

``--upload 51,201,501`` (real SITL) instead times uploads to one ready
instance over its SERIAL0 TCP port (MISSION_COUNT to the final ACK, items on
the wire including home; median of ``--repeat``, at least 3): missionplan's
``MissionClient``, MAVSDK ``mission_raw`` and pymavlink ``mavwp`` answered
MAVProxy-style (``tools/upload_peers.py``), one client connected at a time (a
SITL TCP port takes one client), each upload checked by a clean download over
missionplan's link, after the EKF is ready and two untimed uploads per client
(right after boot SITL answers more slowly); the ratios are each peer's time
over missionplan's.

Usage::

    python tools/bench_ardupilot_bridge.py                      # fake, 1/2/3 instances, speedup 1 and 10
    python tools/bench_ardupilot_bridge.py --ardupilot ~/ardupilot/build/sitl/bin/arducopter \\
        --defaults ~/ardupilot/Tools/autotest/default_params/copter.parm --speedups 10 --sizes 1,3
    python tools/bench_ardupilot_bridge.py --ardupilot .../arducopter --defaults .../copter.parm \\
        --upload 51,201,501 --speedups 1 --repeat 5
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitl.launch import ardupilot_sitl as ap, locate  # noqa: E402

FAKE = ROOT / "tests" / "fake_arducopter.py"


def run_once(binary, defaults, n, speedup, env, timeout):
    homes = [(k + 1, -35.363261, 149.165230 + 0.0005 * k, 584.0, 0.0) for k in range(n)]
    first = locate.find_free_instances(n, start=random.randint(100, 4000)) if env else "auto"
    s = ap.ArduPilotSITL(binary, defaults, homes, speedup=speedup, first_instance=first, env=env)
    t0 = time.monotonic()
    s.start()
    try:
        ready = s.wait_ready(timeout=timeout)
    finally:
        t1 = time.monotonic()
        s.stop()
        t_stop = time.monotonic() - t1
    return list(ready.values()), t_stop, t1 - t0


def bench_upload(binary, defaults, sizes, speedup, repeat, timeout):
    """Upload times to one real SITL instance (see the module docstring); prints a Markdown table."""
    sys.path.insert(0, str(ROOT / "tools"))
    from upload_peers import MavsdkGround, close_cache, upload_mavproxy_style, upload_missionplan, waypoint_mission

    from sitl.mavlink.link import Link
    from sitl.gcs.transfer import MissionClient
    from sitl.gcs.verify import compare_items

    home = (1, -35.363261, 149.165230, 584.0, 0.0)
    s = ap.ArduPilotSITL(binary, defaults, [home], speedup=speedup, first_instance="auto")
    s.start()
    times = {c: {n: [] for n in sizes} for c in UPLOAD_CLIENTS}
    fails = {c: {n: 0 for n in sizes} for c in UPLOAD_CLIENTS}
    try:
        s.wait_ready(timeout=timeout)  # with the EKF settled: uploads right after boot are slower (SITL warm-up)
        url = s.connections[1]
        # the clean check runs over SERIAL2 (TCP 5763+10N), open throughout: SERIAL0 takes one client at a time
        check = Link(f"tcp:{locate.HOST}:{locate.instance_ports(s.instances_[1])[2]}").open()
        checker = MissionClient(check.wait_vehicle(1, timeout=10))
        try:
            for client in UPLOAD_CLIENTS:
                cache: dict = {}
                ground = MavsdkGround(url.replace("tcp:", "tcpout:")) if client == "MAVSDK mission_raw" else None
                try:
                    for k in range(-UPLOAD_WARMUP, 0):  # untimed: the client's own start-up (connection, caches)
                        items = waypoint_mission(sizes[0], seed=k)
                        if client.startswith("missionplan"):
                            upload_missionplan(url, items, client_cache=cache, pipeline=client.endswith("--pipeline"))
                        elif ground is not None:
                            ground.upload(items)
                        else:
                            upload_mavproxy_style(url, items)
                    for n in sizes:
                        items = waypoint_mission(n)
                        for _ in range(repeat):
                            if client.startswith("missionplan"):
                                ok, dt, note = upload_missionplan(url, items, client_cache=cache,
                                                                  pipeline=client.endswith("--pipeline"))
                            elif ground is not None:
                                ok, dt, note = ground.upload(items)
                            else:
                                ok, dt, note = upload_mavproxy_style(url, items)
                            diffs = compare_items(items, checker.download()) if ok else [note]
                            if not diffs:
                                times[client][n].append(dt)
                            else:
                                fails[client][n] += 1
                                print(f"  {client}, {n} items: failed ({diffs[0]})", file=sys.stderr, flush=True)
                finally:
                    if ground is not None:
                        ground.close()
                    close_cache(cache)
        finally:
            check.close()
    finally:
        s.stop()
    print(f"# Upload to ArduPilot SITL ({binary}), speedup {speedup:g}, TCP SERIAL0, median of {repeat}")
    print()
    print("| client | " + " | ".join(f"{n} items" for n in sizes) + " |")
    print("|---|" + "---|" * len(sizes))
    base = {n: statistics.median(times["missionplan"][n]) if times["missionplan"][n] else None for n in sizes}
    for client in UPLOAD_CLIENTS:
        cells = []
        for n in sizes:
            t = times[client][n]
            if not t:
                cells.append(f"0/{repeat}")
                continue
            med = statistics.median(t)
            ratio = f" ({med / base[n]:.2f}x)" if base[n] and client != "missionplan" else ""
            ok = f", {len(t)}/{repeat}" if fails[client][n] else ""
            cells.append(f"{med:.3f} s{ratio}{ok}")
        print(f"| {client} | " + " | ".join(cells) + " |", flush=True)
    return 0


UPLOAD_CLIENTS = ("missionplan", "missionplan --pipeline", "MAVSDK mission_raw", "mavwp (MAVProxy style)")
UPLOAD_WARMUP = 2  # untimed uploads per client before its timed ones


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ardupilot", default=None, help="real SITL binary (default: the fake)")
    p.add_argument("--defaults", default=None)
    p.add_argument("--sizes", default="1,2,3")
    p.add_argument("--speedups", default="1,10")
    p.add_argument("--storage", type=float, default=2.0, help="fake: sim s to mission storage ready")
    p.add_argument("--ekf", type=float, default=10.0, help="fake: sim s to EKF ready (real ArduCopter: ~40)")
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--timeout", type=float, default=ap.READY_TIMEOUT_S)
    p.add_argument("--upload", default=None, metavar="SIZES", help="real SITL: time uploads of these sizes instead")
    a = p.parse_args(argv)
    if a.upload:
        if a.ardupilot is None:
            p.error("--upload needs --ardupilot (real SITL)")
        return bench_upload(a.ardupilot, a.defaults, [int(x) for x in a.upload.split(",")],
                            float(a.speedups.split(",")[0]), max(3, a.repeat), a.timeout)
    fake = a.ardupilot is None
    binary = FAKE if fake else a.ardupilot
    defaults = a.defaults
    if fake and defaults is None:
        defaults = Path("/tmp") / "bench_ardupilot_bridge.parm"
        defaults.write_text("FRAME_CLASS 1\n")
    print(f"# ArduPilot SITL bridge: {'fake arducopter' if fake else binary}"
          + (f" (storage {a.storage:g} s, EKF {a.ekf:g} s sim time, first heartbeat 1 s after start)" if fake else ""))
    print()
    print("| instances | speedup | connect s | heartbeat s | storage s | EKF ready s | past EKF s | NO_SPACE probes "
          "| clock x | tear-down s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for sp in [float(x) for x in a.speedups.split(",")]:
        for n in [int(x) for x in a.sizes.split(",")]:
            env = {"FAKE_SITL_STORAGE_S": str(a.storage), "FAKE_SITL_EKF_S": str(a.ekf)} if fake else None
            rows, stops = [], []
            for _ in range(a.repeat):
                ready, t_stop, _ = run_once(binary, defaults, n, sp, env, a.timeout)
                rows += ready
                stops.append(t_stop)
            med = lambda xs: statistics.median(xs)  # noqa: E731
            ekf = med([r.ekf_s for r in rows])
            # the fake's EKF turns ready ekf/speedup wall seconds after it starts: the rest is process start-up
            # plus the bridge's detection (or the 1 s first-heartbeat wait when the EKF is faster than that)
            over = f"{med([r.ekf_s - a.ekf / sp for r in rows]):.2f}" if fake else "-"
            rates = [r.achieved_speedup for r in rows if r.achieved_speedup is not None]
            clock = f"{min(rates):.2f}-{max(rates):.2f}" if rates else "-"  # vehicle s per wall s while waiting
            print(f"| {n} | {sp:g} | {med([r.connected_s for r in rows]):.2f} "
                  f"| {med([r.heartbeat_s for r in rows]):.2f} "
                  f"| {med([r.storage_s for r in rows]):.2f} | {ekf:.2f} | {over} "
                  f"| {med([r.storage_refusals for r in rows]):g} | {clock} | {med(stops):.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
