"""Fault-injection campaign (issue 8, Show: "faults injected, runs, runs that lost data (0)").

Every run injects one fault into a real transfer (UDP on 127.0.0.1, pymavlink's
codec, the simulated autopilot of ``sitl/vehicle``, missionplan's own clients)
or into a real ``missionplan`` subprocess, and then judges the result from the
ground truth (the simulated vehicle's stored mission, the files on disk):

* **success**: the run ended the way the fault kind demands (an upload that
  reports success and equals the vehicle's mission; a kill that fails with the
  vehicle's holdings named and then succeeds on retry; a rejected stranger...).
* **lost data** (must be 0): the vehicle holds a mission that is neither the old
  one nor the complete new one and the client did not say so (``TransferError``
  naming exactly what the vehicle holds), or the client reported success and
  the vehicle's mission differs, or a file on disk is half-written, unreadable
  or a mix of two writes after an interruption.

Old missions are pre-loaded on every vehicle so "the old one" is a real
mission, and each run's new mission is distinct (seeded). Uploads of one fault
kind run concurrently (one vehicle each), so the median time includes the
contention of N simultaneous transfers on a 2-core machine.

    python tools/bench_faults.py [--runs 20] [--kinds loss10 relay30 kill ...] [--seed 1] [-v]

Prints one Markdown table row per fault kind; exit code 0 only when no run lost data.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

from upload_peers import waypoint_mission  # noqa: E402

from sitl.mavlink.link import Link, LinkError  # noqa: E402
from sitl.launch.relay import Impairment, UdpRelay  # noqa: E402
from sitl.gcs.transfer import MissionClient, TransferError  # noqa: E402
from sitl.gcs.transfer_engine import NO_PROGRESS_TIMEOUT_S  # noqa: E402
from sitl.gcs.verify import compare_items  # noqa: E402
from sitl.vehicle import SimFleet, VehicleConfig  # noqa: E402

N_ITEMS = 201  # issue 11's case: home + take-off + 198 + RTL
OLD_ITEMS = 30  # the mission every vehicle holds before the run
VEHICLE_WAIT_S = 5.0
KILL_WINDOW_S = (0.15, 0.9)  # kill at a uniform moment of this window after the upload started (201 items ~1.2 s)
REVIVE_AFTER_S = NO_PROGRESS_TIMEOUT_S + 1.0  # revived after the client gave up, while it asks what is on board
WORKERS_WRITE = 3  # concurrent `missionplan` subprocesses in the interrupted-write runs


@dataclass
class Run:
    """One run: did it end as demanded, did it lose data, how long, what happened."""

    ok: bool
    lost: bool
    seconds: float
    note: str = ""


# ---------------------------------------------------------------- judging

def judge_upload(old, new, held, ok: bool, err: TransferError | None) -> tuple[bool, str]:
    """(lost, note) for one upload: issue 8's definition of lost data, from the vehicle's ground truth."""
    if ok:
        d = compare_items(new, held)
        return (bool(d), "" if not d else f"client said success, vehicle differs: {d[0]}")
    if not compare_items(old, held) or not compare_items(new, held):
        return False, "old or new mission intact"
    if err is not None and err.held_items == len(held):
        return False, f"partial mission of {len(held)} items, named by the client"
    said = None if err is None else err.held_items
    return True, f"SILENT half mission: vehicle holds {len(held)} items, client said {said}"


def upload(url: str, items, retries: int = 2, key: bytes | None = None, source_system: int = 255,
           verify: bool = True, tlog: str | None = None, blind_sysid: int | None = None, on_start=None):
    """(ok, seconds, TransferError or None, exception text) for one upload with a fresh client.

    ``blind_sysid``: do not wait for a HEARTBEAT, talk to that system id at once (a client the
    vehicle does not answer still tries its upload); ``on_start()`` is called as the upload starts."""
    t0 = time.monotonic()
    try:
        with Link(url, signing_key=key, source_system=source_system, tlog=tlog) as link:
            vl = link.vehicle(blind_sysid) if blind_sysid else link.wait_vehicle(timeout=VEHICLE_WAIT_S)
            client = MissionClient(vl, retries=retries)
            t0 = time.monotonic()
            if on_start is not None:
                on_start()
            client.upload(items, verify=verify)
        return True, time.monotonic() - t0, None, ""
    except TransferError as exc:
        return False, time.monotonic() - t0, exc, str(exc)
    except LinkError as exc:
        return False, time.monotonic() - t0, None, f"link: {exc}"


def _url(port: int) -> str:
    return f"udpout:127.0.0.1:{port}"


def _config(**kw) -> VehicleConfig:
    """ArduPilot's mission protocol (1 s re-request, 8 s cancel, 5.7 ms per item, non-atomic), booted at once."""
    base = dict(first_heartbeat_s=0.0, storage_ready_s=0.0, ekf_ready_s=0.0)
    base.update(kw)
    return VehicleConfig.ardupilot_like(**base)


