"""Mission items as plain data, shared by the exporters and the uploader.

The fields are those of MAVLink's MISSION_ITEM_INT: command, frame, params
1-4, x/y as int (lat/lon * 1e7 for global frames), z (altitude, metres), and
the mission type (0 mission, 1 fence, 2 rally). Sequence numbers are the
index in :attr:`VehicleMission.mission` (seq 0 is home, as ArduPilot expects).
This module knows MAVLink's numbers but does not import pymavlink: the
planner side stays free of it.
"""

from __future__ import annotations

from dataclasses import dataclass

# MAV_CMD (subset used by missionplan)
CMD_NAV_WAYPOINT = 16
CMD_NAV_LOITER_UNLIM = 17
CMD_NAV_LOITER_TIME = 19
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_NAV_DELAY = 93
CMD_DO_CHANGE_SPEED = 178
CMD_NAV_FENCE_RETURN_POINT = 5000
CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004
CMD_NAV_RALLY_POINT = 5100

NAV_COMMANDS = frozenset({CMD_NAV_WAYPOINT, CMD_NAV_LOITER_UNLIM, CMD_NAV_LOITER_TIME, CMD_NAV_RETURN_TO_LAUNCH,
                          CMD_NAV_LAND, CMD_NAV_TAKEOFF, CMD_NAV_DELAY})

# MAV_FRAME
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6

# MAV_MISSION_TYPE
MISSION_TYPE_MISSION = 0
MISSION_TYPE_FENCE = 1
MISSION_TYPE_RALLY = 2

# MAV_TYPE
MAV_TYPE_FIXED_WING = 1
MAV_TYPE_QUADROTOR = 2


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT without its seq (the seq is the position in its list)."""

    command: int
    frame: int = FRAME_GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # latitude * 1e7 in global frames
    y: int = 0  # longitude * 1e7 in global frames
    z: float = 0.0  # altitude in metres (relative or AMSL by frame)
    autocontinue: int = 1
    mission_type: int = MISSION_TYPE_MISSION

    @property
    def lat(self) -> float:
        return self.x / 1e7

    @property
    def lon(self) -> float:
        return self.y / 1e7

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)


def deg_to_int(deg: float) -> int:
    """Degrees to MAVLink's int 1e7, rounded (not truncated: MAVProxy's truncation loses 1e-7)."""
    return int(round(deg * 1e7))
