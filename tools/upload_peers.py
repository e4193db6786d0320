"""The peers missionplan's uploader is measured against (tools/bench_upload.py, tools/bench_lossy_upload.py).

Each ``upload_*(url, items, timeout_s) -> (ok, seconds, note)`` uploads one
mission (tuple of :class:`sitl.mavlink.protocol.MissionItem`, seq 0 home)
and times MISSION_COUNT -> final MISSION_ACK:

- ``upload_missionplan``: :class:`sitl.gcs.transfer.MissionClient` (no verify: the
  benchmark checks the vehicle's stored mission itself).
- ``upload_mavsdk``: MAVSDK 4 ``MissionRaw.upload_mission`` (C++ library via ctypes).
- ``upload_mavproxy_style``: pymavlink ``mavwp.MAVWPLoader`` + a
  ``recv_match`` loop answering each request from the loader, as MAVProxy's
  ``wp`` module does (MISSION_COUNT sent once; lat/lon truncated with
  ``int(x * 1e7)`` like MAVProxy; ends on the first MISSION_ACK).
- ``upload_request_answering``: the raw pymavlink loop of the notes' table:
  MISSION_COUNT once, answer every request with MISSION_ITEM_INT (rounded),
  end on the first MISSION_ACK.
"""

from __future__ import annotations

import os
import sys
import time

# The peers speak MAVLink 2. mavutil picks its wire module from MAVLINK20 when it is first imported,
# while mavwp reads the variable at call time: set it only before that first import, or a process
# that already loaded the MAVLink 1 module (a test run) would build messages for the wrong module.
if "pymavlink.mavutil" not in sys.modules:
    os.environ.setdefault("MAVLINK20", "1")

from sitl.mavlink.protocol import MissionItem  # noqa: E402


def _wait_heartbeat(conn, timeout_s):
    conn.mav.heartbeat_send(6, 8, 0, 0, 0)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.type != 6:
            return hb
    return None


def upload_missionplan(url: str, items, timeout_s: float = 60.0, client_cache: dict | None = None,
                       pipeline: bool = False):
    """missionplan's MissionClient (one Link per URL, reused through ``client_cache``; ``pipeline``:
    items ahead of the requests to an ArduPilot vehicle, ``upload --pipeline``)."""
    from sitl.mavlink.link import Link
    from sitl.gcs.transfer import MissionClient, TransferError

    cache = client_cache if client_cache is not None else {}
    if url not in cache:
        link = Link(url).open()
        cache[url] = (link, MissionClient(link.wait_vehicle(timeout=10), retries=2, pipeline=pipeline))
    _, client = cache[url]
    t0 = time.monotonic()
    try:
        rep = client.upload(items, verify=False)
        return True, time.monotonic() - t0, f"attempts {rep.attempts}"
    except TransferError as exc:
        return False, time.monotonic() - t0, str(exc)


def close_cache(cache: dict) -> None:
    for link, _ in cache.values():
        link.close()
    cache.clear()


class MavsdkGround:
    """A MAVSDK ground station on one URL (kept open across uploads, like an application would)."""

    def __init__(self, url: str, timeout_s: float = 10.0):
        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.mission_raw import MissionRaw

        kind, _, rest = url.partition(":")
        self.sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self.sdk.add_any_connection(f"{kind}://{rest.lstrip('/')}")
        system = self.sdk.first_autopilot(timeout_s)
        if system is None:
            raise RuntimeError(f"MAVSDK: no autopilot on {url}")
        self.mission = MissionRaw(system)

    def upload(self, items):
        from mavsdk.plugins.mission_raw.mission_raw import MissionItem as MItem
        from mavsdk.plugins.mission_raw.mission_raw import MissionRawError

        mitems = [MItem(seq=i, frame=it.frame, command=it.command, current=int(i == 0), autocontinue=it.autocontinue,
                        param1=it.param1, param2=it.param2, param3=it.param3, param4=it.param4, x=it.x, y=it.y,
                        z=it.z, mission_type=it.mission_type) for i, it in enumerate(items)]
        t0 = time.monotonic()
        try:
            self.mission.upload_mission(mitems)
            return True, time.monotonic() - t0, ""
        except MissionRawError as exc:
            return False, time.monotonic() - t0, str(exc.result.name if hasattr(exc.result, "name") else exc)

    def close(self):
        self.sdk.destroy()


