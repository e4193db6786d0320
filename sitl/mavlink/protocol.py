"""The MAVLink protocol table: the numbers and facts the client, the exporter and the simulator share.

Every number is read from pymavlink's dialect (``pymavlink.dialects.v20.ardupilotmega``, which
holds common.xml and ArduPilot's additions), never copied; this module names the ones missionplan
uses and adds the facts built on them: which commands carry a position (:data:`LOCATION_COMMANDS`),
which are NAV commands (:data:`NAV_COMMANDS`), the kinds of frames, the mission results with their
texts. How ArduPilot changes an item when it stores it is :mod:`sitl.mavlink.ardupilot_profile`.

Mission items are plain data (:class:`MissionItem`): the fields of MAVLink's MISSION_ITEM_INT,
command, frame, params 1-4, x/y as int (lat/lon * 1e7 in global frames), z (altitude, metres) and
the mission type (0 mission, 1 fence, 2 rally). Sequence numbers are the index in
:attr:`VehicleMission.mission` (seq 0 is home, as ArduPilot expects).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# ---------------------------------------------------------------- MAV_CMD
CMD_NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
CMD_NAV_LOITER_UNLIM = mavlink.MAV_CMD_NAV_LOITER_UNLIM
CMD_NAV_LOITER_TURNS = mavlink.MAV_CMD_NAV_LOITER_TURNS
CMD_NAV_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME
CMD_NAV_RETURN_TO_LAUNCH = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND
CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
CMD_NAV_VTOL_TAKEOFF = mavlink.MAV_CMD_NAV_VTOL_TAKEOFF
CMD_NAV_LOITER_TO_ALT = mavlink.MAV_CMD_NAV_LOITER_TO_ALT
CMD_NAV_SPLINE_WAYPOINT = mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT
CMD_NAV_DELAY = mavlink.MAV_CMD_NAV_DELAY
CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
CMD_DO_JUMP = mavlink.MAV_CMD_DO_JUMP
CMD_DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
CMD_DO_SET_HOME = mavlink.MAV_CMD_DO_SET_HOME
CMD_DO_REPOSITION = mavlink.MAV_CMD_DO_REPOSITION
CMD_DO_SET_MISSION_CURRENT = mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
CMD_MISSION_START = mavlink.MAV_CMD_MISSION_START
CMD_COMPONENT_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
CMD_REQUEST_AUTOPILOT_CAPABILITIES = mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
CMD_NAV_FENCE_RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CMD_NAV_FENCE_CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CMD_NAV_FENCE_CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
CMD_NAV_RALLY_POINT = mavlink.MAV_CMD_NAV_RALLY_POINT

#: Every MAV_CMD the dialect knows (an autopilot answers others with MAV_MISSION_UNSUPPORTED).
KNOWN_COMMANDS = frozenset(mavlink.enums["MAV_CMD"]) - {mavlink.MAV_CMD_ENUM_END}

#: The NAV commands missionplan writes (:attr:`MissionItem.is_nav`); every other item it writes is a DO
#: command, run between two NAV commands.
NAV_COMMANDS = frozenset({CMD_NAV_WAYPOINT, CMD_NAV_LOITER_UNLIM, CMD_NAV_LOITER_TIME, CMD_NAV_RETURN_TO_LAUNCH,
                          CMD_NAV_LAND, CMD_NAV_TAKEOFF, CMD_NAV_DELAY})

#: Commands whose params 5-7 are a position (latitude, longitude, altitude), so that an autopilot stores
#: a location with them (ArduPilot's AP_Mission; the others come back with x = y = z = 0).
LOCATION_COMMANDS = frozenset({
    CMD_NAV_WAYPOINT, CMD_NAV_LOITER_UNLIM, CMD_NAV_LOITER_TURNS, CMD_NAV_LOITER_TIME, CMD_NAV_LAND,
    CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND_LOCAL, mavlink.MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT,
    CMD_NAV_LOITER_TO_ALT, CMD_NAV_SPLINE_WAYPOINT, mavlink.MAV_CMD_NAV_VTOL_TAKEOFF, mavlink.MAV_CMD_NAV_VTOL_LAND,
    mavlink.MAV_CMD_DO_LAND_START, mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_DO_SET_ROI,
    CMD_NAV_FENCE_RETURN_POINT, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_RALLY_POINT})

# ---------------------------------------------------------------- MAV_FRAME
FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL
FRAME_MISSION = mavlink.MAV_FRAME_MISSION
FRAME_GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT
FRAME_GLOBAL_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_GLOBAL_TERRAIN_ALT = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT
FRAME_GLOBAL_TERRAIN_ALT_INT = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT

#: The "_INT" global frames and their twins: the same frame, named for the scaled-integer messages.
FLOAT_TWIN = {FRAME_GLOBAL_INT: FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT,
              FRAME_GLOBAL_TERRAIN_ALT_INT: FRAME_GLOBAL_TERRAIN_ALT}
#: WGS84 frames: x/y are latitude/longitude (degrees; * 1e7 in the int messages). In every other frame
#: they are metres (local frames) or plain command parameters (MAV_FRAME_MISSION).
GLOBAL_FRAMES = frozenset(FLOAT_TWIN) | frozenset(FLOAT_TWIN.values())
#: Global frames whose altitude is above mean sea level (the others: above home, or above terrain).
AMSL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})


def xy_is_position(frame: int, command: int) -> bool:
    """Whether an item's x/y are latitude/longitude: a global frame, or MAV_FRAME_MISSION (no coordinate
    frame: x/y are the command's params 5/6) for a command whose params 5/6 are latitude/longitude."""
    return frame in GLOBAL_FRAMES or (frame == FRAME_MISSION and command in LOCATION_COMMANDS)


