"""Mission items, a port finder and a started vehicle, shared by the simulated-autopilot, transfer and link tests."""

from __future__ import annotations

import socket
import time

from sitl.mavlink.protocol import (CMD_DO_CHANGE_SPEED, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT,
                                   FRAME_GLOBAL_RELATIVE_ALT_INT, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY, MissionItem,
                                   deg_to_int)
from sitl.vehicle.kinematics import fwd

from helpers.sim_client import SimClient

HOME = (-35.363261, 149.165230, 584.0)


def free_base_port(n: int) -> int:
    """A base port whose next ``n`` UDP ports are free on 127.0.0.1 right now."""
    for _ in range(50):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        base = s.getsockname()[1]
        s.close()
        if base + n >= 65535:
            continue
        socks = []
        try:
            for k in range(1, n + 1):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free port range")


LAT0, LON0 = -353632610, 1491652300


def mission(n: int, seed: int = 0) -> tuple[MissionItem, ...]:
    """n items on the wire: home, take-off, waypoints with a speed change every 10."""
    items = [MissionItem(CMD_NAV_WAYPOINT, 0, x=LAT0, y=LON0, z=584.0),
             MissionItem(CMD_NAV_TAKEOFF, 6, x=LAT0, y=LON0, z=30.0)]
    for i in range(2, n - 1):
        if i % 10 == 0:
            items.append(MissionItem(CMD_DO_CHANGE_SPEED, 2, 1, 8.0 + (i % 7) * 0.5, -1, 0))
        else:
            items.append(MissionItem(CMD_NAV_WAYPOINT, 6, 0, 0, 0, 0, LAT0 + 97 * i + seed, LON0 + 61 * i, 30.0 + (i % 5) * 0.123))
    items.append(MissionItem(CMD_NAV_RETURN_TO_LAUNCH, 2))
    return tuple(items[:n])


def fence_items():
    return tuple(MissionItem(5001, 0, 4, x=LAT0 + dx, y=LON0 + dy, mission_type=MISSION_TYPE_FENCE)
                 for dx, dy in ((-5000, -5000), (-5000, 5000), (5000, 5000), (5000, -5000)))


def rally_items():
    return (MissionItem(5100, 6, x=LAT0 + 100, y=LON0 + 100, z=40.0, mission_type=MISSION_TYPE_RALLY),)


ALT = 30.0


def home_item():
    return MissionItem(CMD_NAV_WAYPOINT, 0, x=deg_to_int(HOME[0]), y=deg_to_int(HOME[1]), z=HOME[2])


def path_items(legs, alt=ALT, start=HOME):
    """Waypoints along (azimuth deg, length m) legs from ``start``."""
    out, lat, lon = [], start[0], start[1]
    for az, length in legs:
        lat, lon = fwd(lat, lon, az, length)
        out.append(MissionItem(CMD_NAV_WAYPOINT, 3, x=deg_to_int(lat), y=deg_to_int(lon), z=alt))
    return out


def started(fleet, cfg=None, speedup=50.0):
    """A running fleet of one vehicle with a connected client."""
    v = fleet.vehicles[0]
    c = SimClient(v.port)
    c.hello()
    while v.t < v.config.ekf_ready_s + 0.05:
        time.sleep(0.01)
    return v, c


def wait_until(pred, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def square_mission(n_wp: int = 3, leg_m: float = 100.0, alt: float = 30.0) -> list[MissionItem]:
    items = [MissionItem(CMD_NAV_WAYPOINT, 0, x=deg_to_int(HOME[0]), y=deg_to_int(HOME[1]), z=HOME[2]),
             MissionItem(CMD_NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT_INT, z=alt)]
    lat, lon = HOME[0], HOME[1]
    for i in range(n_wp):
        lat, lon = fwd(lat, lon, 90.0 * i, leg_m)
        items.append(MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, x=deg_to_int(lat),
                                 y=deg_to_int(lon), z=alt))
    return items
