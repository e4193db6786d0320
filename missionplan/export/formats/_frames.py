"""Frame conventions shared by the ground-station formats.

Files written by QGroundControl and Mission Planner carry the float frames
(MAV_FRAME_GLOBAL_RELATIVE_ALT = 3, MAV_FRAME_GLOBAL = 0); the uploader sends
MISSION_ITEM_INT with the _INT frames (6, 5). Writers map 6 -> 3 and 5 -> 0;
readers map back 3 -> 6 and 0 -> 5 for every mission item but home (seq 0,
which stays MAV_FRAME_GLOBAL). lat/lon are scaled by 1e7 only in global frames.

Degrees are written one tenth of a 1e-7 unit away from zero (:func:`file_degrees`):
QGroundControl, Mission Planner and MAVProxy all truncate ``degrees * 1e7`` to an
integer when they build MISSION_ITEM_INT, so the exact decimal of an int32 value
comes out one unit short whenever the product lands just below it (8 % of the
coordinates of the paper missions). The nudged value truncates and rounds to the
intended integer alike.
"""

from __future__ import annotations

from sitl.mavlink.protocol import FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT

DEGREE_NUDGE = 0.1
"""How far (in 1e-7 degree units) written degrees sit away from zero (module doc)."""

GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
_TO_FILE = {FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT: FRAME_GLOBAL}
_FROM_FILE = {FRAME_GLOBAL_RELATIVE_ALT: FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL: FRAME_GLOBAL_INT}


def to_file_frame(frame: int) -> int:
    """The frame a GCS file stores for an item sent with ``frame``."""
    return _TO_FILE.get(frame, frame)


def from_file_frame(frame: int, is_home: bool = False) -> int:
    """The MISSION_ITEM_INT frame of a file item (home keeps MAV_FRAME_GLOBAL)."""
    return frame if is_home else _FROM_FILE.get(frame, frame)


def wpl_degrees(units: int) -> str:
    """Degrees of an int 1e7 value as a WPL column: 8 decimals, the last a 1 (module doc)."""
    if units == 0:
        return "0.00000000"
    mag = abs(int(units))
    return f"{'-' if units < 0 else ''}{mag // 10**7}.{mag % 10**7:07d}1"


def file_degrees(units: int) -> float:
    """Degrees of an int 1e7 value for a JSON file, nudged like :func:`wpl_degrees`."""
    return float(wpl_degrees(units))
