"""The fault-injection campaign's runs and their judge (issue 8): uploads under faults, in this process.

Every run injects one fault into a real transfer (UDP on 127.0.0.1, pymavlink's codec, the
simulated autopilot of ``sitl/vehicle``, missionplan's own clients) and judges the result
from the ground truth, the simulated vehicle's stored mission (:func:`judge_upload`).
The kinds that interrupt ``missionplan`` subprocesses are in :mod:`helpers.fault_writes`;
the campaign (fault kinds, :func:`helpers.fault_campaign.run_kind`) in :mod:`helpers.fault_campaign`.
"""

from __future__ import annotations

import random
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from sitl.mavlink.link import Link, LinkError
from sitl.launch.relay import Impairment, UdpRelay
from sitl.gcs.transfer import MissionClient, TransferError
from sitl.gcs.transfer_engine import NO_PROGRESS_TIMEOUT_S
from sitl.gcs.verify import compare_items
from sitl.vehicle import SimFleet, VehicleConfig

from helpers import sim_missions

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


def vehicle_url(port: int) -> str:
    """The uploader's URL of a simulated vehicle on ``port``."""
    return f"udpout:127.0.0.1:{port}"


def vehicle_config(**kw) -> VehicleConfig:
    """ArduPilot's mission protocol (1 s re-request, 8 s cancel, 5.7 ms per item, non-atomic), booted at once."""
    base = dict(first_heartbeat_s=0.0, storage_ready_s=0.0, ekf_ready_s=0.0)
    base.update(kw)
    return VehicleConfig.ardupilot_like(**base)


def vehicle_fleet(n: int, seed: int, config: VehicleConfig | None = None, faults: dict | None = None) -> SimFleet:
    """``n`` simulated vehicles, each holding an old mission of OLD_ITEMS items."""
    fleet = SimFleet(n, base_port=0, speedup=1.0, seed=seed, config=config or vehicle_config(), faults=faults)
    for v in fleet.vehicles:
        v.load_mission(sim_missions.mission(OLD_ITEMS, seed=9000 + v.sysid))
    return fleet


def pool_map(fn, jobs, workers=None):
    """``fn`` over ``jobs`` in a thread each (or ``workers`` threads), results in order."""
    with ThreadPoolExecutor(workers or max(1, len(jobs))) as pool:
        return list(pool.map(fn, jobs))


# ---------------------------------------------------------------- kinds 1, 2, 8: uploads under link faults

def kind_link(runs: int, seed: int, faults: dict, n_items: int = N_ITEMS, config=None) -> list[Run]:
    """Kind 1/8: the vehicle's own fault injection (both ways), one vehicle per run, all runs at once."""
    with vehicle_fleet(runs, seed, config, faults) as fleet:
        time.sleep(0.1)

        def one(v):
            old, new = v.mission, sim_missions.mission(n_items, seed=seed * 1000 + v.sysid)
            ok, dt, err, text = upload(vehicle_url(v.port), new)
            lost, note = judge_upload(old, new, v.mission, ok, err)
            return Run(ok, lost, dt, note if lost or ok else text)

        return pool_map(one, fleet.vehicles)


def kind_relay(runs: int, seed: int, imp: Impairment) -> list[Run]:
    """Kind 2: the same faults from ``missionplan relay``'s UdpRelay (vehicle link clean), one relay per run."""
    with vehicle_fleet(runs, seed) as fleet:
        relays = [UdpRelay("127.0.0.1:0", f"127.0.0.1:{v.port}", up=imp, down=imp, seed=seed * 100 + v.sysid).start()
                  for v in fleet.vehicles]
        try:
            def one(k):
                v, r = fleet.vehicles[k], relays[k]
                old, new = v.mission, sim_missions.mission(N_ITEMS, seed=seed * 1000 + v.sysid)
                ok, dt, err, text = upload(vehicle_url(r.listen_address[1]), new)
                lost, note = judge_upload(old, new, v.mission, ok, err)
                return Run(ok, lost, dt, note if lost or ok else text)

            return pool_map(one, range(runs))
        finally:
            for r in relays:
                r.stop()


# ---------------------------------------------------------------- kind 3: vehicle killed mid-upload

