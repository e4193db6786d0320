"""How a plan becomes missions: the options, the vehicle models and the timing of take-off and landing.

:class:`MissionOptions` (``missionplan export``'s flags), :data:`VEHICLE_MODELS` (what the conversion
assumes of a copter and a plane, ArduPilot defaults: docs/ardupilot.md), the navigation parameters
the uploader sets (:func:`recommended_nav_params`), and the time before and after the search
(:func:`pre_search_s`, :func:`landing_s`) that the exporter's timeline and ``missionplan import
--endurance`` both use.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from missionplan.core.errors import InputError
from missionplan.export import timing as tm
from sitl.mavlink.ardupilot_profile import FENCE_STORAGE_BYTES
from sitl.mavlink.protocol import MAV_TYPE_FIXED_WING, MAV_TYPE_QUADROTOR

FINISHES = ("land", "loiter", "rtl")
VEHICLE_TYPES = ("copter", "plane")
DEFAULT_MAX_ITEMS = 700

@dataclass(frozen=True)
class VehicleModel:
    """What the conversion assumes of a vehicle type (ArduPilot defaults, see docs/ardupilot.md).

    ``max_tilt_deg`` bounds the lean (copter, ANGLE_MAX) or bank (plane,
    ROLL_LIMIT_DEG) a turn may need; ``corner_model`` predicts the time lost
    per leg with the recommended navigation parameters (copter: fitted to
    ArduCopter SITL with WPNAV_RADIUS 10 m, WPNAV_ACCEL 5 m/s^2, WPNAV_JERK 5,
    :data:`missionplan.export.timing.ARDUCOPTER_TUNED`; plane: none known).
    """

    name: str
    mav_type: int
    max_speed_m_s: float
    min_speed_m_s: float
    climb_rate_m_s: float
    descent_rate_m_s: float
    accel_m_s2: float
    max_tilt_deg: float
    speed_type: int  # DO_CHANGE_SPEED param1: 0 airspeed, 1 ground speed
    takeoff_pitch_deg: float
    corner_model: tm.CornerModel = tm.NO_CORNER_LOSS


VEHICLE_MODELS: dict[str, VehicleModel] = {
    "copter": VehicleModel("copter", MAV_TYPE_QUADROTOR, max_speed_m_s=15.0, min_speed_m_s=0.0, climb_rate_m_s=2.5,
                           descent_rate_m_s=1.5, accel_m_s2=2.5, max_tilt_deg=45.0, speed_type=1,
                           takeoff_pitch_deg=0.0, corner_model=tm.ARDUCOPTER_TUNED),
    "plane": VehicleModel("plane", MAV_TYPE_FIXED_WING, max_speed_m_s=22.0, min_speed_m_s=10.0, climb_rate_m_s=4.0,
                          descent_rate_m_s=2.0, accel_m_s2=1.5, max_tilt_deg=45.0, speed_type=0,
                          takeoff_pitch_deg=15.0),
}

_HMS = re.compile(r"^([01]\d|2[0-3]):([0-5]\d):([0-5]\d)$")


def parse_start_at(text: str | None) -> tuple[int, int, int] | None:
    """``HH:MM:SS`` (UTC time of day) -> (h, m, s); None passes through."""
    if text is None:
        return None
    m = _HMS.match(str(text).strip())
    if not m:
        raise InputError(None, "--start-at", f"must be a UTC time of day HH:MM:SS, got {text!r}")
    return int(m.group(1)), int(m.group(2)), int(m.group(3))


@dataclass(frozen=True)
class MissionOptions:
    """How a plan becomes missions (issue 4 "CLI"; defaults in brackets).

    timing ['per-step'|'arrival'], finish ['land'|'loiter'|'rtl'], vehicle_type
    ['copter'|'plane'], max_speed_m_s [None: the type's, 15 copter / 22 plane],
    start_at [None: computed LOITER_TIME hold; 'HH:MM:SS': NAV_DELAY until then,
    UTC], max_items [700, items on the wire incl. home], fence_margin_m [None:
    50 m around the grid's box, 0 on an ``[area] boundary``], fence_storage_bytes [None: ArduPilot's
    fence storage of the vehicle type, 560 bytes copter, 672 plane; the fence is merged to fit it],
    building_margin_m [10], sync_margin_s [10: shortest hold], corner_loss_s
    [0: no corner compensation; None: compensate the vehicle model's calibrated
    corner model (issue 10); S > 0: compensate S seconds lost per turn],
    transit_speed_m_s [None: flight.speed_m_s], homes [None: each vehicle's
    ``start_m`` at the origin's elevation; else {id: (lat, lon, alt_amsl)}],
    strict [False: UNSAFE findings are warnings; True: they refuse the export].
    """

    timing: str = "per-step"
    finish: str = "land"
    vehicle_type: str = "copter"
    max_speed_m_s: float | None = None
    start_at: str | None = None
    max_items: int = DEFAULT_MAX_ITEMS
    fence_margin_m: float | None = None
    fence_storage_bytes: int | None = None
    building_margin_m: float = 10.0
    sync_margin_s: float = 10.0
    corner_loss_s: float | None = 0.0
    transit_speed_m_s: float | None = None
    homes: dict[int, tuple[float, float, float]] | None = field(default=None, hash=False)
    strict: bool = False

    def __post_init__(self) -> None:
        def bad(name: str, msg: str) -> InputError:
            return InputError(None, name, msg)

        if self.timing not in tm.TIMINGS:
            raise bad("--timing", f"must be one of {', '.join(tm.TIMINGS)}, got {self.timing!r}")
        if self.finish not in FINISHES:
            raise bad("--finish", f"must be one of {', '.join(FINISHES)}, got {self.finish!r}")
        if self.vehicle_type not in VEHICLE_TYPES:
            raise bad("--vehicle", f"must be one of {', '.join(VEHICLE_TYPES)}, got {self.vehicle_type!r}")
        if self.max_speed_m_s is not None and not (self.max_speed_m_s > 0 and math.isfinite(self.max_speed_m_s)):
            raise bad("--max-speed", f"must be a positive number, got {self.max_speed_m_s!r}")
        if int(self.max_items) < 3:
            raise bad("--max-items", f"must be at least 3, got {self.max_items!r}")
        for name in ("fence_margin_m", "building_margin_m", "sync_margin_s"):
            v = getattr(self, name)
            if not (v is None and name == "fence_margin_m") and not (v >= 0 and math.isfinite(v)):
                raise bad(name, f"must be >= 0, got {v!r}")
        if self.fence_storage_bytes is not None and int(self.fence_storage_bytes) < 64:
            raise bad("--fence-storage", f"must be at least 64 bytes, got {self.fence_storage_bytes!r}")
        if self.corner_loss_s is not None and not (self.corner_loss_s >= 0 and math.isfinite(self.corner_loss_s)):
            raise bad("--corner-loss", f"must be >= 0 seconds, got {self.corner_loss_s!r}")
        parse_start_at(self.start_at)

    @property
    def model(self) -> VehicleModel:
        """The vehicle model of ``vehicle_type``."""
        return VEHICLE_MODELS[self.vehicle_type]

    @property
    def max_speed(self) -> float:
        """The speed limit in force (m/s)."""
        return self.model.max_speed_m_s if self.max_speed_m_s is None else float(self.max_speed_m_s)

    @property
    def fence_storage(self) -> int:
        """Bytes of fence storage the fence must fit (ArduPilot's for the vehicle type unless given)."""
        return int(self.fence_storage_bytes or FENCE_STORAGE_BYTES[self.vehicle_type])

    @property
    def corner_model(self) -> tm.CornerModel:
        """The corner model the leg speeds compensate (NO_CORNER_LOSS: none)."""
        if self.corner_loss_s is None:
            return self.model.corner_model
        return tm.constant_turn_model(float(self.corner_loss_s))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able copy (for the mission set manifest)."""
        d = {k: getattr(self, k) for k in ("timing", "finish", "vehicle_type", "max_speed_m_s", "start_at",
                                           "max_items", "fence_margin_m", "fence_storage_bytes", "building_margin_m",
                                           "sync_margin_s", "corner_loss_s", "transit_speed_m_s", "strict")}
        d["max_items"] = int(d["max_items"])
        if self.homes:
            d["homes"] = {str(k): list(v) for k, v in self.homes.items()}
        return d


def recommended_nav_params(options: MissionOptions, cruise_m_s: float, max_leg_m_s: float,
                           min_radius_m: float) -> dict[str, float]:
    """Navigation parameters (ArduPilot names) the uploader should set and verify (issue 10).

    Copter: the settings that flew the recorded grid mission closest to the
    plan (WPNAV_RADIUS 10 m, WPNAV_ACCEL 5 m/s^2, WPNAV_JERK 5 m/s^3) and
    ANGLE_MAX 45 deg when a leg needs more than the ~10 m/s a 30 deg lean
    allows. Plane: cruise and maximum airspeed around the leg speeds (the
    minimum, a stall margin, is left to the airframe), 45 deg bank and a
    waypoint radius that starts a 45-deg turn in time.
    """
    if options.vehicle_type == "copter":
        return {"WPNAV_SPEED": round(cruise_m_s * 100.0), "WPNAV_RADIUS": 1000.0, "WPNAV_ACCEL": 500.0,
                "WPNAV_JERK": 5.0, "ANGLE_MAX": 4500.0 if max_leg_m_s > 10.0 else 3000.0}
    model = options.model
    turn_r = max_leg_m_s ** 2 / (tm.GRAVITY_M_S2 * math.tan(math.radians(model.max_tilt_deg)))
    return {"AIRSPEED_CRUISE": round(cruise_m_s, 2),
            "AIRSPEED_MAX": float(math.ceil(max(max_leg_m_s * 1.15, cruise_m_s))),
            "ROLL_LIMIT_DEG": model.max_tilt_deg,
            "WP_RADIUS": float(math.ceil(turn_r * math.tan(math.radians(22.5)))),
            "WP_LOITER_RAD": float(math.ceil(max(turn_r * 1.5, 30.0)))}


def pre_search_s(model: VehicleModel, altitude_m: float, distance_m: float, transit_m_s: float) -> float:
    """Take-off to the search altitude and transit of ``distance_m`` to the start cell (the mission's timing)."""
    return altitude_m / model.climb_rate_m_s + tm.transit_time_s(distance_m, transit_m_s, model.accel_m_s2)


def landing_s(model: VehicleModel, altitude_m: float, distance_m: float, transit_m_s: float) -> float:
    """Transit of ``distance_m`` from the end cell to where the vehicle lands, and the descent."""
    return tm.transit_time_s(distance_m, transit_m_s, model.accel_m_s2) + altitude_m / model.descent_rate_m_s
