"""The commands a simulated vehicle executes (COMMAND_LONG and COMMAND_INT), ArduPilot flavoured.

One table (:attr:`VehicleCommands.table`) maps each MAV_CMD to its handler and to the params that
must be finite numbers (NaN means "unused" elsewhere); a command not in it is UNSUPPORTED. Every
command is acknowledged with COMMAND_ACK (REQUEST_MESSAGE and REQUEST_AUTOPILOT_CAPABILITIES send
their ACK before the message they ask for). Positions come as degrees in COMMAND_LONG and as
degrees * 1e7 in COMMAND_INT; a COMMAND_LONG has no frame, and its altitudes are above mean sea
level (MAV_FRAME_GLOBAL, as ArduPilot converts it to a COMMAND_INT).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.ardupilot_profile import ARM_FORCE_MAGIC
from sitl.mavlink.protocol import (AMSL_FRAMES, CMD_COMPONENT_ARM_DISARM, CMD_DO_CHANGE_SPEED, CMD_DO_REPOSITION,
                                   CMD_DO_SET_HOME, CMD_DO_SET_MISSION_CURRENT, CMD_DO_SET_MODE, CMD_MISSION_START,
                                   CMD_NAV_LAND, CMD_NAV_LOITER_UNLIM, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF,
                                   CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_REQUEST_MESSAGE, CMD_SET_MESSAGE_INTERVAL,
                                   MODE_FLAG_CUSTOM_MODE_ENABLED, RESULT_ACCEPTED, RESULT_DENIED, RESULT_FAILED,
                                   RESULT_UNSUPPORTED)

#: ArduCopter arms only in these modes (not in AUTO, RTL, LAND, BRAKE) unless forced.
COPTER_ARMABLE_MODES = frozenset({"STABILIZE", "ALT_HOLD", "LOITER", "GUIDED"})
SEVERITY_ERROR, SEVERITY_INFO = mavlink.MAV_SEVERITY_ERROR, mavlink.MAV_SEVERITY_INFO


@dataclass(frozen=True)
class Command:
    """One COMMAND_LONG or COMMAND_INT: its MAV_CMD, params 1-7 (0-based; x, y, z of a COMMAND_INT are
    params 5-7), its frame (None for COMMAND_LONG) and the message (for the acknowledgement)."""

    command: int
    params: tuple[float, ...]
    frame: int | None
    msg: Any

    def lat_lon(self) -> tuple[float, float]:
        """Params 5 and 6 as latitude and longitude in degrees."""
        p = self.params
        return (p[4] / 1e7, p[5] / 1e7) if self.frame is not None else (p[4], p[5])

    def amsl_altitude(self) -> bool:
        """Whether param 7 is an altitude above mean sea level (else above home)."""
        return self.frame is None or self.frame in AMSL_FRAMES


def _forced(p) -> bool:
    return math.isfinite(p[1]) and int(p[1]) == ARM_FORCE_MAGIC


class VehicleCommands:
    """The command handlers of one :class:`sitl.vehicle.vehicle.SimVehicle` (``vehicle``)."""

    def __init__(self, vehicle):
        self.v = vehicle
        mode = self._switch_mode
        #: MAV_CMD -> (handler, indices of the params that must be finite)
        self.table = {
            CMD_COMPONENT_ARM_DISARM: (self.arm_disarm, (0,)),
            CMD_DO_SET_MODE: (self.set_mode, (0, 1)),
            CMD_MISSION_START: (self.mission_start, (0,)),
            CMD_DO_SET_MISSION_CURRENT: (self.set_mission_current, (0,)),
            CMD_DO_CHANGE_SPEED: (self.change_speed, (0, 1)),
            CMD_NAV_TAKEOFF: (self.takeoff, (6,)),
            CMD_NAV_RETURN_TO_LAUNCH: (functools.partial(mode, "RTL"), ()),
            CMD_NAV_LAND: (functools.partial(mode, "LAND"), ()),
            CMD_NAV_LOITER_UNLIM: (functools.partial(mode, "LOITER"), ()),
            CMD_SET_MESSAGE_INTERVAL: (self.set_message_interval, (0, 1)),
            CMD_REQUEST_MESSAGE: (self.request_message, (0,)),
            CMD_REQUEST_AUTOPILOT_CAPABILITIES: (self.request_autopilot_capabilities, ()),
            CMD_DO_SET_HOME: (self.set_home, (0,)),
            CMD_DO_REPOSITION: (self.reposition, (4, 5, 6)),
        }

    # ---- messages -----------------------------------------------------------------
    def on_command_long(self, msg) -> None:
        if msg.target_system in (0, self.v.sysid):
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self._run(Command(msg.command, p, None, msg))

    def on_command_int(self, msg) -> None:
        if msg.target_system in (0, self.v.sysid):
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            self._run(Command(msg.command, p, msg.frame, msg))

    def _run(self, c: Command) -> None:
        res = self.execute(c)
        if res is not None:
            self.ack(c, res)

    def ack(self, c: Command, result: int) -> None:
        m = c.msg
        self.v.send(mavlink.MAVLink_command_ack_message(c.command, result, 0, 0, m.get_srcSystem(),
                                                        m.get_srcComponent()))

    def execute(self, c: Command) -> int | None:
        """The MAV_RESULT of one command (None when the handler has acknowledged it itself)."""
        entry = self.table.get(c.command)
        if entry is None:
            return RESULT_UNSUPPORTED
        handler, finite = entry
        if any(not math.isfinite(c.params[i]) for i in finite):
            return RESULT_DENIED
        return handler(c)

    # ---- handlers -----------------------------------------------------------------
    def arm_disarm(self, c: Command) -> int:
        v, nav, p = self.v, self.v.nav, c.params
        if p[0] < 0.5:
            if not nav.armed:
                return RESULT_ACCEPTED
            if not nav.landed and not _forced(p):
                return RESULT_FAILED
            nav.disarm()
            v.statustext("Disarming motors", SEVERITY_INFO)
            return RESULT_ACCEPTED
        if nav.armed:
            return RESULT_ACCEPTED
        force = _forced(p)
        if v.config.vehicle_type == "copter" and nav.mode not in COPTER_ARMABLE_MODES and not force:
            v.statustext("Arm: Mode not armable", SEVERITY_ERROR)
            return RESULT_FAILED
        why = v.prearm_failure() if not force else None
        if why:
            v.statustext(f"PreArm: {why}", SEVERITY_ERROR)
            return RESULT_FAILED
        nav.arm()
        v.statustext("Arming motors", SEVERITY_INFO)
        return RESULT_ACCEPTED

    def set_mode(self, c: Command) -> int:
        p = c.params
        name = self.v.nav.mode_names.get(int(p[1])) if int(p[0]) & MODE_FLAG_CUSTOM_MODE_ENABLED else None
        if name is None:
            return RESULT_UNSUPPORTED
        return self._switch_mode(name, c)

    def _switch_mode(self, name: str, c: Command) -> int:
        return RESULT_ACCEPTED if self.v.set_mode(name) else RESULT_FAILED

    def mission_start(self, c: Command) -> int:
        return RESULT_ACCEPTED if self.v.nav.start_mission(int(c.params[0])) else RESULT_FAILED

    def set_mission_current(self, c: Command) -> int:
        return RESULT_ACCEPTED if self.v.nav.set_current(int(c.params[0])) else RESULT_FAILED

    def change_speed(self, c: Command) -> int:
        return RESULT_ACCEPTED if self.v.nav.speed_change(int(c.params[0]), c.params[1]) else RESULT_FAILED

    def takeoff(self, c: Command) -> int:
        return RESULT_ACCEPTED if self.v.nav.takeoff(float(c.params[6])) else RESULT_FAILED

    def set_message_interval(self, c: Command) -> int:
        ok = self.v.telemetry.set_interval(int(c.params[0]), c.params[1])
        return RESULT_ACCEPTED if ok else RESULT_UNSUPPORTED

    def request_message(self, c: Command) -> int | None:
        out = self.v.telemetry.build(int(c.params[0]))
        if out is None:
            return RESULT_UNSUPPORTED
        self.ack(c, RESULT_ACCEPTED)
        self.v.send(out)
        return None

    def request_autopilot_capabilities(self, c: Command) -> None:
        self.ack(c, RESULT_ACCEPTED)
        self.v.send(self.v.telemetry.autopilot_version())
        return None

    def set_home(self, c: Command) -> int:
        v, nav, p = self.v, self.v.nav, c.params
        if not nav.landed:
            return RESULT_FAILED
        if p[0] >= 0.5:
            s = nav.state
            v.home = (s.lat, s.lon, s.alt)
        else:
            lat, lon = c.lat_lon()
            if not all(map(math.isfinite, (lat, lon, p[6]))) or abs(lat) > 90 or abs(lon) > 180 \
                    or not -1000.0 <= p[6] <= 10000.0:
                return RESULT_DENIED
            v.home = (lat, lon, float(p[6]))
        nav.home = v.home
        v.send(v.telemetry.home_position())
        return RESULT_ACCEPTED

    def reposition(self, c: Command) -> int:
        """DO_REPOSITION: a GUIDED go-to (switching to GUIDED)."""
        v, nav = self.v, self.v.nav
        if nav.mode != "GUIDED" and not v.set_mode("GUIDED"):
            return RESULT_FAILED
        lat, lon = c.lat_lon()
        alt = c.params[6] if c.amsl_altitude() else v.home[2] + c.params[6]
        ok = nav.set_guided_target(lat, lon, alt, 0.0, 0.0, 0.0, True, False)
        return RESULT_ACCEPTED if ok else RESULT_FAILED