def _fleet(n: int, seed: int, config: VehicleConfig | None = None, faults: dict | None = None) -> SimFleet:
    fleet = SimFleet(n, base_port=0, speedup=1.0, seed=seed, config=config or _config(), faults=faults)
    for v in fleet.vehicles:
        v.load_mission(waypoint_mission(OLD_ITEMS, seed=9000 + v.sysid))
    return fleet


def _pool(fn, jobs, workers=None):
    with ThreadPoolExecutor(workers or max(1, len(jobs))) as pool:
        return list(pool.map(fn, jobs))


# ---------------------------------------------------------------- kinds 1, 2, 8: uploads under link faults

def kind_link(runs: int, seed: int, faults: dict, n_items: int = N_ITEMS, config=None) -> list[Run]:
    """Kind 1/8: the vehicle's own fault injection (both ways), one vehicle per run, all runs at once."""
    with _fleet(runs, seed, config, faults) as fleet:
        time.sleep(0.1)

        def one(v):
            old, new = v.mission, waypoint_mission(n_items, seed=seed * 1000 + v.sysid)
            ok, dt, err, text = upload(_url(v.port), new)
            lost, note = judge_upload(old, new, v.mission, ok, err)
            return Run(ok, lost, dt, note if lost or ok else text)

        return _pool(one, fleet.vehicles)


def kind_relay(runs: int, seed: int, imp: Impairment) -> list[Run]:
    """Kind 2: the same faults from ``missionplan relay``'s UdpRelay (vehicle link clean), one relay per run."""
    with _fleet(runs, seed) as fleet:
        relays = [UdpRelay("127.0.0.1:0", f"127.0.0.1:{v.port}", up=imp, down=imp, seed=seed * 100 + v.sysid).start()
                  for v in fleet.vehicles]
        try:
            def one(k):
                v, r = fleet.vehicles[k], relays[k]
                old, new = v.mission, waypoint_mission(N_ITEMS, seed=seed * 1000 + v.sysid)
                ok, dt, err, text = upload(_url(r.listen_address[1]), new)
                lost, note = judge_upload(old, new, v.mission, ok, err)
                return Run(ok, lost, dt, note if lost or ok else text)

            return _pool(one, range(runs))
        finally:
            for r in relays:
                r.stop()


# ---------------------------------------------------------------- kind 3: vehicle killed mid-upload

def kind_kill(runs: int, seed: int, atomic: bool) -> list[Run]:
    """Kill mid-upload, revive after the client gave up: the failure names the holdings, a retry succeeds."""
    rng = random.Random(seed)
    kill_at = [rng.uniform(*KILL_WINDOW_S) for _ in range(runs)]
    with _fleet(runs, seed, _config(atomic_upload=atomic)) as fleet:
        time.sleep(0.1)

        def one(k):
            v = fleet.vehicles[k]
            old, new = v.mission, waypoint_mission(N_ITEMS, seed=seed * 1000 + v.sysid)
            t0 = time.monotonic()
            timer = threading.Timer(kill_at[k], v.kill)
            revive = threading.Timer(kill_at[k] + REVIVE_AFTER_S, v.revive)
            ok1, _, err, text = upload(_url(v.port), new, retries=0, on_start=lambda: (timer.start(), revive.start()))
            revive.join()
            lost1, note1 = judge_upload(old, new, v.mission, ok1, err)
            if ok1:  # the whole upload beat the kill: nothing to judge about the failure message
                return Run(False, lost1, time.monotonic() - t0, "upload finished before the kill")
            held = v.mission
            named = err is not None and err.held_items == len(held)
            # atomic: the old mission stays; ArduPilot-like: the part received so far, said as such
            as_expected = not compare_items(old, held) if atomic else len(held) < len(new)
            ok2, _, err2, text2 = upload(_url(v.port), new, retries=2)
            lost2, note2 = judge_upload(old, new, v.mission, ok2, err2)
            good = named and as_expected and ok2
            note = note1 if lost1 else note2 if lost2 else text + ("" if ok2 else f"; retry: {text2}")
            return Run(good, lost1 or lost2, time.monotonic() - t0, note)

        return _pool(one, range(runs))