def upload_mavsdk(url: str, items, timeout_s: float = 60.0):
    g = MavsdkGround(url)
    try:
        return g.upload(items)
    finally:
        g.close()


def _answer_loop(conn, target, send_item, n, timeout_s, stop_on_any_ack=True):
    t0 = time.monotonic()
    conn.mav.mission_count_send(target[0], target[1], n, 0)
    deadline = t0 + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return False, time.monotonic() - t0, "timeout"
        m = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True,
                            timeout=min(left, 1.0))
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type == 0 or stop_on_any_ack:
                return m.type == 0, time.monotonic() - t0, f"ACK {m.type}"
            continue
        if 0 <= m.seq < n:
            send_item(m.seq)


def upload_mavproxy_style(url: str, items, timeout_s: float = 60.0, conn=None):
    """MAVWPLoader + request loop (MAVProxy wp module style; lat/lon truncated as MAVProxy does)."""
    from pymavlink import mavutil, mavwp

    own = conn is None
    conn = conn or mavutil.mavlink_connection(url, source_system=255, source_component=190)
    try:
        hb = _wait_heartbeat(conn, 10)
        target = (hb.get_srcSystem(), hb.get_srcComponent())
        loader = mavwp.MAVWPLoader(target_system=target[0], target_component=target[1])
        for i, it in enumerate(items):
            loader.add(conn.mav.mission_item_int_encode(
                target[0], target[1], i, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2, it.param3,
                it.param4, int(it.x / 1e7 * 1e7), int(it.y / 1e7 * 1e7), it.z, 0))

        def send(seq):
            conn.mav.send(loader.wp(seq))

        drain(conn)
        return _answer_loop(conn, target, send, loader.count(), timeout_s)
    finally:
        if own:
            conn.close()


def upload_request_answering(url: str, items, timeout_s: float = 60.0, conn=None):
    """The notes' raw pymavlink baseline: COUNT once, answer requests, stop at the first ACK."""
    from pymavlink import mavutil

    own = conn is None
    conn = conn or mavutil.mavlink_connection(url, source_system=255, source_component=190)
    try:
        hb = _wait_heartbeat(conn, 10)
        target = (hb.get_srcSystem(), hb.get_srcComponent())

        def send(seq):
            it: MissionItem = items[seq]
            conn.mav.mission_item_int_send(target[0], target[1], seq, it.frame, it.command, 0, it.autocontinue,
                                           it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0)

        drain(conn)
        return _answer_loop(conn, target, send, len(items), timeout_s)
    finally:
        if own:
            conn.close()


def waypoint_mission(n: int, seed: int = 0, lat0: int = -353632610, lon0: int = 1491652300) -> tuple:
    """n items on the wire: home, take-off, waypoints (a speed change every 10), RTL."""
    from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT

    items = [MissionItem(CMD_NAV_WAYPOINT, 0, x=lat0, y=lon0, z=584.0), MissionItem(CMD_NAV_TAKEOFF, 6, x=lat0, y=lon0, z=30.0)]
    for i in range(2, n - 1):
        if i % 10 == 0:
            items.append(MissionItem(CMD_DO_CHANGE_SPEED, 2, 1, 8.0 + (i % 7) * 0.5, -1, 0))
        else:
            items.append(MissionItem(CMD_NAV_WAYPOINT, 6, 0, 0, 0, 0, lat0 + 97 * i + seed, lon0 + 61 * i,
                                     30.0 + (i % 5) * 0.123))
    items.append(MissionItem(CMD_NAV_RETURN_TO_LAUNCH, 2))
    return tuple(items[:n])


