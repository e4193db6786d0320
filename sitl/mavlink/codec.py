"""Mission items on the wire: MISSION_ITEM / MISSION_ITEM_INT <-> :class:`MissionItem` (both sides use it).

The ground-station client (uploads, downloads) and the simulated autopilot (its mission server)
decode and encode items here, so that they cannot disagree. MAVLink's rule ("Mission Protocol",
MISSION_ITEM and MISSION_ITEM_INT in common.xml): x/y are latitude/longitude, degrees in the float
MISSION_ITEM and degrees * 1e7 in MISSION_ITEM_INT, only where they are a position
(:func:`sitl.mavlink.protocol.xy_is_position`: global frames); in local frames they are metres,
otherwise plain parameters, and cross between the two messages unscaled.

:func:`item_payloads` is the uploader's fast encoder: the MISSION_ITEM_INT payloads of a whole
mission in one pass, ready for :class:`sitl.mavlink.fastpath.PreEncoded`.
"""

from __future__ import annotations

import struct
from typing import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.protocol import MissionItem, xy_is_position

MISSION_ITEM_INT_ID = mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT
MISSION_ITEM_INT_CRC_EXTRA = mavlink.MAVLink_mission_item_int_message.crc_extra
#: MISSION_ITEM_INT's wire layout (MAVLink 2: fields sorted by size, then the extension mission_type):
#: param1-4, x, y, z, seq, command, target_system, target_component, frame, current, autocontinue, mission_type
ITEM_INT_STRUCT = struct.Struct("<ffffiifHHBBBBBB")


def scaled_xy(msg) -> tuple[float, float]:
    """x, y of a MISSION_ITEM(_INT) message in MISSION_ITEM_INT's units (not rounded: a float MISSION_ITEM's
    latitude/longitude times 1e7, anything else as it is)."""
    if msg.get_type() == "MISSION_ITEM" and xy_is_position(msg.frame, msg.command):
        return msg.x * 1e7, msg.y * 1e7
    return msg.x, msg.y


def item_from_msg(msg) -> MissionItem:
    """A MISSION_ITEM_INT or MISSION_ITEM message as a MissionItem (float lat/lon rounded to 1e-7 deg; other
    float x/y truncated to int, as an autopilot's C cast does)."""
    x, y = scaled_xy(msg)
    if msg.get_type() == "MISSION_ITEM" and xy_is_position(msg.frame, msg.command):
        x, y = round(x), round(y)
    return MissionItem(command=msg.command, frame=msg.frame, param1=msg.param1, param2=msg.param2,
                       param3=msg.param3, param4=msg.param4, x=int(x), y=int(y), z=float(msg.z),
                       autocontinue=msg.autocontinue, mission_type=getattr(msg, "mission_type", 0))


def item_int_msg(it: MissionItem, seq: int, target_system: int, target_component: int, mission_type: int):
    """``it`` as the MISSION_ITEM_INT message with sequence number ``seq`` (current = 0)."""
    return mavlink.MAVLink_mission_item_int_message(target_system, target_component, seq, it.frame, it.command, 0,
                                                    it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                    it.x, it.y, it.z, mission_type)


def item_float_msg(it: MissionItem, seq: int, target_system: int, target_component: int, mission_type: int):
    """``it`` as the float MISSION_ITEM message with sequence number ``seq`` (current = 0)."""
    x, y = (it.x / 1e7, it.y / 1e7) if xy_is_position(it.frame, it.command) else (float(it.x), float(it.y))
    return mavlink.MAVLink_mission_item_message(target_system, target_component, seq, it.frame, it.command, 0,
                                                it.autocontinue, it.param1, it.param2, it.param3, it.param4, x, y,
                                                it.z, mission_type)


def item_payloads(items: Sequence[MissionItem], target_system: int, target_component: int,
                  mission_type: int) -> list[bytes]:
    """MISSION_ITEM_INT payloads (seq = index, current = 0) for every item.

    Byte for byte what pymavlink's ``mission_item_int_encode(...).pack`` puts
    between header and CRC (trailing zero bytes are stripped later, by
    :class:`sitl.mavlink.fastpath.PreEncoded`). One ``struct.pack`` per item: three times
    faster than filling a numpy structured array from the items (measured:
    0.11 against 0.32 ms for 501 items; filling the array from Python objects
    costs more than the vectorised packing saves). Raises ValueError for x/y
    outside int32 or a param outside float32, as pymavlink's packing would.
    """
    pack = ITEM_INT_STRUCT.pack
    try:
        return [pack(it.param1, it.param2, it.param3, it.param4, int(it.x), int(it.y), it.z, seq, it.command,
                     target_system, target_component, it.frame, 0, it.autocontinue, mission_type)
                for seq, it in enumerate(items)]
    except (struct.error, OverflowError) as exc:
        bad = next((k for k, it in enumerate(items) if not _packs(it)), None)
        raise ValueError(f"mission item {bad}: {exc}") from None


def _packs(it: MissionItem) -> bool:
    try:
        ITEM_INT_STRUCT.pack(it.param1, it.param2, it.param3, it.param4, int(it.x), int(it.y), it.z, 0, it.command,
                             0, 0, it.frame, 0, it.autocontinue, 0)
        return True
    except (struct.error, OverflowError):
        return False