# ---------------------------------------------------------------- kind 4: ArduPilot boot

def kind_boot(runs: int, seed: int) -> list[Run]:
    """Upload started the moment the vehicle boots (first HEARTBEAT at 1 s, NO_SPACE until 2 s)."""
    fleet = SimFleet(runs, base_port=0, speedup=1.0, seed=seed, config=VehicleConfig.ardupilot_like())
    ports = [v.port for v in fleet.vehicles]
    with fleet:
        def one(k):
            v = fleet.vehicles[k]
            old, new = v.mission, waypoint_mission(N_ITEMS, seed=seed * 1000 + v.sysid)
            t0 = time.monotonic()
            ok, _, err, text = upload(_url(ports[k]), new)
            lost, note = judge_upload(old, new, v.mission, ok, err)
            return Run(ok, lost, time.monotonic() - t0, note if lost or ok else text)

        return _pool(one, range(runs))


# ---------------------------------------------------------------- kind 5: a second ground station mid-transfer

def kind_second_gcs(runs: int, seed: int) -> list[Run]:
    """GCS A (system 255) uploads; GCS B (system 250) starts its own upload mid-transfer.

    Well-defined end: the vehicle holds the old mission, A's or B's complete one, and if
    anyone reported success, the mission of the one whose success came last."""
    rng = random.Random(seed)
    delays = [rng.uniform(0.1, 0.8) for _ in range(runs)]
    with _fleet(runs, seed) as fleet:
        time.sleep(0.1)

        def one(k):
            v = fleet.vehicles[k]
            old = v.mission
            a, b = waypoint_mission(N_ITEMS, seed=seed * 1000 + v.sysid), waypoint_mission(N_ITEMS - 40, seed=77 + k)
            res = {}

            def go(name, items, sysid, delay):
                time.sleep(delay)
                ok, dt, err, text = upload(_url(v.port), items, source_system=sysid)
                res[name] = (ok, time.monotonic(), err, text)

            t0 = time.monotonic()
            ts = [threading.Thread(target=go, args=("A", a, 255, 0.0)),
                  threading.Thread(target=go, args=("B", b, 250, delays[k]))]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
            held = v.mission
            which = [n for n, m in (("old", old), ("A", a), ("B", b)) if not compare_items(m, held)]
            winners = sorted((r[1], n) for n, r in res.items() if r[0])
            if not which:
                said = {n: (r[2].held_items if r[2] is not None else None) for n, r in res.items()}
                named = any(h == len(held) for h in said.values())
                lost = not named
                note = f"vehicle holds {len(held)} items (neither old, A nor B); clients said {said}"
            elif winners and winners[-1][1] not in which:
                lost, note = True, f"{winners[-1][1]} reported success last but the vehicle holds {which}"
            else:
                lost, note = False, f"vehicle holds {which[0]}; " + ", ".join(
                    f"{n}: {'ok' if r[0] else r[3][:80]}" for n, r in sorted(res.items()))
            ok = bool(which) and bool(winners)
            return Run(ok, lost, time.monotonic() - t0, note)

        return _pool(one, range(runs))


# ---------------------------------------------------------------- kind 6: signed link