# ---------------------------------------------------------------- processes: the vehicle and the relays run apart
import socket  # noqa: E402
import subprocess  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def free_port_block(n: int, start: int = 20000, stop: int = 60000) -> int:
    """A base port b such that UDP ports b+1 .. b+2n are free on 127.0.0.1 now."""
    import random

    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(start, stop - 2 * n - 2)
        socks = []
        try:
            for p in range(base + 1, base + 2 * n + 1):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port block")


def _stop(proc) -> None:
    """End a helper process: SIGTERM, then SIGKILL after 10 s."""
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


def _start_ready(what: str, *args: str):
    """Run this script with ``args`` (one of its helper subcommands) and wait for its ``ready`` line."""
    proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    if not proc.stdout.readline().startswith(b"ready"):
        _stop(proc)
        raise RuntimeError(f"{what} failed: {proc.stderr.read().decode()[-500:]}")
    return proc


@contextmanager
def sim_process(n: int, base_port: int, *extra: str):
    """``missionplan sim`` with n vehicles on base_port+1.. in its own process (its own GIL, like a real vehicle)."""
    proc = subprocess.Popen([sys.executable, "-m", "missionplan", "sim", "--vehicles", str(n), "--base-port",
                             str(base_port), *extra], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        time.sleep(1.0)
        if proc.poll() is not None:
            raise RuntimeError(f"missionplan sim exited: {proc.stderr.read().decode()[-500:]}")
        yield proc
    finally:
        _stop(proc)


@contextmanager
def relay_process(pairs: list[tuple[int, int]], loss: float, dup: float = 0.0, jitter_ms: float = 0.0, seed: int = 1):
    """One process running a :class:`sitl.launch.relay.UdpRelay` per (listen port, vehicle port) pair."""
    spec = ",".join(f"{a}:{b}" for a, b in pairs)
    proc = _start_ready("relay farm", "relay-farm", spec, str(loss), str(dup), str(jitter_ms), str(seed))
    try:
        yield proc
    finally:
        _stop(proc)


def _relay_farm(spec: str, loss: str, dup: str, jitter: str, seed: str) -> None:
    import signal

    sys.path.insert(0, str(ROOT))
    from sitl.launch.relay import Impairment, UdpRelay

    imp = Impairment(loss=float(loss), dup=float(dup), jitter_ms=float(jitter))
    relays = []
    for k, pair in enumerate(spec.split(",")):
        a, b = pair.split(":")
        relays.append(UdpRelay(("127.0.0.1", int(a)), ("127.0.0.1", int(b)), up=imp, down=imp,
                               seed=int(seed) * 1000 + k).start())
    print("ready", flush=True)
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
    try:
        while True:
            time.sleep(1)
    finally:
        for r in relays:
            r.stop()


def clean_download(url: str, timeout_s: float = 10.0, cache: dict | None = None):
    """The vehicle's mission read back over a clean link (the benchmarks' success check).

    With ``cache`` the link stays open for the next check (close it with :func:`close_cache`): a fresh
    link per check would leave the vehicle one more peer to send every message to for its 30 s peer
    timeout, slowing it down for every client measured after it."""
    from sitl.mavlink.link import Link
    from sitl.gcs.transfer import MissionClient

    if cache is None:
        with Link(url) as link:
            return MissionClient(link.wait_vehicle(timeout=timeout_s)).download()
    if url not in cache:
        link = Link(url).open()
        cache[url] = (link, MissionClient(link.wait_vehicle(timeout=timeout_s)))
    return cache[url][1].download()


def drain(conn) -> None:
    """Drop whatever a pymavlink connection has queued (answers meant for other clients)."""
    while conn.recv_match(blocking=False) is not None:
        pass


if __name__ == "__main__" and len(sys.argv) > 1 and sys.argv[1] == "relay-farm":
    _relay_farm(*sys.argv[2:7])


# ---------------------------------------------------------------- a minimal, fast vehicle (client latency shows)
def _fast_vehicle(port: str) -> None:
    """Mission-protocol-only vehicle: MISSION_COUNT -> request 0, each expected item -> next request / ACK.

    Decodes with the raw fast path where it can, answers from the receiving
    loop, heartbeats at 1 Hz: per item it costs a few microseconds, so an
    upload's time is mostly the client's own turnaround.
    """
    import select
    import signal

    sys.path.insert(0, str(ROOT))
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", int(port)))
    mav = mavlink2.MAVLink(None, 1, 1)
    parser = mavlink2.MAVLink(None, 1, 1)
    parser.robust_parsing = True
    peers: set = set()
    state = {"count": 0, "next": 0, "partner": (255, 190)}
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
    print("ready", flush=True)
    next_hb = 0.0
    while True:
        now = time.monotonic()
        if now >= next_hb:
            next_hb = now + 1.0
            hb = mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav)
            for p in peers:
                sock.sendto(hb, p)
        r, _, _ = select.select([sock], [], [], 0.2)
        if not r:
            continue
        data, addr = sock.recvfrom(65535)
        peers.add(addr)
        for m in parser.parse_buffer(data) or []:
            t = m.get_type()
            if t == "MISSION_COUNT":
                state.update(count=m.count, next=0, partner=(m.get_srcSystem(), m.get_srcComponent()))
                sock.sendto(mav.mission_request_int_encode(*state["partner"], 0, 0).pack(mav), addr)
            elif t == "MISSION_ITEM_INT" and state["count"]:
                if m.seq != state["next"]:
                    sock.sendto(mav.mission_ack_encode(*state["partner"], 13, 0).pack(mav), addr)
                    continue
                state["next"] += 1
                if state["next"] >= state["count"]:
                    state["count"] = 0
                    sock.sendto(mav.mission_ack_encode(*state["partner"], 0, 0).pack(mav), addr)
                else:
                    sock.sendto(mav.mission_request_int_encode(*state["partner"], state["next"], 0).pack(mav), addr)


