"""Upload a mission set to many vehicles at once (issue 6 part 3).

Each vehicle's mission (then fence and rally, if any) goes up in its own
thread through :class:`sitl.gcs.transfer.MissionClient`; a failure names the
vehicle and the item and does not stop the others. Connections map vehicle id
to URL (``{1: "udpout:127.0.0.1:14561", 2: ...}``), one link per URL
(:class:`sitl.gcs.connections.FleetLinks`).

    up = FleetUploader({1: "udpout:127.0.0.1:14561"}, verify=True, retries=2)
    results = up.upload(missions)          # list[VehicleUploadResult], one per mission
    all(r.ok for r in results)
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

from missionplan.export.mission import VehicleMission

from sitl.mavlink.link import VEHICLE_WAIT_S, Link, LinkError, VehicleLink
from sitl.gcs.connections import FleetLinks, wait_for_vehicle
from sitl.mavlink.protocol import MISSION_TYPE_MISSION
from sitl.gcs.transfer import DEFAULT_UPLOAD_RETRIES, MISSION_TYPE_NAMES, MissionClient, TransferError, TransferReport

ABORT_HELD_WAIT_S = 12.0
"""After an aborted upload, how long to keep asking what the vehicle holds (ArduPilot gives up on the cut
upload after 8 s and answers DENIED until then)."""


@dataclass(frozen=True)
class VehicleUploadResult:
    """Outcome for one vehicle: ok, its transfer reports (mission, fence, rally) or the error line."""

    vehicle_id: int
    ok: bool
    reports: tuple[TransferReport, ...] = ()
    error: str | None = None
    elapsed_s: float = 0.0

    def summary(self) -> str:
        """One line for the terminal."""
        if not self.ok:
            return f"vehicle {self.vehicle_id}: FAILED: {self.error}"
        parts = [f"{r.n_items} {MISSION_TYPE_NAMES[r.mission_type]} items" for r in self.reports]
        att = max((r.attempts for r in self.reports), default=1)
        ver = "verified" if all(r.verified != "ack" for r in self.reports) else "not verified"
        return (f"vehicle {self.vehicle_id}: ok: {', '.join(parts)} in {self.elapsed_s:.2f} s, {ver}"
                + (f", {att} attempts" if att > 1 else ""))


class FleetUploader:
    """Concurrent uploads of :class:`VehicleMission` s to the vehicles of ``connections``.

    Parameters: ``connections`` (vehicle id -> URL or an open VehicleLink),
    ``verify``, ``retries`` (whole-upload retries per mission type),
    ``signing_key`` (32 bytes, signs every packet), ``vehicle_wait_s`` (for the
    first HEARTBEAT), ``on_event(vehicle_id, text)`` for progress lines, ``pipeline``
    (:class:`sitl.gcs.transfer.MissionClient`: items ahead of the requests to ArduPilot vehicles).
    """

    def __init__(self, connections: Mapping[int, str | VehicleLink], verify: bool = True,
                 retries: int = DEFAULT_UPLOAD_RETRIES, signing_key: bytes | None = None,
                 vehicle_wait_s: float = VEHICLE_WAIT_S, on_event: Callable[[int, str], None] | None = None,
                 vehicle_type: str | None = None, pipeline: bool = False):
        self.connections = dict(connections)
        self.pipeline = pipeline
        self.verify = verify
        self.retries = retries
        self.signing_key = signing_key
        self.vehicle_wait_s = vehicle_wait_s
        self.on_event = on_event or (lambda vid, text: None)
        self.vehicle_type = vehicle_type
        self._links = FleetLinks(self.connections, signing_key, vehicle_wait_s)

    def _one(self, vm: VehicleMission) -> VehicleUploadResult:
        vid = vm.vehicle_id
        t0 = time.monotonic()
        try:
            if vid not in self.connections:
                raise LinkError(f"no --connect given for vehicle {vid}")
            v = self._links.vehicle(vid)
            client = MissionClient(v, retries=self.retries, vehicle_type=self.vehicle_type or vm.vehicle_type,
                                   pipeline=self.pipeline)
            self.on_event(vid, f"uploading {len(vm.mission)} mission items to system {v.system_id}")
            reports = client.upload_vehicle_mission(vm, verify=self.verify)
            res = VehicleUploadResult(vid, True, tuple(reports), None, time.monotonic() - t0)
        except TransferError as exc:
            text = str(exc)
            if not text.startswith(f"vehicle {vid}"):
                text = f"vehicle {vid}: {text}"
            res = VehicleUploadResult(vid, False, (), text.partition(": ")[2], time.monotonic() - t0)
        except (LinkError, OSError) as exc:
            res = VehicleUploadResult(vid, False, (), str(exc), time.monotonic() - t0)
        self.on_event(vid, res.summary())
        return res

    def upload(self, missions: Sequence[VehicleMission]) -> list[VehicleUploadResult]:
        """Upload every mission concurrently; returns one result per mission, in order (never raises for one vehicle).

        A first Ctrl-C lets the uploads in progress finish (an upload cut short leaves ArduPilot with a
        partial mission); a second one aborts, naming every vehicle that may now hold a partial mission.
        """
        pool = ThreadPoolExecutor(max_workers=max(1, len(missions)), thread_name_prefix="upload")
        futures = [pool.submit(self._one, vm) for vm in missions]
        try:
            try:
                return [f.result() for f in futures]
            except KeyboardInterrupt:
                busy = [vm.vehicle_id for vm, f in zip(missions, futures) if not f.done()]
                for vid in busy:
                    self.on_event(vid, "Ctrl-C: finishing this upload so the vehicle is not left with half a "
                                       "mission (Ctrl-C again to abort)")
                try:
                    return [f.result() for f in futures]
                except KeyboardInterrupt:
                    cut = [vm for vm, f in zip(missions, futures) if not f.done()]
                    self.close()  # the unfinished uploads end on their closed links
                    for vm in cut:
                        self.on_event(vm.vehicle_id, "upload aborted mid-transfer: " + self._held_text(vm))
                    raise
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
            self.close()

    def _held_text(self, vm: VehicleMission) -> str:
        """What an aborted vehicle holds, asked over a fresh link once it has given up on the cut upload."""
        conn = self.connections.get(vm.vehicle_id)
        if not isinstance(conn, str):
            return "the vehicle may hold a partial mission; upload again before flying"
        deadline = time.monotonic() + ABORT_HELD_WAIT_S
        try:
            with Link(conn, signing_key=self.signing_key) as link:
                v = wait_for_vehicle(link, vm.vehicle_id, self._links.shared(vm.vehicle_id),
                                     min(self.vehicle_wait_s, ABORT_HELD_WAIT_S))
                client = MissionClient(v, vehicle_type=self.vehicle_type or vm.vehicle_type)
                while True:
                    held, note = client._held(MISSION_TYPE_MISSION, vm.mission)
                    if held is not None or time.monotonic() > deadline:
                        break
                    time.sleep(0.5)  # the vehicle still waits for the cut upload (DENIED) until it times out
        except (LinkError, OSError, KeyboardInterrupt):
            held, note = None, None
        if held is None:
            return "the vehicle may hold a partial mission; upload again before flying"
        return f"vehicle now holds {held} items" + (f" ({note})" if note else "") + "; upload again before flying"

    def close(self) -> None:
        """Close the links this uploader opened."""
        self._links.close()


def upload_missions(missions: Sequence[VehicleMission], connections: Mapping[int, str | VehicleLink],
                    **kwargs) -> list[VehicleUploadResult]:
    """Shorthand for ``FleetUploader(connections, **kwargs).upload(missions)``."""
    return FleetUploader(connections, **kwargs).upload(missions)
