"""What a simulated vehicle tells the ground: its telemetry streams and the messages in them.

Streams run at ArduPilot-like rates in simulation time (:data:`DEFAULT_INTERVALS`), each capped at
the vehicle's ``telemetry_max_wall_hz`` wall rate; SET_MESSAGE_INTERVAL changes a rate
(:meth:`Telemetry.set_interval`), REQUEST_MESSAGE asks for one message (:meth:`Telemetry.build`).
Positions read 0, 0 and HOME_POSITION is not sent until the simulated EKF has a position.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.protocol import (AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_FIXED_WING, MAV_TYPE_QUADROTOR,
                                   MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_FLAG_SAFETY_ARMED, deg_to_int)

#: Default intervals (simulation seconds) of the streamed messages.
DEFAULT_INTERVALS = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "GPS_RAW_INT": 0.5, "GLOBAL_POSITION_INT": 0.1, "ATTITUDE": 0.1,
    "VFR_HUD": 0.25, "MISSION_CURRENT": 1.0, "HOME_POSITION": 5.0, "FENCE_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
    "SYSTEM_TIME": 1.0,
}
#: Messages that are sent on request only.
ON_REQUEST = ("AUTOPILOT_VERSION",)
MSG_IDS = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in (*DEFAULT_INTERVALS, *ON_REQUEST)}
MSG_NAMES = {v: k for k, v in MSG_IDS.items()}

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0  # "V4.7.0-dev"
USB_VENDOR_ID, USB_PRODUCT_ID = 0x1209, 0x5740  # ArduPilot's
SENSOR_AHRS = mavlink.MAV_SYS_STATUS_AHRS
SENSOR_GEOFENCE = mavlink.MAV_SYS_STATUS_GEOFENCE
SENSOR_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | SENSOR_AHRS)
#: FENCE_TYPE bits that count as present without a loaded fence (AC_Fence::present: all but polygons)
FENCE_TYPES_WITHOUT_ITEMS = mavlink.FENCE_TYPE_ALT_MAX | mavlink.FENCE_TYPE_CIRCLE | mavlink.FENCE_TYPE_ALT_MIN
HEARTBEAT_MAVLINK_VERSION = 3  # HEARTBEAT.mavlink_version, as every MAVLink 1/2 autopilot sends it
GUIDED_FLAG_MODES = frozenset({"AUTO", "GUIDED", "RTL", "LAND", "LOITER"})  # HEARTBEAT: MAV_MODE_FLAG_GUIDED_ENABLED


class Telemetry:
    """The telemetry of one :class:`sitl.vehicle.vehicle.SimVehicle` (``vehicle``): stream intervals
    (``intervals``: message id -> simulation seconds, None: off), when each is next due
    (``next_due``), and the message builders."""

    def __init__(self, vehicle):
        self.v = vehicle
        self.intervals: dict[int, float | None] = {MSG_IDS[k]: v for k, v in DEFAULT_INTERVALS.items()}
        self.next_due: dict[int, float] = {}
        self._builders = {
            MSG_IDS["HEARTBEAT"]: self.heartbeat, MSG_IDS["SYS_STATUS"]: self.sys_status,
            MSG_IDS["GPS_RAW_INT"]: self.gps_raw_int, MSG_IDS["GLOBAL_POSITION_INT"]: self.global_position_int,
            MSG_IDS["ATTITUDE"]: self.attitude, MSG_IDS["VFR_HUD"]: self.vfr_hud,
            MSG_IDS["MISSION_CURRENT"]: self.mission_current, MSG_IDS["HOME_POSITION"]: self.home_position,
            MSG_IDS["FENCE_STATUS"]: self.fence_status, MSG_IDS["EXTENDED_SYS_STATE"]: self.extended_sys_state,
            MSG_IDS["SYSTEM_TIME"]: self.system_time, MSG_IDS["AUTOPILOT_VERSION"]: self.autopilot_version,
        }

    # ---- streams ----------------------------------------------------------------
    def service(self) -> None:
        """Send every stream that is due at the vehicle's simulation time."""
        v = self.v
        t = v.nav.t
        if t < v.config.first_heartbeat_s:
            return
        floor = v.speedup / max(v.config.telemetry_max_wall_hz, 1e-3)
        for mid, iv in self.intervals.items():
            if iv is None or iv <= 0:
                continue
            due = self.next_due.get(mid, 0.0)
            if t + 1e-9 < due:
                continue
            if mid == MSG_IDS["FENCE_STATUS"] and not v.fence_zones:
                continue
            self.next_due[mid] = max(due + max(iv, floor), t) if due else t + max(iv, floor)
            msg = self.build(mid)
            if msg is not None:
                v.send(msg)

    def set_interval(self, mid: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL: < 0 stops the stream, 0 restores its default; False for a message not streamed."""
        if mid not in MSG_NAMES or MSG_NAMES[mid] in ON_REQUEST:
            return False
        self.intervals[mid] = None if interval_us < 0 else (
            DEFAULT_INTERVALS.get(MSG_NAMES[mid], 1.0) if interval_us == 0 else max(interval_us / 1e6, 0.001))
        self.next_due.pop(mid, None)
        return True

    def build(self, mid: int):
        """The message with id ``mid`` for the current state (None when not available)."""
        fn = self._builders.get(mid)
        return fn() if fn else None

    # ---- messages -----------------------------------------------------------------
    def heartbeat(self):
        v = self.v
        nav = v.nav
        base = MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if nav.mode in GUIDED_FLAG_MODES:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if nav.mode == "AUTO":
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if nav.armed:
            base |= MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_BOOT if not v.storage_ready() else (
            mavlink.MAV_STATE_ACTIVE if nav.armed else mavlink.MAV_STATE_STANDBY)
        vtype = MAV_TYPE_FIXED_WING if v.config.vehicle_type == "plane" else MAV_TYPE_QUADROTOR
        return mavlink.MAVLink_heartbeat_message(vtype, AUTOPILOT_ARDUPILOTMEGA, base, nav.modes[nav.mode], status,
                                                 HEARTBEAT_MAVLINK_VERSION)

    def fence_bits(self) -> tuple[bool, bool, bool]:
        """SYS_STATUS geofence (present, enabled, healthy) as ArduPilot's AC_Fence sets them.

        present: a configured FENCE_TYPE (polygons only with a fence loaded), so ArduCopter with
        default parameters and no fence says present; enabled: present and FENCE_ENABLE;
        healthy unless present and breached (also when absent: MAVProxy prints "fence breach"
        for a clear health bit).
        """
        v = self.v
        types = int(v.params.get("FENCE_TYPE", 0))
        present = bool(types & (FENCE_TYPES_WITHOUT_ITEMS | (mavlink.FENCE_TYPE_POLYGON if v.fence_zones else 0)))
        enabled = present and bool(v.params.get("FENCE_ENABLE", 0)) and bool(types & ~mavlink.FENCE_TYPE_ALT_MIN)
        return present, enabled, not (present and v.fence_breached)

    def sys_status(self):
        v = self.v
        present = enabled = health = SENSORS | SENSOR_PREARM
        fence_present, fence_enabled, fence_healthy = self.fence_bits()
        present |= SENSOR_GEOFENCE if fence_present else 0
        enabled |= SENSOR_GEOFENCE if fence_enabled else 0
        health |= SENSOR_GEOFENCE if fence_healthy else 0
        if not v.ekf_ready():
            health &= ~(SENSOR_AHRS | SENSOR_PREARM)
        if v.prearm_failure() is not None:
            health &= ~SENSOR_PREARM
        return mavlink.MAVLink_sys_status_message(present, enabled, health, 200, 12600, 1000, 90, 0, 0, 0, 0, 0, 0)

    def _pos_ints(self):
        s = self.v.nav.state
        if not self.v.ekf_ready():
            return 0, 0
        return deg_to_int(s.lat), deg_to_int(s.lon)

    def global_position_int(self):
        v = self.v
        s = v.nav.state
        lat, lon = self._pos_ints()
        return mavlink.MAVLink_global_position_int_message(
            int(v.nav.t * 1000) & 0xFFFFFFFF, lat, lon, int(round(s.alt * 1000)),
            int(round((s.alt - v.home[2]) * 1000)), int(round(s.vn * 100)), int(round(s.ve * 100)),
            int(round(-s.vz * 100)), int(round(s.yaw * 100)) % 36000)

    def gps_raw_int(self):
        v = self.v
        s = v.nav.state
        lat, lon = self._pos_ints()
        fix = mavlink.GPS_FIX_TYPE_3D_FIX if v.ekf_ready() else mavlink.GPS_FIX_TYPE_NO_FIX
        cog = int(round(math.degrees(math.atan2(s.ve, s.vn)) * 100)) % 36000
        return mavlink.MAVLink_gps_raw_int_message(int(v.nav.t * 1e6), fix, lat, lon, int(round(s.alt * 1000)),
                                                   121, 200, int(round(s.groundspeed * 100)), cog, 10)

    def attitude(self):
        v = self.v
        s = v.nav.state
        plane = v.config.vehicle_type == "plane"
        roll = math.atan(s.turn_rate * math.pi / 180 * s.speed / 9.80665) if plane else 0.0
        pitch = -math.radians(min(30.0, s.accel * 4.0)) if v.config.vehicle_type == "copter" else 0.0
        yaw = math.radians(((s.yaw + 180.0) % 360.0) - 180.0)
        return mavlink.MAVLink_attitude_message(int(v.nav.t * 1000) & 0xFFFFFFFF, roll, pitch, yaw, 0, 0, 0)

    def vfr_hud(self):
        nav = self.v.nav
        s = nav.state
        gs = s.groundspeed
        return mavlink.MAVLink_vfr_hud_message(gs, gs, int(s.yaw) % 360, 50 if nav.armed else 0, s.alt, s.vz)

    def home_position(self):
        v = self.v
        if not v.ekf_ready():
            return None  # ArduPilot: no home before the EKF has a position ("AHRS: waiting for home")
        h = v.home
        return mavlink.MAVLink_home_position_message(deg_to_int(h[0]), deg_to_int(h[1]), int(round(h[2] * 1000)),
                                                     0, 0, 0, [1, 0, 0, 0], 0, 0, 0, int(v.nav.t * 1e6))

    def mission_current(self):
        nav = self.v.nav
        return mavlink.MAVLink_mission_current_message(nav.current, nav.total, nav.mission_state,
                                                       1 if nav.mode == "AUTO" else 0)

    def fence_status(self):
        v = self.v
        breach = mavlink.FENCE_BREACH_BOUNDARY if v.fence_breached else mavlink.FENCE_BREACH_NONE
        return mavlink.MAVLink_fence_status_message(1 if v.fence_breached else 0, v.fence_breach_count, breach,
                                                    v.fence_breach_time, 0)

    def extended_sys_state(self):
        landed = mavlink.MAV_LANDED_STATE_ON_GROUND if self.v.nav.landed else mavlink.MAV_LANDED_STATE_IN_AIR
        return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)

    def system_time(self):
        """SYSTEM_TIME: the simulated UTC (utc_start + sim time) that NAV_DELAY's time of day uses."""
        v = self.v
        return mavlink.MAVLink_system_time_message(int(v.utc_now() * 1e6), int(v.nav.t * 1000) & 0xFFFFFFFF)

    def autopilot_version(self):
        return mavlink.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                         [0] * 8, USB_VENDOR_ID, USB_PRODUCT_ID, self.v.sysid)
