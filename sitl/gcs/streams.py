"""The telemetry the ground station asks every vehicle to stream in flight (MAV_CMD_SET_MESSAGE_INTERVAL).

ArduPilot streams a serial port's telemetry only at its SRn_ rates, which may be 0, so the
flight asks for what the monitor and the time keeper read. (The ArduPilot SITL launcher asks
for its own streams while it waits for an instance to be ready:
:data:`sitl.launch.readiness.READINESS_STREAMS_HZ`.)
"""

from __future__ import annotations

import threading
from typing import Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mavlink.link import VehicleLink

FLIGHT_STREAMS_HZ = {mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
                     mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT: 2.0}
"""{MAVLink message id: Hz of vehicle clock}: position (the monitor's track) and the item being flown."""


def request_streams(vehicles: Mapping[int, VehicleLink], vehicle_types: Mapping[int, str],
                    rates_hz: Mapping[int, float] = FLIGHT_STREAMS_HZ) -> None:
    """Ask every vehicle for ``rates_hz`` (concurrently; a vehicle that refuses keeps its own rates)."""
    from sitl.gcs.command_client import CommandClient, CommandFailed

    def one(vid: int) -> None:
        cmd = CommandClient(vehicles[vid], vehicle_type=vehicle_types[vid], retries=2)
        for msg_id, hz in rates_hz.items():
            try:
                cmd.set_message_interval(msg_id, hz)
            except CommandFailed:
                pass

    threads = [threading.Thread(target=one, args=(vid,), daemon=True) for vid in vehicles]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