def _replay(tlog: Path, port: int, sysid: int = 255) -> int:
    """Send again every packet that system ``sysid`` sent in ``tlog``; returns how many."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog), notimestamps=False)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n = 0
    try:
        while True:
            m = conn.recv_match(blocking=False)
            if m is None:
                break
            if m.get_srcSystem() == sysid and m.get_type() != "BAD_DATA":
                sock.sendto(m.get_msgbuf(), ("127.0.0.1", port))
                n += 1
                if n % 20 == 0:
                    time.sleep(0.002)
    finally:
        sock.close()
        conn.close()
    return n


SIGNING_MODES = ("wrong key", "unsigned", "right key + replay")


def kind_signing(runs: int, seed: int, tmp: Path, modes: tuple[str, ...] = SIGNING_MODES) -> list[Run]:
    """Vehicle with a key: a wrong key and an unsigned client change nothing, the right key uploads,
    the right client's packets replayed later change nothing."""
    rng = random.Random(seed)
    key = bytes(rng.randrange(256) for _ in range(32))
    wrong = bytes(rng.randrange(256) for _ in range(32))
    with _fleet(runs, seed, _config(signing_key=key)) as fleet:
        time.sleep(0.1)

        def one(k):
            v = fleet.vehicles[k]
            old = v.mission
            t0 = time.monotonic()
            mode = modes[k % len(modes)]
            new = waypoint_mission(N_ITEMS, seed=seed * 1000 + v.sysid)
            if mode != "right key + replay":
                ok, _, err, text = upload(_url(v.port), new, retries=0, key=wrong if mode == "wrong key" else None,
                                          blind_sysid=v.sysid)
                lost = bool(compare_items(old, v.mission))
                return Run(not ok and not lost, lost, time.monotonic() - t0,
                           f"{mode}: {'ACCEPTED?!' if ok else text[:90]}")
            log = tmp / f"sign-{k}.tlog"
            ok1, _, err1, text1 = upload(_url(v.port), new, key=key, tlog=str(log))
            lost1, note1 = judge_upload(old, new, v.mission, ok1, err1)
            newer = waypoint_mission(OLD_ITEMS + 7, seed=5000 + k)
            ok2, _, err2, text2 = upload(_url(v.port), newer, key=key)
            quiet_until = time.monotonic() + 5.0  # the second client's last packets (its final download ACK) first
            taken0 = -1
            while taken0 != v.stats["rx_messages"] and time.monotonic() < quiet_until:
                taken0 = v.stats["rx_messages"]
                time.sleep(0.3)
            before, taken0 = v.mission, v.stats["rx_messages"]
            sent = _replay(log, v.port)
            time.sleep(1.5)  # the vehicle would have taken the replayed COUNT and items by now
            taken = v.stats["rx_messages"] - taken0  # replayed packets the vehicle accepted
            replay_changed = bool(compare_items(before, v.mission))
            good = ok1 and ok2 and not replay_changed and sent > N_ITEMS and taken == 0
            return Run(good, lost1 or replay_changed, time.monotonic() - t0,
                       f"{mode}: {sent} packets replayed, {taken} accepted, "
                       f"mission {'CHANGED' if replay_changed else 'unchanged'}"
                       + ("" if ok1 and ok2 else f"; {text1 or text2}"))

        return _pool(one, range(runs))


# ---------------------------------------------------------------- kind 7: interrupted writes

def _cli(*argv: str) -> None:
    """Run a missionplan command in this process (set-up: the same code as the subprocesses, no start-up)."""
    import contextlib
    import io

    from missionplan.cli.main import main as cli_main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = cli_main([str(a) for a in argv])
    if rc:
        raise RuntimeError(f"missionplan {' '.join(map(str, argv))}: exit {rc}")


def _scenario(tmp: Path) -> Path:
    s = tmp / "scen.toml"
    _cli("generate", s, "--seed", "5", "--vehicles", "3", "--steps", "60", "--cells", "20")
    return s


def _dir_state(d: Path, sets: dict) -> tuple[str | None, str]:
    """Which complete mission set ``d`` is ('old'/'new'), or None with what is wrong."""
    from missionplan.core.errors import InputError
    from missionplan.export.missionset import load_mission_set

    try:
        ms = load_mission_set(d)
    except (InputError, ValueError, OSError) as exc:
        return None, f"unreadable: {exc}"[:160]
    got = {vm.vehicle_id: vm for vm in ms.vehicles}
    names = []
    for vid, vm in got.items():
        match = [n for n, s in sets.items() if vid in s and not compare_items(s[vid].mission, vm.mission)
                 and not compare_items(s[vid].fence, vm.fence, 1)]
        names.append(tuple(match))
    common = set(names[0]).intersection(*names[1:]) if names else set()
    plan_ok = [n for n, s in sets.items() if s["plan"] == ms.plan.to_dict()]
    both = common.intersection(plan_ok)
    if both:
        return sorted(both)[0], ""
    return None, f"a mix: vehicles {names}, plan copy {plan_ok}"


def _plan_content(plan) -> dict:
    """A plan's JSON without its run time (two runs of the same planner differ only there)."""
    d = plan.to_dict()
    d.pop("runtime_s", None)
    return d


def _snapshot(path: Path) -> frozenset:
    """(name, mtime_ns, size) of a file, or of every file in a directory (what a write changes)."""
    try:
        entries = list(os.scandir(path)) if path.is_dir() else [path]
        return frozenset((Path(e).name, os.stat(e).st_mtime_ns, os.stat(e).st_size) for e in entries)
    except OSError:
        return frozenset()