def kind_kill(runs: int, seed: int, atomic: bool) -> list[Run]:
    """Kill mid-upload, revive after the client gave up: the failure names the holdings, a retry succeeds."""
    rng = random.Random(seed)
    kill_at = [rng.uniform(*KILL_WINDOW_S) for _ in range(runs)]
    with vehicle_fleet(runs, seed, vehicle_config(atomic_upload=atomic)) as fleet:
        time.sleep(0.1)

        def one(k):
            v = fleet.vehicles[k]
            old, new = v.mission, sim_missions.mission(N_ITEMS, seed=seed * 1000 + v.sysid)
            t0 = time.monotonic()
            timer = threading.Timer(kill_at[k], v.kill)
            revive = threading.Timer(kill_at[k] + REVIVE_AFTER_S, v.revive)
            ok1, _, err, text = upload(vehicle_url(v.port), new, retries=0, on_start=lambda: (timer.start(), revive.start()))
            revive.join()
            lost1, note1 = judge_upload(old, new, v.mission, ok1, err)
            if ok1:  # the whole upload beat the kill: nothing to judge about the failure message
                return Run(False, lost1, time.monotonic() - t0, "upload finished before the kill")
            held = v.mission
            named = err is not None and err.held_items == len(held)
            # atomic: the old mission stays; ArduPilot-like: the part received so far, said as such
            as_expected = not compare_items(old, held) if atomic else len(held) < len(new)
            ok2, _, err2, text2 = upload(vehicle_url(v.port), new, retries=2)
            lost2, note2 = judge_upload(old, new, v.mission, ok2, err2)
            good = named and as_expected and ok2
            note = note1 if lost1 else note2 if lost2 else text + ("" if ok2 else f"; retry: {text2}")
            return Run(good, lost1 or lost2, time.monotonic() - t0, note)

        return pool_map(one, range(runs))


# ---------------------------------------------------------------- kind 4: ArduPilot boot

def kind_boot(runs: int, seed: int) -> list[Run]:
    """Upload started the moment the vehicle boots (first HEARTBEAT at 1 s, NO_SPACE until 2 s)."""
    fleet = SimFleet(runs, base_port=0, speedup=1.0, seed=seed, config=VehicleConfig.ardupilot_like())
    ports = [v.port for v in fleet.vehicles]
    with fleet:
        def one(k):
            v = fleet.vehicles[k]
            old, new = v.mission, sim_missions.mission(N_ITEMS, seed=seed * 1000 + v.sysid)
            t0 = time.monotonic()
            ok, _, err, text = upload(vehicle_url(ports[k]), new)
            lost, note = judge_upload(old, new, v.mission, ok, err)
            return Run(ok, lost, time.monotonic() - t0, note if lost or ok else text)

        return pool_map(one, range(runs))


# ---------------------------------------------------------------- kind 5: a second ground station mid-transfer

def kind_second_gcs(runs: int, seed: int) -> list[Run]:
    """GCS A (system 255) uploads; GCS B (system 250) starts its own upload mid-transfer.

    Well-defined end: the vehicle holds the old mission, A's or B's complete one, and if
    anyone reported success, the mission of the one whose success came last."""
    rng = random.Random(seed)
    delays = [rng.uniform(0.1, 0.8) for _ in range(runs)]
    with vehicle_fleet(runs, seed) as fleet:
        time.sleep(0.1)

        def one(k):
            v = fleet.vehicles[k]
            old = v.mission
            a, b = sim_missions.mission(N_ITEMS, seed=seed * 1000 + v.sysid), sim_missions.mission(N_ITEMS - 40, seed=77 + k)
            res = {}

            def go(name, items, sysid, delay):
                time.sleep(delay)
                ok, dt, err, text = upload(vehicle_url(v.port), items, source_system=sysid)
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

        return pool_map(one, range(runs))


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
    with vehicle_fleet(runs, seed, vehicle_config(signing_key=key)) as fleet:
        time.sleep(0.1)

        def one(k):
            v = fleet.vehicles[k]
            old = v.mission
            t0 = time.monotonic()
            mode = modes[k % len(modes)]
            new = sim_missions.mission(N_ITEMS, seed=seed * 1000 + v.sysid)
            if mode != "right key + replay":
                ok, _, err, text = upload(vehicle_url(v.port), new, retries=0, key=wrong if mode == "wrong key" else None,
                                          blind_sysid=v.sysid)
                lost = bool(compare_items(old, v.mission))
                return Run(not ok and not lost, lost, time.monotonic() - t0,
                           f"{mode}: {'ACCEPTED?!' if ok else text[:90]}")
            log = tmp / f"sign-{k}.tlog"
            ok1, _, err1, text1 = upload(vehicle_url(v.port), new, key=key, tlog=str(log))
            lost1, note1 = judge_upload(old, new, v.mission, ok1, err1)
            newer = sim_missions.mission(OLD_ITEMS + 7, seed=5000 + k)
            ok2, _, err2, text2 = upload(vehicle_url(v.port), newer, key=key)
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

        return pool_map(one, range(runs))


# ---------------------------------------------------------------- kind 9: vehicle lost mid-flight

def kind_fly(runs: int, seed: int) -> tuple[list[Run], dict]:
    """3 vehicles fly a small plan at speedup 25; vehicle 2 is killed mid-search; with and without replanning."""
    from helpers.flight_helpers import fleet_for, small_case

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
                r = fly_missions(plan, scen, ms, {v.sysid: vehicle_url(v.port) for v in fleet.vehicles},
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
