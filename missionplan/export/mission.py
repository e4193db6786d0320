"""A vehicle's mission set as plain data: mission, fence and rally items with the predicted timeline."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sitl.mavlink.protocol import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, MissionItem


@dataclass(frozen=True)
class VehicleMission:
    """Everything one vehicle gets: mission (seq 0 = home), fence and rally items.

    ``timeline_s[i]`` is the predicted time (seconds after the search start,
    i.e. the vehicle leaving its start cell at t = 1) at which mission item i
    completes; None for items not on the timeline (home, DO items before take-off).
    ``search_seq`` is the (first, last) seq of the search path, start cell to end cell.
    """

    vehicle_id: int
    mission: tuple[MissionItem, ...]
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    vehicle_type: str = "copter"
    cruise_speed_m_s: float = 10.0
    timeline_s: tuple[float | None, ...] = ()
    search_seq: tuple[int, int] | None = None
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def items(self, mission_type: int) -> tuple[MissionItem, ...]:
        """Items of one MAV_MISSION_TYPE."""
        return {MISSION_TYPE_MISSION: self.mission, MISSION_TYPE_FENCE: self.fence,
                MISSION_TYPE_RALLY: self.rally}[mission_type]

    @property
    def home(self) -> MissionItem:
        return self.mission[0]
