"""MAVLink command protocol client: COMMAND_LONG with ACK wait and retries, PARAM_SET with verify.

Per https://mavlink.io/en/services/command.html: a COMMAND_LONG is resent
(with ``confirmation`` counting up) until a COMMAND_ACK for that command
arrives; MAV_RESULT_IN_PROGRESS extends the wait; every other result ends the
exchange, and anything but ACCEPTED raises :class:`CommandFailed` with the
result's name. PARAM_SET (https://mavlink.io/en/services/parameter.html) is
resent until a PARAM_VALUE with the same id and value comes back.

For the flight monitor and ``missionplan fly``::

    from sitl.mavlink.link import Link
    from sitl.gcs.command_client import CommandClient
    with Link("udpout:127.0.0.1:14561", tlog="flight.tlog") as link:
        v = link.wait_vehicle()
        cmd = CommandClient(v, vehicle_type="copter")
        cmd.set_mode("GUIDED"); cmd.arm(); cmd.mission_start()
        cmd.change_speed(12.0); cmd.param_set("WPNAV_SPEED", 1200)
        h = v.subscribe(on_position, "GLOBAL_POSITION_INT")   # telemetry in the receive thread

ArduPilot refuses to arm until its EKF is ready (about 40 s sim time after
boot, ``docs/ardupilot.md``): :meth:`CommandClient.arm` takes
``until_s`` to keep asking once a second (TEMPORARILY_REJECTED / FAILED) until then.
"""

from __future__ import annotations

import math
import queue
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.ardupilot_profile import ARM_FORCE_MAGIC, MODES
from sitl.mavlink.protocol import (CMD_COMPONENT_ARM_DISARM, CMD_DO_CHANGE_SPEED, CMD_DO_SET_MODE, CMD_MISSION_START,
                                   CMD_NAV_TAKEOFF, CMD_SET_MESSAGE_INTERVAL, MODE_FLAG_CUSTOM_MODE_ENABLED,
                                   PARAM_TYPE_REAL32, RESULT_ACCEPTED, RESULT_FAILED, RESULT_IN_PROGRESS,
                                   RESULT_NAMES, RESULT_TEMPORARILY_REJECTED)

COMMAND_TIMEOUT_S = 0.5  # wait for COMMAND_ACK before resending (MAVSDK's default)
COMMAND_RETRIES = 5  # resends before giving up
COMMAND_IN_PROGRESS_TIMEOUT_S = 5.0  # after MAV_RESULT_IN_PROGRESS, wait this long for the final ACK
PARAM_TIMEOUT_S = 0.5
PARAM_RETRIES = 5
ARM_RETRY_INTERVAL_S = 1.0  # ArduPilot pre-arm checks: ask again once a second


class CommandFailed(Exception):
    """A command the vehicle refused (its MAV_RESULT) or never acknowledged."""

    def __init__(self, message: str, command: int | None = None, result: int | None = None):
        super().__init__(message)
        self.command, self.result = command, result