@contextmanager
def fast_vehicle_process(port: int, n: int = 1):
    """n minimal fast vehicles, each in its own process, on UDP ports port .. port+n-1."""
    procs = []
    try:
        for k in range(n):
            procs.append(_start_ready("fast vehicle", "fast-vehicle", str(port + k)))
        yield procs
    finally:
        for proc in procs:
            _stop(proc)


if __name__ == "__main__" and len(sys.argv) > 1 and sys.argv[1] == "fast-vehicle":
    _fast_vehicle(sys.argv[2])


# ---------------------------------------------------------------- the simulated autopilot with a stopwatch (bench_upload --profile)
class _StampedSocket:
    """The vehicle's UDP socket, logging the kernel receive time of each MISSION_ITEM_INT and the send
    time of each MISSION_REQUEST(_INT) (wall clock, the kernel's SO_TIMESTAMPNS clock)."""

    SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)

    def __init__(self, sock, log, sysid):
        import struct

        self._sock, self._log, self._ts, self._id = sock, log, struct.Struct("qq"), sysid
        sock.setsockopt(socket.SOL_SOCKET, self.SO_TIMESTAMPNS, 1)

    def recvfrom(self, n):
        data, anc, _flags, addr = self._sock.recvmsg(n, 64)
        if len(data) > 10 and data[0] == 0xFD and data[7] == 73 and data[8] == 0 and data[9] == 0:
            for _lvl, typ, raw in anc:
                if typ == self.SO_TIMESTAMPNS:
                    sec, ns = self._ts.unpack(raw[:16])
                    self._log.append(("item", self._id, sec + ns * 1e-9))
                    self._log.append(("item_read", self._id, time.time()))
        return data, addr

    def sendto(self, buf, addr):
        if len(buf) > 10 and buf[0] == 0xFD and buf[7] in (40, 51) and buf[8] == 0 and buf[9] == 0:
            self._log.append(("request", self._id, time.time()))
        return self._sock.sendto(buf, addr)

    def __getattr__(self, name):
        return getattr(self._sock, name)


