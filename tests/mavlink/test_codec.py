"""One item codec for the client and the simulated autopilot (sitl/mavlink/codec.py, issue 15).

MAVLink's rule: a float MISSION_ITEM carries latitude/longitude in degrees where x/y are a position
(global frames; MAV_FRAME_MISSION for a command whose params 5/6 are a position) and MISSION_ITEM_INT
carries them * 1e7; in local frames x/y are metres and cross unscaled. The client used to scale only
frames 0, 3 and 10 (so frame 6 came back as 47 instead of 473977420), the simulator always scaled
(local-frame metres came back * 1e7).
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.codec import item_float_msg, item_from_msg, item_int_msg
from sitl.mavlink.protocol import (CMD_DO_CHANGE_SPEED, CMD_NAV_WAYPOINT, FRAME_GLOBAL, FRAME_GLOBAL_INT,
                                   FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT,
                                   FRAME_GLOBAL_TERRAIN_ALT_INT, FRAME_MISSION, MissionItem)

LAT, LON = 47.397742, 8.545594
FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED


def _float(frame, command=CMD_NAV_WAYPOINT, x=LAT, y=LON):
    """A float MISSION_ITEM as it arrives (packed and parsed: float32 x/y)."""
    mav = mavlink.MAVLink(None, 1, 1)
    m = mavlink.MAVLink_mission_item_message(1, 1, 3, frame, command, 0, 1, 0.0, 0.0, 0.0, 0.0, x, y, 30.0, 0)
    return mav.decode(bytearray(m.pack(mav)))


@pytest.mark.parametrize("frame", [FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_INT,
                                   FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT_INT, FRAME_MISSION])
def test_a_float_position_is_scaled_in_every_global_frame(frame):
    it = item_from_msg(_float(frame))
    assert abs(it.x - 473977420) < 50 and abs(it.y - 85455940) < 150  # float32 degrees: about 1e-6 deg
    assert it.frame == frame and it.z == 30.0


def test_local_metres_and_plain_parameters_are_not_scaled():
    it = item_from_msg(_float(FRAME_LOCAL_NED, x=12.0, y=-7.0))
    assert (it.x, it.y) == (12, -7)  # metres, not 1.2e8 / -7e7
    do = item_from_msg(_float(FRAME_MISSION, CMD_DO_CHANGE_SPEED, x=3.0, y=0.0))  # params 5/6 of a DO command
    assert (do.x, do.y) == (3, 0)


@pytest.mark.parametrize("it", [MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, x=473977420, y=85455940,
                                            z=30.0),
                                MissionItem(CMD_NAV_WAYPOINT, FRAME_LOCAL_NED, x=120, y=-70, z=5.0),
                                MissionItem(CMD_DO_CHANGE_SPEED, FRAME_MISSION, 1, 8.0, -1, 0)])
def test_both_messages_round_trip(it):
    assert item_from_msg(item_int_msg(it, 3, 1, 1, 0)) == it
    back = item_from_msg(item_float_msg(it, 3, 1, 1, 0))
    assert back.command == it.command and back.frame == it.frame
    assert abs(back.x - it.x) <= 1 and abs(back.y - it.y) <= 1
