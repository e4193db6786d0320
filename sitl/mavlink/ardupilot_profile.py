"""How ArduPilot's AP_Mission returns the items it stores (what a verifying download sees).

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
