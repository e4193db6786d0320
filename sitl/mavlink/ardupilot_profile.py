"""ArduPilot's quirks: how AP_Mission stores items (what a verifying download sees), its flight modes,
and how much fence its storage holds (end of the module).

AP_Mission converts each MISSION_ITEM_INT to its own compact command
(``mavlink_int_to_mission_cmd``) and back (``mission_cmd_to_mavlink_int``);
the item a download returns differs from the one uploaded. Seen on ArduCopter
SITL V4.7.0-dev (docs/ardupilot-sitl.md) and read in AP_Mission.cpp:

- frames come back as their float twins, MAV_FRAME_MISSION as GLOBAL (:func:`stored_frame`);
  a command with a location is accepted only in those frames (:data:`LOCATION_FRAMES`);
- the altitude is kept in int32 cm, truncated (:func:`stored_altitude`); commands without a
  location (:data:`sitl.mavlink.protocol.LOCATION_COMMANDS`) come back with x = y = z = 0;
- NAV_LOITER_TURNS (18), NAV_LOITER_TIME (19), NAV_LOITER_TO_ALT (31):
  param4 (exit cross-track) comes back as 1 if it was > 0, else 0;
- NAV_LOITER_TIME (19): param3 (direction) comes back as -1 if it was < 0, else 1;
- NAV_LAND (21): param4 (yaw direction) comes back as -1 if it was < 0, else 1
  (a NaN keeps the default, 1) (:func:`returned_params`);
- ArduCopter keeps only param1 (the hold time) of NAV_WAYPOINT (:func:`dropped_params`).

The simulated autopilot stores items this way (:func:`stored_item`); the uploader's verification
accepts either the value sent or this form.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.protocol import (CMD_NAV_LAND, CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_TO_ALT, CMD_NAV_LOITER_TURNS,
                                   CMD_NAV_WAYPOINT, FLOAT_TWIN, FRAME_GLOBAL, FRAME_MISSION, GLOBAL_FRAMES,
                                   LOCATION_COMMANDS, MissionItem)

_XTRACK_PARAM4 = frozenset({CMD_NAV_LOITER_TURNS, CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_TO_ALT})

#: Frame as AP_Mission returns it, for every frame it accepts for a command with a location.
STORED_FRAME = {**{f: f for f in GLOBAL_FRAMES - set(FLOAT_TWIN)}, **FLOAT_TWIN, FRAME_MISSION: FRAME_GLOBAL}
LOCATION_FRAMES = frozenset(STORED_FRAME)

#: ArduPilot's magic param2 of MAV_CMD_COMPONENT_ARM_DISARM: arm or disarm without the checks.
ARM_FORCE_MAGIC = 21196


def _modes(enum: str, short: dict[str, str]) -> dict[str, int]:
    prefix = enum + "_"
    names = {e.name.removeprefix(prefix): k for k, e in mavlink.enums[enum].items() if not e.name.endswith("ENUM_END")}
    return {short.get(n, n): k for n, k in names.items()}


#: ArduPilot's custom modes (HEARTBEAT.custom_mode, DO_SET_MODE param2) by name, as ArduPilot names them.
COPTER_MODES = _modes("COPTER_MODE", {})
PLANE_MODES = _modes("PLANE_MODE", {"FLY_BY_WIRE_A": "FBWA", "FLY_BY_WIRE_B": "FBWB"})
MODES = {"copter": COPTER_MODES, "plane": PLANE_MODES}


def stored_frame(frame: int) -> int:
    """The frame AP_Mission returns for an item sent in ``frame`` (others unchanged)."""
    return STORED_FRAME.get(frame, frame)


def stored_altitude(z: float) -> float:
    """Altitude as ArduPilot returns it: float32 metres to int32 cm (truncated), back to metres."""
    return float(np.int32(np.float32(z) * np.float32(100.0))) / 100.0


def _direction(v: float) -> float:
    return -1.0 if (not math.isnan(v) and v < 0) else 1.0


def returned_params(command: int, params: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """params 1-4 of an item of ``command`` as AP_Mission returns them after storing ``params``."""
    p1, p2, p3, p4 = params
    if command in _XTRACK_PARAM4:
        p4 = 1.0 if p4 > 0 else 0.0          # NaN > 0 is False: 0
    if command == CMD_NAV_LOITER_TIME:
        p3 = _direction(p3)
    elif command == CMD_NAV_LAND:
        p4 = _direction(p4)
    return p1, p2, p3, p4


def dropped_params(command: int, vehicle_type: str) -> frozenset[int]:
    """Numbers (1-4) of the params that ``vehicle_type`` does not store for ``command`` (they come back 0)."""
    return frozenset({2, 3, 4}) if vehicle_type == "copter" and command == CMD_NAV_WAYPOINT else frozenset()


def _f32(v: float) -> float:
    return float(np.float32(v))  # the wire carries float32


def stored_item(it: MissionItem, vehicle_type: str) -> MissionItem:
    """``it`` as AP_Mission stores and returns it (frames, cm altitude, flag params, dropped params)."""
    frame = stored_frame(it.frame)
    params = list(returned_params(it.command, it.params))
    params[0] = it.param1
    for k in dropped_params(it.command, vehicle_type):
        params[k - 1] = 0.0
    x, y, z = it.x, it.y, it.z
    if it.command in LOCATION_COMMANDS:
        z = stored_altitude(z)
    else:
        x, y, z = 0, 0, 0.0
        frame = FRAME_GLOBAL if frame in LOCATION_FRAMES else frame
    p1, p2, p3, p4 = map(_f32, params)
    return MissionItem(command=it.command, frame=frame, param1=p1, param2=p2, param3=p3, param4=p4, x=int(x),
                       y=int(y), z=z, autocontinue=int(it.autocontinue), mission_type=it.mission_type)


# ------------------------------------------------------------------ fence storage (AC_PolyFence_loader)
#
# ArduPilot keeps the fence in the StorageManager's "fence" areas: on a board with 16 KB of storage
# or more (STORAGE_NUM_AREAS >= 13: Pixhawk 1, Cube and their successors; SITL too) ArduCopter has
# 48 + 256 + 256 = 560 bytes of them, ArduPlane and Rover 160 + 256 + 256 = 672 (StorageManager.cpp).
# AC_PolyFence_loader::write_fence refuses a fence whose fence_storage_space_required exceeds that:
# a 4-byte header, per polygon 1 type byte, 1 vertex-count byte (so at most 255 vertices) and 8 bytes
# a vertex, per circle 1 + 12 bytes, and 1 end-of-storage byte; an upload of more items than
# storage / 8 (max_items: 70 on a copter) is refused at MISSION_COUNT.

FENCE_STORAGE_BYTES = {"copter": 560, "plane": 672}
FENCE_HEADER_BYTES = 4
FENCE_END_BYTES = 1
FENCE_POLYGON_BYTES = 2
FENCE_VERTEX_BYTES = 8
FENCE_CIRCLE_BYTES = 13
FENCE_MAX_POLYGON_VERTICES = 255


def fence_storage_bytes(polygon_vertices: list[int], circles: int) -> int:
    """Bytes ArduPilot's fence storage needs for polygons of these vertex counts and ``circles`` circles."""
    return (FENCE_HEADER_BYTES + FENCE_END_BYTES + sum(FENCE_POLYGON_BYTES + FENCE_VERTEX_BYTES * n
                                                       for n in polygon_vertices) + FENCE_CIRCLE_BYTES * circles)


def fence_max_items(storage_bytes: int) -> int:
    """The most fence items an upload may announce (AC_PolyFence_loader::max_items)."""
    return storage_bytes // FENCE_VERTEX_BYTES
