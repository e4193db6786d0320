"""Against a second, independent vehicle-side implementation: MAVSDK's mission_raw_server (issue 6, Show).

MAVSDK 4 (C++ library through ctypes) acts as the autopilot on a UDP port;
missionplan uploads to it directly and through the lossy relay, and the
mission MAVSDK hands to its incoming-mission callback must be ours, item for
item and field for field.
"""

from __future__ import annotations

import math
import socket
import threading
import time

import pytest

from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, MissionItem
from sitl.mavlink.link import Link
from sitl.launch.relay import Impairment, UdpRelay
from sitl.gcs.transfer import MissionClient

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.mission_raw_server import MissionRawServer  # noqa: E402

pytestmark = pytest.mark.timeout(60)


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class MavsdkVehicle:
    """MAVSDK as an autopilot (component type AUTOPILOT) with the mission_raw_server plugin."""

    def __init__(self):
        self.port = free_udp_port()
        self.sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
        self.sdk.add_any_connection(f"udpin://127.0.0.1:{self.port}")
        self.server = MissionRawServer(self.sdk.server_component(0))
        self.missions = []
        self.cv = threading.Condition()
        self.server.subscribe_incoming_mission(self._on_mission)

    def _on_mission(self, result, plan, _ud):
        with self.cv:
            self.missions.append((result, [self._tuple(i) for i in plan.mission_items]))
            self.cv.notify_all()

    @staticmethod
    def _tuple(i):
        return (i.seq, i.frame, i.command, i.autocontinue, i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z,
                i.mission_type)

    def wait_mission(self, count: int, timeout: float = 10.0):
        with self.cv:
            self.cv.wait_for(lambda: len(self.missions) >= count, timeout)
            return self.missions[count - 1] if len(self.missions) >= count else None

    def close(self):
        self.sdk.destroy()


@pytest.fixture
def mavsdk_vehicle():
    v = MavsdkVehicle()
    yield v
    v.close()


def mission(n, seed=0):
    items = [MissionItem(CMD_NAV_WAYPOINT, 0, x=473977420, y=85455940, z=488.0),
             MissionItem(CMD_NAV_TAKEOFF, 6, 15.0, x=473977420, y=85455940, z=25.0)]
    for i in range(2, n):
        if i % 9 == 0:
            items.append(MissionItem(CMD_DO_CHANGE_SPEED, 2, 1, 7.25, -1, 0))
        else:
            items.append(MissionItem(CMD_NAV_WAYPOINT, 6, 0.5, 2.0, 0.0, math.nan if i % 4 == 0 else 90.0,
                                     473977420 + 113 * i + seed, 85455940 - 71 * i, 25.0 + 0.37 * (i % 11)))
    return tuple(items[:n])


def expected(items):
    return [(s, it.frame, it.command, it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
             it.mission_type) for s, it in enumerate(items)]


def same(got, want):
    """Field for field; floats as float32 (the wire); NaN equal to NaN."""
    import numpy as np

    if len(got) != len(want):
        return False
    for g, w in zip(got, want):
        for a, b in zip(g, w):
            if isinstance(b, float):
                a32, b32 = np.float32(a), np.float32(b)
                if not ((math.isnan(a32) and math.isnan(b32)) or a32 == b32):
                    return False
            elif a != b:
                return False
    return True


def test_mavsdk_autopilot_receives_our_missions_intact(mavsdk_vehicle):
    mv = mavsdk_vehicle
    with Link(f"udpout:127.0.0.1:{mv.port}") as link:
        v = link.wait_vehicle(timeout=10)
        client = MissionClient(v, retries=0)
        for k, n in enumerate((5, 120, 400)):
            items = mission(n, seed=k)
            rep = client.upload(items, verify=False)
            assert rep.attempts == 1 and rep.unasked_sends <= n // 20  # a clean link: (nearly) the plain exchange
            result, got = mv.wait_mission(k + 1)
            assert int(result) == 1  # MissionRawServerResult.SUCCESS
            assert same(got, expected(items))


def test_mavsdk_autopilot_through_lossy_relay(mavsdk_vehicle):
    mv = mavsdk_vehicle
    imp = Impairment(loss=0.2)
    with UdpRelay(("127.0.0.1", 0), ("127.0.0.1", mv.port), up=imp, down=imp, seed=3) as relay:
        with Link(f"udpout:127.0.0.1:{relay.listen_address[1]}") as link:
            v = link.wait_vehicle(timeout=10)
            client = MissionClient(v, retries=3)
            items = mission(150, seed=7)
            client.upload(items, verify=False)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                ok = [m for r, m in mv.missions if int(r) == 1 and same(m, expected(items))]
                if ok:
                    break
                time.sleep(0.05)
            assert ok, [int(r) for r, _ in mv.missions]
