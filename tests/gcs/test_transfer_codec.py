"""A download from a vehicle that answers with float MISSION_ITEMs (the client decodes with sitl.mavlink.codec).

Some autopilots answer MISSION_REQUEST_INT with the float MISSION_ITEM. Its latitude/longitude are
degrees in every global frame; the client used to scale them only in frames 0, 3 and 10, so an item
in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (6) came back at x = 47 (1e-7 deg) instead of 473977420.
"""

from __future__ import annotations

import socket
import threading

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.gcs.transfer import MissionClient
from sitl.mavlink.link import Link
from sitl.mavlink.protocol import (CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT_INT,
                                   MissionItem)

pytestmark = pytest.mark.timeout(30)
ITEMS = (MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL, x=473977420, y=85455940, z=488.0),
         MissionItem(CMD_NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT_INT, x=473977420, y=85455940, z=30.0),
         MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, x=473987420, y=85465940, z=30.0))


class FloatItemVehicle:
    """A minimal vehicle (system 1) that holds :data:`ITEMS` and answers every item request with MISSION_ITEM."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, 1, 1)
        self.mav.robust_parsing = True
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _send(self, msg, addr):
        self.sock.sendto(msg.pack(self.mav), addr)

    def _run(self):
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            for m in self.mav.parse_buffer(data) or ():
                t = m.get_type()
                src = (m.get_srcSystem(), m.get_srcComponent())
                if t == "HEARTBEAT":
                    self._send(mavlink.MAVLink_heartbeat_message(2, 3, 1, 0, 3, 3), addr)
                elif t == "MISSION_REQUEST_LIST":
                    self._send(mavlink.MAVLink_mission_count_message(*src, len(ITEMS), 0), addr)
                elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.seq < len(ITEMS):
                    it = ITEMS[m.seq]
                    self._send(mavlink.MAVLink_mission_item_message(
                        *src, m.seq, it.frame, it.command, 0, 1, 0, 0, 0, 0, it.x / 1e7, it.y / 1e7, it.z, 0), addr)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2)
        self.sock.close()


def test_float_items_in_int_frames_download_at_their_position():
    with FloatItemVehicle() as veh, Link(f"udpout:127.0.0.1:{veh.port}", heartbeat_interval_s=0.1) as link:
        got = MissionClient(link.wait_vehicle(timeout=5)).download()
    assert [(g.command, g.frame) for g in got] == [(it.command, it.frame) for it in ITEMS]
    for g, it in zip(got, ITEMS):  # float32 degrees: about 1e-6 deg
        assert abs(g.x - it.x) < 50 and abs(g.y - it.y) < 150, (g, it)