class CommandClient:
    """MAVLink command and parameter protocol client for one :class:`sitl.mavlink.link.VehicleLink`.

    Parameters: ``vehicle``, ``vehicle_type`` ('copter' | 'plane': mode numbers),
    ``timeout_s``/``retries`` (per COMMAND_LONG exchange).
    """

    def __init__(self, vehicle, vehicle_type: str = "copter", timeout_s: float = COMMAND_TIMEOUT_S,
                 retries: int = COMMAND_RETRIES):
        self.vehicle = vehicle
        self.vehicle_type = vehicle_type
        self.timeout_s = timeout_s
        self.retries = retries

    def _name(self, command: int) -> str:
        e = mavlink.enums["MAV_CMD"].get(command)
        return e.name if e is not None else f"MAV_CMD {command}"

    def command_long(self, command: int, p1: float = 0, p2: float = 0, p3: float = 0, p4: float = 0,
                     p5: float = 0, p6: float = 0, p7: float = 0, timeout_s: float | None = None,
                     retries: int | None = None) -> int:
        """Send COMMAND_LONG until its COMMAND_ACK; returns MAV_RESULT ACCEPTED or raises CommandFailed."""
        v = self.vehicle
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        retries = self.retries if retries is None else retries
        me = v.link.source_system
        acks: queue.Queue = queue.Queue()
        h = v.subscribe(lambda m: acks.put(m) if m.command == command and m.target_system in (me, 0) else None,
                        "COMMAND_ACK")
        try:
            for confirmation in range(retries + 1):
                v.send(v.mav.command_long_encode(v.system_id, v.component_id, command, min(confirmation, 255),
                                                 p1, p2, p3, p4, p5, p6, p7))
                wait = timeout_s
                while True:
                    try:
                        ack = acks.get(timeout=wait)
                    except queue.Empty:
                        ack = None
                        break
                    if ack.result != RESULT_IN_PROGRESS:
                        break
                    wait = COMMAND_IN_PROGRESS_TIMEOUT_S
                if ack is None:
                    continue
                if ack.result == RESULT_ACCEPTED:
                    return ack.result
                raise CommandFailed(f"vehicle {v.system_id}: {self._name(command)}: "
                                    f"{RESULT_NAMES.get(ack.result, ack.result)}", command, ack.result)
        finally:
            v.unsubscribe(h)
        raise CommandFailed(f"vehicle {v.system_id}: {self._name(command)}: no COMMAND_ACK after "
                            f"{retries + 1} tries of {timeout_s:g} s", command, None)

    # -- the commands a flight needs
    def arm(self, force: bool = False, until_s: float = 0.0) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(1); with ``until_s``, keep asking once a second while refused."""
        deadline = time.monotonic() + until_s
        while True:
            try:
                self.command_long(CMD_COMPONENT_ARM_DISARM, 1, ARM_FORCE_MAGIC if force else 0)
                return
            except CommandFailed as exc:
                if exc.result not in (RESULT_TEMPORARILY_REJECTED, RESULT_FAILED) or \
                        time.monotonic() + ARM_RETRY_INTERVAL_S > deadline:
                    raise
            time.sleep(ARM_RETRY_INTERVAL_S)

    def disarm(self, force: bool = False) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(0)."""
        self.command_long(CMD_COMPONENT_ARM_DISARM, 0, ARM_FORCE_MAGIC if force else 0)

    def mode_number(self, mode: str | int) -> int:
        """ArduPilot custom mode number for a name like 'GUIDED' (ints pass through)."""
        if isinstance(mode, int):
            return mode
        try:
            return MODES[self.vehicle_type][mode.upper()]
        except KeyError:
            raise ValueError(f"unknown {self.vehicle_type} mode {mode!r}") from None

    def set_mode(self, mode: str | int) -> None:
        """MAV_CMD_DO_SET_MODE with the ArduPilot custom mode."""
        self.command_long(CMD_DO_SET_MODE, MODE_FLAG_CUSTOM_MODE_ENABLED, self.mode_number(mode))

    def mission_start(self, first: int = 0, last: int = 0) -> None:
        """MAV_CMD_MISSION_START (ArduPilot switches to AUTO)."""
        self.command_long(CMD_MISSION_START, first, last)

    def takeoff(self, alt_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` (GUIDED mode, armed)."""
        self.command_long(CMD_NAV_TAKEOFF, p7=alt_m)

    def change_speed(self, speed_m_s: float, speed_type: int = 1) -> None:
        """MAV_CMD_DO_CHANGE_SPEED (p1 type: 0 air, 1 ground; p2 m/s; p3 -1 throttle unchanged)."""
        self.command_long(CMD_DO_CHANGE_SPEED, speed_type, speed_m_s, -1)

    def set_message_interval(self, message_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL (rate 0: stop)."""
        self.command_long(CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz if rate_hz > 0 else -1)

    # -- parameters
    def param_set(self, name: str, value: float, param_type: int = PARAM_TYPE_REAL32,
                  timeout_s: float = PARAM_TIMEOUT_S, retries: int = PARAM_RETRIES) -> float:
        """PARAM_SET resent until PARAM_VALUE echoes ``name`` with ``value`` (float32 tolerance); returns it."""
        v = self.vehicle
        target = float(value)

        def pred(m):
            return _param_id(m) == name

        last = None
        for _ in range(retries + 1):
            m = v.request(v.mav.param_set_encode(v.system_id, v.component_id, name.encode("ascii"), target,
                                                 param_type), "PARAM_VALUE", timeout=timeout_s, predicate=pred)
            if m is None:
                continue
            last = m.param_value
            if math.isclose(m.param_value, target, rel_tol=1e-6, abs_tol=1e-6):
                return m.param_value
        if last is not None:
            raise CommandFailed(f"vehicle {v.system_id}: PARAM_SET {name}={target:g}: vehicle kept {last:g}")
        raise CommandFailed(f"vehicle {v.system_id}: PARAM_SET {name}: no PARAM_VALUE after {retries + 1} tries")

    def param_get(self, name: str, timeout_s: float = PARAM_TIMEOUT_S, retries: int = PARAM_RETRIES) -> float:
        """PARAM_REQUEST_READ by name, resent until its PARAM_VALUE; returns the value."""
        v = self.vehicle
        for _ in range(retries + 1):
            m = v.request(v.mav.param_request_read_encode(v.system_id, v.component_id, name.encode("ascii"), -1),
                          "PARAM_VALUE", timeout=timeout_s, predicate=lambda m: _param_id(m) == name)
            if m is not None:
                return m.param_value
        raise CommandFailed(f"vehicle {v.system_id}: PARAM_REQUEST_READ {name}: no PARAM_VALUE")


def _param_id(msg) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")
