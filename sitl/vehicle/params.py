"""Vehicle parameters under ArduPilot names, served by PARAM_REQUEST_LIST/READ and PARAM_SET.

Units are ArduPilot's (cm/s, cm, cm/s/s, m/s/s/s, centidegrees), so values set
on this simulator mean what they mean on ArduCopter/ArduPlane (issue 10 part 1).
"""

from __future__ import annotations

import math

from sitl.mavlink.protocol import PARAM_TYPE_INT32, PARAM_TYPE_REAL32

# name: (default, MAV_PARAM_TYPE)
COPTER_DEFAULTS: dict[str, tuple[float, int]] = {
    "WPNAV_SPEED": (1000.0, PARAM_TYPE_REAL32),  # cm/s horizontal cruise in AUTO
    "WPNAV_RADIUS": (200.0, PARAM_TYPE_REAL32),  # cm, corner / acceptance radius
    "WPNAV_ACCEL": (250.0, PARAM_TYPE_REAL32),  # cm/s/s horizontal acceleration
    "WPNAV_JERK": (1.0, PARAM_TYPE_REAL32),  # m/s/s/s
    "WPNAV_SPEED_UP": (250.0, PARAM_TYPE_REAL32),  # cm/s climb
    "WPNAV_SPEED_DN": (150.0, PARAM_TYPE_REAL32),  # cm/s descent
    "WPNAV_ACCEL_Z": (100.0, PARAM_TYPE_REAL32),
    "ANGLE_MAX": (3000.0, PARAM_TYPE_INT32),  # centidegrees: limits top speed through drag
    "LAND_SPEED": (50.0, PARAM_TYPE_INT32),  # cm/s final descent
    "LAND_SPEED_HIGH": (0.0, PARAM_TYPE_INT32),  # 0: WPNAV_SPEED_DN
    "RTL_ALT": (1500.0, PARAM_TYPE_INT32),  # cm
    "GUID_TIMEOUT": (3.0, PARAM_TYPE_REAL32),
    "FENCE_ENABLE": (1.0, PARAM_TYPE_INT32),  # ArduCopter: 0; here the fence acts once loaded
    "FENCE_TYPE": (7.0, PARAM_TYPE_INT32),  # ArduCopter's: max altitude + circle + polygons (SYS_STATUS bits)
    "SYSID_THISMAV": (1.0, PARAM_TYPE_INT32),
    # GCS failsafe: 0 off, 1 RTL, 2 AUTO (resume the mission at the current item; in ArduCopter 3.x
    # "continue with mission in AUTO", here also from GUIDED), 5 LAND, 7 BRAKE; after FS_GCS_TIMEOUT s
    # without a GCS heartbeat
    "FS_GCS_ENABLE": (0.0, PARAM_TYPE_INT32),
    "FS_GCS_TIMEOUT": (5.0, PARAM_TYPE_REAL32),
}

PLANE_DEFAULTS: dict[str, tuple[float, int]] = {
    "AIRSPEED_CRUISE": (18.0, PARAM_TYPE_REAL32),  # m/s
    "AIRSPEED_MIN": (12.0, PARAM_TYPE_INT32),
    "AIRSPEED_MAX": (30.0, PARAM_TYPE_INT32),
    "ROLL_LIMIT_DEG": (45.0, PARAM_TYPE_REAL32),
    "WP_RADIUS": (30.0, PARAM_TYPE_INT32),  # m
    "WP_LOITER_RAD": (60.0, PARAM_TYPE_INT32),  # m
    "TECS_CLMB_MAX": (5.0, PARAM_TYPE_REAL32),
    "TECS_SINK_MAX": (5.0, PARAM_TYPE_REAL32),
    "RTL_ALTITUDE": (100.0, PARAM_TYPE_REAL32),  # m
    "FENCE_ENABLE": (1.0, PARAM_TYPE_INT32),
    "FENCE_TYPE": (4.0, PARAM_TYPE_INT32),  # ArduPlane's: polygons
    "SYSID_THISMAV": (1.0, PARAM_TYPE_INT32),
}


class Params:
    """An ordered parameter table (ArduPilot names, 16 chars at most)."""

    def __init__(self, vehicle_type: str = "copter", overrides=(), sysid: int = 1):
        table = PLANE_DEFAULTS if vehicle_type == "plane" else COPTER_DEFAULTS
        self._values = {k: float(v) for k, (v, _) in table.items()}
        self._types = {k: t for k, (_, t) in table.items()}
        self._values["SYSID_THISMAV"] = float(sysid)
        self.version = 0  # bumps on every change (models re-read their limits)
        for k, v in dict(overrides).items():
            self.set(k, v)

    def names(self) -> list[str]:
        """Parameter names in index order (PARAM_VALUE.param_index)."""
        return list(self._values)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str, default: float | None = None) -> float | None:
        """A value, or ``default`` for an unknown name."""
        return self._values.get(name, default)

    def type_of(self, name: str) -> int:
        """MAV_PARAM_TYPE of a parameter."""
        return self._types.get(name, PARAM_TYPE_REAL32)

    def index(self, name: str) -> int:
        """PARAM_VALUE.param_index of a parameter."""
        return self.names().index(name)

    def set(self, name: str, value: float) -> bool:
        """Set a known parameter to a finite value; False (unchanged) otherwise."""
        if name not in self._values or not math.isfinite(value):
            return False
        if self._types[name] == PARAM_TYPE_INT32:
            value = float(int(round(value)))
        self._values[name] = float(value)
        self.version += 1
        return True

    def __len__(self) -> int:
        return len(self._values)
