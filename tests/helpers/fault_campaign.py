"""The fault-injection campaign (issue 8, Show: "faults injected, runs, runs that lost data (0)").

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

The fault kinds (:data:`KINDS`, :func:`run_kind`) over the runs and their judge
(:mod:`helpers.fault_runs`: uploads under faults; :mod:`helpers.fault_writes`: interrupted
``missionplan`` commands) are shared by ``tests/flight/test_faults_campaign.py`` (a few
seeded runs per kind) and the command line ``python tools/bench_faults.py`` (20 runs per
kind, the table).
"""

from __future__ import annotations

from pathlib import Path

from sitl.launch.relay import Impairment

from helpers.fault_runs import kind_boot, kind_fly, kind_kill, kind_link, kind_relay, kind_second_gcs, kind_signing
from helpers.fault_writes import kind_upload_interrupted, kind_writes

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
