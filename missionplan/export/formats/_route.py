"""A mission's flown route as points: what the KML and GPX writers draw."""

from __future__ import annotations

from sitl.mavlink.protocol import CMD_NAV_RETURN_TO_LAUNCH, FRAME_GLOBAL, FRAME_GLOBAL_INT
from missionplan.export.formats._frames import GLOBAL_FRAMES
from missionplan.export.mission import VehicleMission


def mission_route(vm: VehicleMission) -> list[tuple[float, float, float, int]]:
    """(lat, lon, height above home in m, seq) of every positional mission item in order, home first.

    Items in an absolute frame are given relative to home's altitude; RTL returns to home.
    """
    home = vm.home
    out = [(home.x / 1e7, home.y / 1e7, 0.0, 0)]
    for seq, it in enumerate(vm.mission[1:], start=1):
        if it.command == CMD_NAV_RETURN_TO_LAUNCH:
            out.append((home.x / 1e7, home.y / 1e7, 0.0, seq))
        elif it.frame in GLOBAL_FRAMES and (it.x or it.y):
            rel = it.z - home.z if it.frame in (FRAME_GLOBAL, FRAME_GLOBAL_INT) else it.z
            out.append((it.x / 1e7, it.y / 1e7, float(rel), seq))
    return out