def _profiled_sim(n: str, base_port: str, log_path: str) -> None:
    """``missionplan sim --vehicles n --base-port base_port``'s default vehicles with stamped sockets; the
    log (kind, vehicle id, time) is written on SIGTERM."""
    import json
    import signal

    sys.path.insert(0, str(ROOT))
    from sitl.vehicle import SimFleet, VehicleConfig

    log: list = []
    fleet = SimFleet([VehicleConfig(sysid=k, seed=k) for k in range(1, int(n) + 1)], base_port=int(base_port),
                     speedup=1.0)
    for v in fleet.vehicles:
        v.sock = _StampedSocket(v.sock, log, v.sysid)

    def stop(*_a):
        fleet.stop()
        Path(log_path).write_text(json.dumps(log))
        sys.exit(0)

    signal.signal(signal.SIGTERM, stop)
    fleet.start()
    print("ready", flush=True)
    while True:
        time.sleep(1)


@contextmanager
def profiled_sim_process(n: int, base_port: int, log_path):
    """Like :func:`sim_process`, the vehicles' sockets stamped (``bench_upload.py --profile``)."""
    proc = _start_ready("profiled sim", "profiled-sim", str(n), str(base_port), str(log_path))
    try:
        yield proc
    finally:
        _stop(proc)


if __name__ == "__main__" and len(sys.argv) > 1 and sys.argv[1] == "profiled-sim":
    _profiled_sim(sys.argv[2], sys.argv[3], sys.argv[4])


# ---------------------------------------------------------------- each client in its own process (bench_upload)
def _client_worker(kind: str, url: str) -> None:
    """One client kept connected in its own process, like a ground station application: reads
    ``N SEED`` lines on stdin, uploads :func:`waypoint_mission` (N, SEED), answers one JSON line
    ``RESULT [ok, seconds, note]`` each."""
    import json

    sys.path.insert(0, str(ROOT))
    cache: dict = {}
    mav = conn = None
    if kind == "mavsdk":
        mav = MavsdkGround(url)
    elif kind == "mavwp":
        from pymavlink import mavutil

        conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    elif kind.startswith("missionplan"):
        pipeline = kind == "missionplan-pipeline"
        upload_missionplan(url, waypoint_mission(3), client_cache=cache, pipeline=pipeline)  # connect (as above)
    print("ready", flush=True)
    try:
        for line in sys.stdin:
            n, seed = (int(x) for x in line.split())
            items = waypoint_mission(n, seed=seed)
            if kind.startswith("missionplan"):
                res = upload_missionplan(url, items, client_cache=cache)
            elif kind == "mavsdk":
                res = mav.upload(items)
            else:
                res = upload_mavproxy_style(url, items, conn=conn)
            print("RESULT " + json.dumps(list(res)), flush=True)
    finally:
        if mav is not None:
            mav.close()
        if conn is not None:
            conn.close()
        close_cache(cache)


class ClientProcess:
    """A :func:`_client_worker` process: ``upload(n, seed) -> (ok, seconds, note)``; ``close()``."""

    def __init__(self, kind: str, url: str, timeout_s: float = 30.0):
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "client-worker", kind, url],
                                     cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, bufsize=1)
        line = self.proc.stdout.readline()
        while line and not line.startswith("ready"):  # (MAVSDK logs to stdout)
            line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"{kind} client on {url} failed to start")

    def upload(self, n: int, seed: int):
        import json

        self.proc.stdin.write(f"{n} {seed}\n")
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError("client process died")
            if line.startswith("RESULT "):
                ok, dt, note = json.loads(line[7:])
                return ok, dt, note

    def close(self) -> None:
        try:
            self.proc.stdin.close()
            self.proc.wait(10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()


if __name__ == "__main__" and len(sys.argv) > 1 and sys.argv[1] == "client-worker":
    _client_worker(sys.argv[2], sys.argv[3])