def _interrupt(cmd: list[str], at_s: float | None, sig: int, watch: Path, after_write_s: float = 0.0,
               limit_s: float = 60.0) -> tuple[float, int, str]:
    """Run ``cmd``; send ``sig`` after ``at_s`` seconds, or (``at_s`` None) ``after_write_s`` after the first
    change under ``watch`` (polled every ~0.5 ms: the kill lands while the files are being written)."""
    before = _snapshot(watch)
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    when = "at a random moment"
    try:
        if at_s is not None:
            p.wait(timeout=at_s)
        else:
            while p.poll() is None and time.monotonic() - t0 < limit_s:
                if _snapshot(watch) != before:
                    time.sleep(after_write_s)
                    when = f"{after_write_s * 1000:.0f} ms after its first write"
                    break
                time.sleep(0.0005)
            p.wait(timeout=0)
    except subprocess.TimeoutExpired:
        p.send_signal(sig)
    rc = p.wait()
    return time.monotonic() - t0, rc, when


def kind_writes(runs: int, seed: int, tmp: Path, what: str, first_write_only: bool = False) -> list[Run]:
    """SIGINT/SIGKILL a ``missionplan export`` or ``missionplan plan`` at a random moment; then parse the files.

    ``first_write_only``: every run is interrupted just after its first change on disk (no calibration)."""
    from missionplan.export.missionset import load_mission_set
    from missionplan.core.plan import Plan

    scen = _scenario(tmp)
    mp = [sys.executable, "-m", "missionplan"]
    plans = {}
    for name, method in (("old", "zamboni"), ("new", "gmm-rhc")):
        plans[name] = tmp / f"plan-{name}.json"
        _cli("plan", scen, "-o", plans[name], "--method", method, "-q")
    rng = random.Random(seed)
    if what == "export":
        sets = {}
        for name in ("old", "new"):
            d = tmp / f"ref-{name}"
            _cli("export", plans[name], "--scenario", scen, "-o", d)
            ms = load_mission_set(d)
            sets[name] = {vm.vehicle_id: vm for vm in ms.vehicles}
            sets[name]["plan"] = ms.plan.to_dict()
    else:
        refs = {n: _plan_content(Plan.load(p)) for n, p in plans.items()}

    def one(job):
        k, at, after, sig = job
        if what == "export":
            d = tmp / f"run-{k}" / "ref-old"  # same depth as the references: same relative scenario path
            shutil.copytree(tmp / "ref-old", d)
            # watch the set's parent: an export may write beside the set (a staging folder) before touching it
            dt, rc, when = _interrupt(mp + ["export", str(plans["new"]), "--scenario", str(scen), "-o", str(d)],
                                      at, sig, d.parent, after)
            state, why = _dir_state(d, sets)
        else:
            (tmp / f"run-{k}").mkdir()
            f = tmp / f"run-{k}" / "plan.json"
            shutil.copyfile(plans["old"], f)
            dt, rc, when = _interrupt(mp + ["plan", str(scen), "-o", str(f), "--method", "gmm-rhc", "-q"], at, sig,
                                      f.parent, after)
            try:
                got = _plan_content(Plan.load(f))
                match = [n for n, r in refs.items() if r == got]
                state, why = (match[0], "") if match else (None, "parses but is neither the old nor the new plan")
            except Exception as exc:  # noqa: BLE001 - any failure to parse is lost data here
                state, why = None, f"unreadable: {type(exc).__name__}: {exc}"[:160]
        sname = "SIGKILL" if sig == signal.SIGKILL else "SIGINT"
        where = d.parent if what == "export" else f.parent
        litter = len(list(Path(where).glob(".*.tmp")))  # fileio's temp files a SIGKILL leaves (harmless, untidy)
        return Run(state is not None, state is None, dt,
                   f"{sname} {when} ({dt:.2f} s, rc {rc}): {state or why}" + (f"; {litter} temp files left" if litter
                                                                               else ""))

    # half the runs interrupted within 20 ms of their first change on disk (the files are being written then);
    # the others at a random moment of a whole run (its length: the median of the first half's runs)
    first = [(k, None, rng.uniform(0.0, 0.02), signal.SIGKILL if k % 4 == 0 else signal.SIGINT)
             for k in range(0, runs, 1 if first_write_only else 2)]
    out = _pool(one, first, WORKERS_WRITE)
    full = statistics.median(r.seconds for r in out) if out else 1.0
    rest = [(k, full * rng.uniform(0.2, 1.0), 0.0, signal.SIGKILL if k % 4 == 3 else signal.SIGINT)
            for k in range(1, runs, 2)] if not first_write_only else []
    return out + _pool(one, rest, WORKERS_WRITE)


