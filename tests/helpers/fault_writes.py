"""The fault-injection campaign's interrupted commands (issue 8, kinds 7 and 7b).

A ``missionplan export``, ``plan`` or ``upload`` subprocess is interrupted (SIGINT, SIGKILL) while
it writes or uploads; then the files on disk must be the old or the new set or plan, never a
half-written or mixed one, and the vehicle must hold the old or the new mission, or the command
must have said what it holds.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

from sitl.gcs.verify import compare_items

from helpers.fault_runs import WORKERS_WRITE, Run, pool_map, vehicle_config, vehicle_fleet


def run_cli(*argv: str) -> None:
    """Run a missionplan command in this process (set-up: the same code as the subprocesses, no start-up)."""
    import contextlib
    import io

    from missionplan.cli.main import main as cli_main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = cli_main([str(a) for a in argv])
    if rc:
        raise RuntimeError(f"missionplan {' '.join(map(str, argv))}: exit {rc}")


def make_scenario(tmp: Path) -> Path:
    s = tmp / "scen.toml"
    run_cli("generate", s, "--seed", "5", "--vehicles", "3", "--steps", "60", "--cells", "20")
    return s


def dir_state(d: Path, sets: dict) -> tuple[str | None, str]:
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

    scen = make_scenario(tmp)
    mp = [sys.executable, "-m", "missionplan"]
    plans = {}
    for name, method in (("old", "zamboni"), ("new", "gmm-rhc")):
        plans[name] = tmp / f"plan-{name}.json"
        run_cli("plan", scen, "-o", plans[name], "--method", method, "-q")
    rng = random.Random(seed)
    if what == "export":
        sets = {}
        for name in ("old", "new"):
            d = tmp / f"ref-{name}"
            run_cli("export", plans[name], "--scenario", scen, "-o", d)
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
            state, why = dir_state(d, sets)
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
    out = pool_map(one, first, WORKERS_WRITE)
    full = statistics.median(r.seconds for r in out) if out else 1.0
    rest = [(k, full * rng.uniform(0.2, 1.0), 0.0, signal.SIGKILL if k % 4 == 3 else signal.SIGINT)
            for k in range(1, runs, 2)] if not first_write_only else []
    return out + pool_map(one, rest, WORKERS_WRITE)


# ---------------------------------------------------------------- kind 7b: an upload command interrupted

def kind_upload_interrupted(runs: int, seed: int, tmp: Path, how: str = "int", atomic: bool = False) -> list[Run]:
    """Interrupt a ``missionplan upload`` subprocess while the vehicle is receiving (``how``: 'int' one SIGINT,
    'int2' two SIGINTs 50 ms apart (an impatient Ctrl-C Ctrl-C), 'kill' SIGKILL); then: does the vehicle hold
    the old or the new mission, or did the command say what it holds?"""
    from sitl.mavlink.protocol import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION
    from missionplan.export.missionset import load_mission_set

    scen = make_scenario(tmp)
    run_cli("plan", scen, "-o", tmp / "plan.json", "--method", "gmm-rhc", "-q")
    run_cli("export", tmp / "plan.json", "--scenario", scen, "-o", tmp / "set")
    vm = load_mission_set(tmp / "set").vehicles[0]
    rng = random.Random(seed)
    sig = signal.SIGKILL if how == "kill" else signal.SIGINT
    jobs = [(k, rng.uniform(0.0, 0.4), sig) for k in range(runs)]
    with vehicle_fleet(runs, seed, vehicle_config(atomic_upload=atomic)) as fleet:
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

        return pool_map(one, jobs, WORKERS_WRITE)
