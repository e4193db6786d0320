"""How ArduPilot's AP_Mission returns the items it stores (what a verifying download sees), and how
much fence its storage holds (end of the module).

AP_Mission converts each MISSION_ITEM_INT to its own compact command
(``mavlink_int_to_mission_cmd``) and back (``mission_cmd_to_mavlink_int``);
some parameters survive only as a flag. Seen on ArduCopter SITL V4.7.0-dev
(docs/ardupilot-sitl.md) and read in AP_Mission.cpp:

- NAV_LOITER_TURNS (18), NAV_LOITER_TIME (19), NAV_LOITER_TO_ALT (31):
  param4 (exit cross-track) comes back as 1 if it was > 0, else 0;
- NAV_LOITER_TIME (19): param3 (direction) comes back as -1 if it was < 0, else 1;
- NAV_LAND (21): param4 (yaw direction) comes back as -1 if it was < 0, else 1
  (a NaN keeps the default, 1).

The simulated autopilot stores items this way; the uploader's verification
accepts either the value sent or this form.
"""

from __future__ import annotations

import math

CMD_NAV_LOITER_TURNS = 18
CMD_NAV_LOITER_TIME = 19
CMD_NAV_LAND = 21
CMD_NAV_LOITER_TO_ALT = 31

_XTRACK_PARAM4 = frozenset({CMD_NAV_LOITER_TURNS, CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_TO_ALT})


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