# ---------------------------------------------------------------- kind 7b: an upload command interrupted

def kind_upload_interrupted(runs: int, seed: int, tmp: Path, how: str = "int", atomic: bool = False) -> list[Run]:
    """Interrupt a ``missionplan upload`` subprocess while the vehicle is receiving (``how``: 'int' one SIGINT,
    'int2' two SIGINTs 50 ms apart (an impatient Ctrl-C Ctrl-C), 'kill' SIGKILL); then: does the vehicle hold
    the old or the new mission, or did the command say what it holds?"""
    from sitl.mavlink.protocol import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION
    from missionplan.export.missionset import load_mission_set

    scen = _scenario(tmp)
    _cli("plan", scen, "-o", tmp / "plan.json", "--method", "gmm-rhc", "-q")
    _cli("export", tmp / "plan.json", "--scenario", scen, "-o", tmp / "set")
    vm = load_mission_set(tmp / "set").vehicles[0]
    rng = random.Random(seed)
    sig = signal.SIGKILL if how == "kill" else signal.SIGINT
    jobs = [(k, rng.uniform(0.0, 0.4), sig) for k in range(runs)]
    with _fleet(runs, seed, _config(atomic_upload=atomic)) as fleet:
        def one(job):
            k, after, sig = job
            v = fleet.vehicles[k]
            old = {MISSION_TYPE_MISSION: v.mission, MISSION_TYPE_FENCE: v.fence}
            rx0 = v.server.stats["items_rx"]
            cmd = [sys.executable, "-m", "missionplan", "upload", str(tmp / "set"), "--vehicles", str(vm.vehicle_id),
                   "--connect", f"{vm.vehicle_id}=udpout:127.0.0.1:{v.port}", "--verify"]
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            t0 = time.monotonic()
            while p.poll() is None and v.server.stats["items_rx"] == rx0 and time.monotonic() - t0 < 60:
                time.sleep(0.0005)
            time.sleep(after)
            if p.poll() is None:
                p.send_signal(sig)
                if how == "int2":
                    time.sleep(0.05)
                    if p.poll() is None:
                        p.send_signal(sig)
            said = p.communicate()[0]
            time.sleep(0.3)  # datagrams in flight
            held = {MISSION_TYPE_MISSION: v.mission, MISSION_TYPE_FENCE: v.fence}
            lost, notes = False, []
            for mt, name in ((MISSION_TYPE_MISSION, "mission"), (MISSION_TYPE_FENCE, "fence")):
                new = vm.items(mt)
                if not compare_items(new, held[mt], mt):
                    notes.append(f"{name} new")
                elif not compare_items(old[mt], held[mt], mt):
                    notes.append(f"{name} old")
                elif f"holds {len(held[mt])} items" in said:
                    notes.append(f"{name} partial ({len(held[mt])} items), said so")
                else:
                    lost = True
                    notes.append(f"{name}: SILENT partial, {len(held[mt])} of {len(new)} items")
            sname = {"kill": "SIGKILL", "int": "SIGINT", "int2": "SIGINT x2"}[how]
            last = said.strip().splitlines()[-1] if said.strip() else ""
            return Run(p.returncode == 0 or not lost, lost, time.monotonic() - t0,
                       f"{sname} {after * 1000:.0f} ms into the upload (rc {p.returncode}): {', '.join(notes)}; "
                       f"said: {last[:100]!r}")

        return _pool(one, jobs, WORKERS_WRITE)


# ---------------------------------------------------------------- kind 9: vehicle lost mid-flight

