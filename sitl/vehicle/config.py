"""Configuration of one simulated autopilot (frozen): identity, protocol timings, boot, limits.

Defaults are small (fast tests); :meth:`VehicleConfig.ardupilot_like` returns the
timings observed on ArduPilot SITL (docs/ardupilot.md, "Running SITL"
and "Mission protocol").
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

# ArduPilot's observed mission-protocol timings (notes: "Mission protocol")
ARDUPILOT_REREQUEST_S = 1.003
ARDUPILOT_UPLOAD_CANCEL_S = 8.0
ARDUPILOT_COPTER_ITEM_LIMIT = 650
ARDUPILOT_PLANE_ITEM_LIMIT = 655
ARDUPILOT_STORAGE_READY_S = 2.0
ARDUPILOT_EKF_READY_S = 40.0
ARDUPILOT_FIRST_HEARTBEAT_S = 1.0
ARDUPILOT_COPTER_ITEM_S = 0.0057  # upload pace set by the 400 Hz loop (notes: "Upload speed")
ARDUPILOT_PLANE_ITEM_S = 0.020  # 50 Hz loop


@dataclass(frozen=True)
class VehicleConfig:
    """Everything fixed about one simulated vehicle.

    Times ending in ``_s`` are simulation seconds unless ``protocol_clock`` says
    otherwise (protocol timers only). ``home`` is (lat deg, lon deg, alt AMSL m).
    """

    sysid: int = 1
    vehicle_type: str = "copter"  # "copter" or "plane"
    home: tuple[float, float, float] = (-35.363261, 149.165230, 584.0)
    port: int | None = None  # None: base_port + sysid (0 base port: ephemeral)
    out_addresses: tuple[tuple[str, int], ...] = ()  # fixed extra destinations (e.g. QGC 14550)
    # mission protocol (ArduPilot behaviour)
    rerequest_s: float = ARDUPILOT_REREQUEST_S
    upload_cancel_s: float = ARDUPILOT_UPLOAD_CANCEL_S
    protocol_clock: str = "wall"  # "wall": protocol timers in real seconds; "sim": scaled like SITL
    item_limit: int | None = None  # None: 650 copter / 655 plane (ArduPilot SITL)
    fence_limit: int = 100
    rally_limit: int = 20
    atomic_upload: bool = True  # False: MISSION_COUNT truncates at once, failures leave a partial mission
    request_int: bool = False  # ArduPilot requests with MISSION_REQUEST (id 40)
    item_turnaround_s: float = 0.0  # delay before requesting the next item (ArduCopter 5.7 ms, ArduPlane 20 ms)
    # boot (simulation seconds after start)
    first_heartbeat_s: float = 0.0
    storage_ready_s: float = 0.1  # NO_SPACE "Only 0 items are supported" before this
    ekf_ready_s: float = 0.2  # arming refused, position 0,0 before this
    # arming / AUTO
    require_mission_to_arm: bool = True
    auto_needs_mission_start: bool = False  # ArduPilot: AUTO from the ground waits for throttle
    # simulation
    physics_dt_s: float = 0.05
    seed: int = 0
    utc_start: float | None = None  # UNIX time at sim t=0 (None: wall clock at start)
    telemetry_max_wall_hz: float = 40.0  # cap per stream in wall time at high speedup
    peer_timeout_s: float = 30.0  # forget a peer not heard from for this long (wall)
    params: tuple[tuple[str, float], ...] = ()  # initial parameter overrides (ArduPilot names)
    signing_key: bytes | None = field(default=None, repr=False)  # 32 bytes: accept signed packets only

    @property
    def mission_item_limit(self) -> int:
        """MISSION_COUNT above this gets NO_SPACE (ArduPilot SITL: copter 650, plane 655)."""
        if self.item_limit is not None:
            return self.item_limit
        return ARDUPILOT_PLANE_ITEM_LIMIT if self.vehicle_type == "plane" else ARDUPILOT_COPTER_ITEM_LIMIT

    def with_(self, **kw) -> "VehicleConfig":
        """A copy with some fields changed."""
        return replace(self, **kw)

    @classmethod
    def ardupilot_like(cls, **kw) -> "VehicleConfig":
        """ArduPilot SITL's observed boot and protocol behaviour (notes: Running SITL, Mission protocol).

        First heartbeat after 1 s, NO_SPACE for 2 s, EKF ready after 40 s,
        non-atomic uploads, protocol timers on the simulation clock, AUTO from
        the ground only with MISSION_START, no mission needed to arm, one item
        per 5.7 ms (copter) or 20 ms (plane) of upload.
        """
        plane = kw.get("vehicle_type") == "plane"
        base = dict(first_heartbeat_s=ARDUPILOT_FIRST_HEARTBEAT_S, storage_ready_s=ARDUPILOT_STORAGE_READY_S,
                    item_turnaround_s=ARDUPILOT_PLANE_ITEM_S if plane else ARDUPILOT_COPTER_ITEM_S,
                    ekf_ready_s=ARDUPILOT_EKF_READY_S, atomic_upload=False, protocol_clock="sim",
                    auto_needs_mission_start=True, require_mission_to_arm=False)
        base.update(kw)
        return cls(**base)
