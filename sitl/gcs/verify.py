"""Verification of an upload: the mission downloaded against the one sent, with ArduPilot's tolerances.

A vehicle changes what it stores (``docs/ardupilot.md``): seq 0 of a mission is replaced by the
vehicle's home, frames come back changed (6->3, 5->0, 2->0, 11->10), z is rounded to cm, copter
keeps only param1 of NAV_WAYPOINT, direction and cross-track params come back as flags
(:mod:`sitl.mavlink.ardupilot_profile`, which the simulated autopilot stores by).
"""

from __future__ import annotations

import math
from typing import Sequence

from sitl.mavlink.ardupilot_profile import dropped_params, returned_params, stored_frame
from sitl.mavlink.protocol import LOCATION_COMMANDS, MISSION_TYPE_MISSION, MissionItem

Z_TOLERANCE_M = 0.011  # ArduPilot stores altitude in cm
XY_TOLERANCE = 1  # lat/lon in 1e-7 deg (ArduPilot returns them exactly; one unit of slack)
PARAM_ABS_TOLERANCE = 1e-3
PARAM_REL_TOLERANCE = 1e-5


def _param_close(a: float, b: float) -> bool:
    if math.isnan(a):
        return math.isnan(b) or b == 0.0
    if math.isnan(b):
        return False
    return abs(a - b) <= PARAM_ABS_TOLERANCE + PARAM_REL_TOLERANCE * abs(a)


def compare_items(sent: Sequence[MissionItem], got: Sequence[MissionItem], mission_type: int = MISSION_TYPE_MISSION,
                  vehicle_type: str = "copter") -> list[str]:
    """Differences between an uploaded and a downloaded mission, with ArduPilot's tolerances (issue 6 part 2).

    Empty list: the vehicle holds the mission. Allowed: home (mission seq 0)
    replaced; frames 6->3, 5->0, 2->0, 11->10; z to cm; lat/lon +-1e-7 deg;
    copter NAV_WAYPOINT params 2-4 returned as 0; NaN params returned as 0;
    direction and cross-track params returned as flags (:mod:`sitl.mavlink.ardupilot_profile`);
    commands without a location returned with x = y = z = 0 and any frame.
    """
    diffs: list[str] = []
    if len(sent) != len(got):
        diffs.append(f"vehicle holds {len(got)} items, {len(sent)} were sent")
        return diffs
    for seq, (a, b) in enumerate(zip(sent, got)):
        if mission_type == MISSION_TYPE_MISSION and seq == 0:
            continue  # home: the vehicle substitutes its own
        if a.command != b.command:
            diffs.append(f"item {seq}: command {b.command} != {a.command}")
            continue
        if a.command in LOCATION_COMMANDS and stored_frame(a.frame) != stored_frame(b.frame):
            diffs.append(f"item {seq}: frame {b.frame} != {a.frame}")
        dropped = dropped_params(a.command, vehicle_type)
        flags = returned_params(a.command, a.params)
        for k, (pa, pb, pf) in enumerate(zip(a.params, b.params, flags), start=1):
            if k in dropped and pb == 0.0:
                continue
            if not (_param_close(pa, pb) or pf == pb):
                diffs.append(f"item {seq}: param{k} {pb:g} != {pa:g}")
        if a.command not in LOCATION_COMMANDS and b.x == 0 and b.y == 0 and b.z == 0:
            continue  # ArduPilot stores no location for DO commands
        if abs(a.x - b.x) > XY_TOLERANCE or abs(a.y - b.y) > XY_TOLERANCE:
            diffs.append(f"item {seq}: x,y {b.x},{b.y} != {a.x},{a.y}")
        if not (abs(a.z - b.z) <= Z_TOLERANCE_M or (math.isnan(a.z) and math.isnan(b.z))):
            diffs.append(f"item {seq}: z {b.z:g} != {a.z:g}")
    return diffs