def kind_fly(runs: int, seed: int) -> tuple[list[Run], dict]:
    """3 vehicles fly a small plan at speedup 25; vehicle 2 is killed mid-search; with and without replanning."""
    sys.path.insert(0, str(ROOT / "tests"))
    from flight_helpers import fleet_for, small_case

    from missionplan.export.build import MissionOptions
    from missionplan.flight.fly import FlyOptions, fly_missions

    scen, plan, ms = small_case(n_vehicles=3, steps=50)
    out, payoffs = [], {"with": [], "without": [], "planned_with": [], "planned_without": []}
    for k in range(runs):
        for replan in (True, False):
            with fleet_for(ms.values(), speedup=25) as fleet:
                def kill():
                    v = fleet.by_sysid(2)
                    end = time.monotonic() + 120
                    while not (v.mode == "AUTO" and v.nav.current >= ms[2].search_seq[0] + 4 + k) \
                            and time.monotonic() < end:
                        time.sleep(0.005)
                    v.kill()

                threading.Thread(target=kill, daemon=True).start()
                t0 = time.monotonic()
                r = fly_missions(plan, scen, ms, {v.sysid: _url(v.port) for v in fleet.vehicles},
                                 FlyOptions(timekeeping="speed", replan=replan, live_view=False,
                                            mission_options=MissionOptions(sync_margin_s=2.0)))
                dt = time.monotonic() - t0
                held = {v.sysid: v.mission for v in fleet.vehicles}
            done = r.vehicle(1).completed and r.vehicle(3).completed and r.vehicle(2).lost
            lost, note = False, ""
            if replan:
                evs = r.extra.get("replan", [])
                ev = evs[0] if evs else {}
                ups = ev.get("uploads", {})
                lost = any(u.get("ok") and len(held[int(vid)]) != u["items"] for vid, u in ups.items())
                done = done and bool(ev.get("ok")) and all(u.get("ok") for u in ups.values())
                payoffs["planned_with"].append(ev.get("payoff_with"))
                payoffs["planned_without"].append(ev.get("payoff_without"))
                note = f"replanned, uploads {sorted(ups)}"
            payoffs["with" if replan else "without"].append(r.flown_payoff_clock)
            out.append(Run(done, lost, dt, f"replan={replan}: flown payoff {r.flown_payoff_clock:.3f}; {note}"))
    return out, payoffs


# ---------------------------------------------------------------- campaign

LINK_CASES = {
    "loss10": ("upload 201 items, 10 % loss each way (vehicle)", dict(loss_rx=0.1, loss_tx=0.1)),
    "loss20": ("upload 201 items, 20 % loss each way (vehicle)", dict(loss_rx=0.2, loss_tx=0.2)),
    "loss30": ("upload 201 items, 30 % loss each way (vehicle)", dict(loss_rx=0.3, loss_tx=0.3)),
    "loss30dj": ("upload 201, 30 % loss + 10 % dup + 20 ms jitter (vehicle)",
                 dict(loss_rx=0.3, loss_tx=0.3, dup_rx=0.1, dup_tx=0.1, jitter_ms_rx=20, jitter_ms_tx=20)),
    "reorder": ("upload 201, 30 % reordered + 10 % loss each way (vehicle)",
                dict(reorder_rx=0.3, reorder_tx=0.3, loss_rx=0.1, loss_tx=0.1)),
}
RELAY_CASES = {
    "relay10": ("upload 201, 10 % loss each way (relay)", Impairment(loss=0.1)),
    "relay20": ("upload 201, 20 % loss each way (relay)", Impairment(loss=0.2)),
    "relay30": ("upload 201, 30 % loss each way (relay)", Impairment(loss=0.3)),
    "relay30dj": ("upload 201, 30 % loss + 10 % dup + 20 ms jitter (relay)",
                  Impairment(loss=0.3, dup=0.1, jitter_ms=20.0)),
    "relayreorder": ("upload 201, 10 % loss + 5 ms delay + 40 ms jitter: reordering (relay)",
                     Impairment(loss=0.1, delay_ms=5.0, jitter_ms=40.0)),
}
OTHER = {
    "kill": "vehicle killed mid-upload, revived; atomic store",
    "kill-partial": "vehicle killed mid-upload, revived; ArduPilot-like partial store",
    "boot": "upload at ArduPilot-like boot (NO_SPACE for 2 s)",
    "gcs2": "second ground station (system 250) uploads mid-transfer",
    "signing": "signed vehicle: wrong key / unsigned / right key + replay",
    "export": "`missionplan export` over an old set, SIGINT/SIGKILL at its first write or a random moment",
    "plan": "`missionplan plan -o` over an old plan, SIGINT/SIGKILL at its first write or a random moment",
    "upload-int": "`missionplan upload` SIGINT mid-transfer (ArduPilot-like partial store)",
    "upload-int2": "`missionplan upload` SIGINT twice, 50 ms apart, mid-transfer (ArduPilot-like store)",
    "upload-kill": "`missionplan upload` SIGKILL mid-transfer (ArduPilot-like partial store)",
    "upload-kill-atomic": "`missionplan upload` SIGKILL mid-transfer (atomic store)",
    "load": "20 vehicles x 500 items at 20 % loss, concurrently",
    "fly": "vehicle killed mid-flight, `fly --replan` vs carrying on",
}
KINDS = list(LINK_CASES) + list(RELAY_CASES) + list(OTHER)
CONCURRENT = ("kill", "kill-partial", "signing")  # these mostly wait out the 9 s no-progress timeout: run at once


