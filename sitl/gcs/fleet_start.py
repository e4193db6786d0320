"""Start a fleet together (issue 6 part 4): GUIDED, arm with retries, MISSION_START at one moment.

ArduPilot's start sequence (``docs/ardupilot.md``): DO_SET_MODE
GUIDED, arm (refused with PreArm messages until the EKF is ready, about 40 s
of sim time after boot: :class:`sitl.gcs.command_client.CommandClient.arm` asks again
once a second), then MAV_CMD_MISSION_START, which switches to AUTO without RC
throttle.

:func:`start_fleet` prepares every vehicle concurrently (a vehicle that
cannot arm is named and does not stop the others), then releases
MISSION_START to all prepared vehicles from one barrier, so they start within
a few milliseconds of each other; with ``start_at`` (Unix time) the barrier
waits until then (a ground-synchronised start). A mission carrying its own
synchronised start (NAV_DELAY to a UTC time before the search, exporter's
``--start-at``) is started early: the vehicles wait on board.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from missionplan.export.mission import VehicleMission

from sitl.gcs.command_client import CommandClient, CommandFailed

ARM_TIMEOUT_S = 90.0
"""Host seconds to keep retrying arming (EKF warm-up: ~40 s sim time at speedup 1)."""
START_RETRIES = 3
"""MISSION_START exchanges tried before a vehicle counts as not started."""


@dataclass(frozen=True)
class StartResult:
    """How one vehicle's start went: ``ok``, what failed (``message``), and host times (Unix s)."""

    vehicle_id: int
    ok: bool
    message: str = ""
    armed_at: float | None = None
    started_at: float | None = None


def _prepare(vid: int, cmd: CommandClient, arm_timeout_s: float, out: dict) -> None:
    try:
        cmd.set_mode("GUIDED")
        cmd.arm(until_s=arm_timeout_s)
        out[vid] = StartResult(vid, True, "armed", armed_at=time.time())
    except (CommandFailed, ValueError) as exc:
        out[vid] = StartResult(vid, False, f"vehicle {vid}: not armed: {exc}")
    except Exception as exc:  # a broken link names the vehicle, the others go on
        out[vid] = StartResult(vid, False, f"vehicle {vid}: not armed: {exc!r}")


def _launch(vid: int, cmd: CommandClient, go: threading.Event, out: dict, prev: StartResult) -> None:
    go.wait()
    last = None
    for _ in range(START_RETRIES):
        try:
            cmd.mission_start()
            out[vid] = StartResult(vid, True, "started", prev.armed_at, time.time())
            return
        except CommandFailed as exc:
            last = exc
    out[vid] = StartResult(vid, False, f"vehicle {vid}: MISSION_START failed: {last}", prev.armed_at)


def start_fleet(vehicles: dict, missions: dict[int, VehicleMission], *, arm_timeout_s: float = ARM_TIMEOUT_S,
                start_at: float | None = None) -> dict[int, StartResult]:
    """Arm every vehicle (concurrently, with retries) and start all missions together (issue 6 part 4).

    ``vehicles``: id -> :class:`sitl.mavlink.link.VehicleLink`; ``missions`` gives
    each vehicle's type (mode numbers). Returns a :class:`StartResult` per vehicle.
    """
    cmds = {vid: CommandClient(v, vehicle_type=missions[vid].vehicle_type if vid in missions else "copter")
            for vid, v in vehicles.items()}
    prepared: dict[int, StartResult] = {}
    threads = [threading.Thread(target=_prepare, args=(vid, c, arm_timeout_s, prepared), daemon=True)
               for vid, c in cmds.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    go = threading.Event()
    started: dict[int, StartResult] = {}
    threads = [threading.Thread(target=_launch, args=(vid, cmds[vid], go, started, r), daemon=True)
               for vid, r in prepared.items() if r.ok]
    for t in threads:
        t.start()
    if start_at is not None:
        while time.time() < start_at:
            time.sleep(min(0.05, max(start_at - time.time(), 0.0)))
    go.set()
    for t in threads:
        t.join()
    return {vid: started.get(vid, prepared[vid]) for vid in vehicles}