# ---------------------------------------------------------------- MAV_MISSION_TYPE, MAV_MISSION_RESULT
MISSION_TYPE_MISSION = mavlink.MAV_MISSION_TYPE_MISSION
MISSION_TYPE_FENCE = mavlink.MAV_MISSION_TYPE_FENCE
MISSION_TYPE_RALLY = mavlink.MAV_MISSION_TYPE_RALLY
MISSION_TYPE_ALL = mavlink.MAV_MISSION_TYPE_ALL
MISSION_TYPE_NAMES = {MISSION_TYPE_MISSION: "mission", MISSION_TYPE_FENCE: "fence", MISSION_TYPE_RALLY: "rally"}

MISSION_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
MISSION_ERROR = mavlink.MAV_MISSION_ERROR
MISSION_UNSUPPORTED_FRAME = mavlink.MAV_MISSION_UNSUPPORTED_FRAME
MISSION_UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED
MISSION_NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
MISSION_INVALID = mavlink.MAV_MISSION_INVALID
MISSION_INVALID_PARAM1 = mavlink.MAV_MISSION_INVALID_PARAM1
MISSION_INVALID_PARAM5_X = mavlink.MAV_MISSION_INVALID_PARAM5_X
MISSION_INVALID_PARAM6_Y = mavlink.MAV_MISSION_INVALID_PARAM6_Y
MISSION_INVALID_PARAM7 = mavlink.MAV_MISSION_INVALID_PARAM7
MISSION_INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
MISSION_DENIED = mavlink.MAV_MISSION_DENIED
MISSION_OPERATION_CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED

#: MAV_MISSION_RESULT -> (name, description), the dialect's words (first letter lower case, no full stop).
MISSION_RESULT_TEXT = {code: (e.name, e.description[:1].lower() + e.description[1:].rstrip("."))
                       for code, e in mavlink.enums["MAV_MISSION_RESULT"].items()
                       if e.name != "MAV_MISSION_RESULT_ENUM_END"}
#: Results about one item (its frame, command or a parameter): sending the same item again cannot cure them.
MISSION_ITEM_ERRORS = frozenset({MISSION_UNSUPPORTED_FRAME, MISSION_UNSUPPORTED, MISSION_INVALID}
                                | set(range(MISSION_INVALID_PARAM1, MISSION_INVALID_PARAM7 + 1)))


def result_text(code: int) -> str:
    """'MAV_MISSION_X (description)' for a MAV_MISSION_RESULT code."""
    name, desc = MISSION_RESULT_TEXT.get(int(code), (f"MAV_MISSION_RESULT {code}", "unknown result"))
    return f"{name} ({desc})"


# ---------------------------------------------------------------- MAV_RESULT (command acknowledgements)
RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
RESULT_TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
RESULT_DENIED = mavlink.MAV_RESULT_DENIED
RESULT_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
RESULT_FAILED = mavlink.MAV_RESULT_FAILED
RESULT_IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
#: MAV_RESULT -> its name without the prefix ("ACCEPTED", "DENIED", ...).
RESULT_NAMES = {code: e.name.removeprefix("MAV_RESULT_") for code, e in mavlink.enums["MAV_RESULT"].items()
                if e.name != "MAV_RESULT_ENUM_END"}

# ---------------------------------------------------------------- vehicles and modes
MAV_TYPE_FIXED_WING = mavlink.MAV_TYPE_FIXED_WING
MAV_TYPE_QUADROTOR = mavlink.MAV_TYPE_QUADROTOR
MAV_TYPE_GCS = mavlink.MAV_TYPE_GCS
AUTOPILOT_ARDUPILOTMEGA = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID  # (what a ground station's HEARTBEAT says)
COMP_ID_AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1
COMP_ID_MISSIONPLANNER = mavlink.MAV_COMP_ID_MISSIONPLANNER
MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
PARAM_TYPE_INT32 = mavlink.MAV_PARAM_TYPE_INT32
PARAM_TYPE_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

# ---------------------------------------------------------------- SET_POSITION_TARGET_*.type_mask
TYPEMASK_Z_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
TYPEMASK_POSITION_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                            | TYPEMASK_Z_IGNORE)
TYPEMASK_VELOCITY_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
                            | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
TYPEMASK_ACCELERATION_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                                | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                                | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
TYPEMASK_YAW_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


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