def run_kind(kind: str, runs: int, seed: int, tmp: Path):
    """The runs of one fault kind (and extra numbers for the fly case)."""
    if kind in LINK_CASES:
        return kind_link(runs, seed, LINK_CASES[kind][1]), None
    if kind in RELAY_CASES:
        return kind_relay(runs, seed, RELAY_CASES[kind][1]), None
    if kind in ("kill", "kill-partial"):
        return kind_kill(runs, seed, atomic=kind == "kill"), None
    if kind == "boot":
        return kind_boot(runs, seed), None
    if kind == "gcs2":
        return kind_second_gcs(runs, seed), None
    if kind == "signing":
        return kind_signing(runs, seed, tmp), None
    if kind in ("export", "plan"):
        return kind_writes(runs, seed, tmp, kind), None
    if kind.startswith("upload-"):
        how = kind.split("-")[1]
        return kind_upload_interrupted(max(2, runs // 2), seed, tmp, how, atomic=kind.endswith("atomic")), None
    if kind == "load":
        return kind_link(20, seed, dict(loss_rx=0.2, loss_tx=0.2), n_items=500), None
    if kind == "fly":
        return kind_fly(max(1, runs // 20), seed)
    raise ValueError(kind)


def title(kind: str) -> str:
    """Row label of a fault kind."""
    return (LINK_CASES.get(kind) or RELAY_CASES.get(kind) or (OTHER[kind],))[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs per fault kind (load: always 20 vehicles; "
                    "upload-*: runs // 2; fly: runs // 20 flights each way)")
    ap.add_argument("--kinds", nargs="+", default=KINDS, choices=KINDS)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("-v", "--verbose", action="store_true", help="print every run's note")
    args = ap.parse_args(argv)
    extras = {}
    t_all = time.monotonic()
    done: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as td:
        for kind in args.kinds:
            if kind in done:
                continue
            group = [k for k in CONCURRENT if k in args.kinds] if kind in CONCURRENT else [kind]
            t0 = time.monotonic()
            for k in group:
                (Path(td) / k).mkdir()
            outs = _pool(lambda k: run_kind(k, args.runs, args.seed, Path(td) / k), group)
            for k, (res, extra) in zip(group, outs):
                done[k] = res
                if extra:
                    extras[k] = extra
                n_ok, n_lost = sum(r.ok for r in res), sum(r.lost for r in res)
                print(f"  {k:12s} {n_ok}/{len(res)} ok, {n_lost} lost ({time.monotonic() - t0:.0f} s"
                      f"{', run together with ' + ', '.join(set(group) - {k}) if len(group) > 1 else ''})",
                      file=sys.stderr, flush=True)
                for r in res:
                    if args.verbose or r.lost or not r.ok:
                        print(f"    {'LOST ' if r.lost else ''}{'ok' if r.ok else 'FAIL'} {r.seconds:.2f} s: {r.note}",
                              file=sys.stderr, flush=True)
    rows = [(k, done[k]) for k in args.kinds if k in done]
    print(f"Fault-injection campaign (tools/bench_faults.py --runs {args.runs} --seed {args.seed}), "
          f"{time.monotonic() - t_all:.0f} s; median time per run")
    print()
    print("| fault injected | runs | successes | runs that lost data | median time |")
    print("|---|---|---|---|---|")
    for kind, res in rows:
        med = statistics.median(r.seconds for r in res) if res else float("nan")
        print(f"| {title(kind)} | {len(res)} | {sum(r.ok for r in res)} | {sum(r.lost for r in res)} | {med:.2f} s |")
    if "fly" in extras:
        p = extras["fly"]
        f = lambda xs: ", ".join("n/a" if x is None else f"{x:.3f}" for x in xs)  # noqa: E731
        print()
        print(f"Vehicle lost mid-flight: flown payoff with replanning {f(p['with'])}, carrying on without "
              f"{f(p['without'])} (replanner's estimates: with {f(p['planned_with'])}, "
              f"without {f(p['planned_without'])})")
    return 0 if all(not r.lost for _, res in rows for r in res) else 1


if __name__ == "__main__":
    sys.exit(main())
