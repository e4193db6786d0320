"""Launch, upload, verify, fly through the ArduPilot SITL bridge (issue 7.2, Show bullet 2).

Runs against tests/helpers/fake_arducopter.py always, and against real ArduPilot SITL
when ``ARDUPILOT_SITL`` names an ``arducopter`` binary (``ARDUPILOT_DEFAULTS``
the parameter file, else ArduPilot's shipped copter.parm next to a
``build/sitl/bin`` binary); the real case is skipped otherwise. The project's
own uploader (sitl.gcs.transfer) and command client (sitl.gcs.command_client) do the work.
"""

from __future__ import annotations

import os
import random
import threading

import pytest

from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, FRAME_GLOBAL, MissionItem, deg_to_int
from sitl.launch import locate
from sitl.launch.ardupilot_sitl import ArduPilotSITL
from helpers.paths import FAKE_ARDUCOPTER

FAKE = FAKE_ARDUCOPTER
HOME = (-35.363261, 149.165230, 584.0)
M_PER_DEG = 111_320.0


def mission(home, north_m=60.0, east_m=60.0, alt=20.0) -> tuple[MissionItem, ...]:
    """home, take-off, a leg north, a speed change, a leg east, RTL."""
    lat, lon, amsl = home
    dlat, dlon = north_m / M_PER_DEG, east_m / (M_PER_DEG * 0.8153)  # cos(35.36 deg)
    return (MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL, x=deg_to_int(lat), y=deg_to_int(lon), z=amsl),
            MissionItem(CMD_NAV_TAKEOFF, z=alt),
            MissionItem(CMD_NAV_WAYPOINT, x=deg_to_int(lat + dlat), y=deg_to_int(lon), z=alt),
            MissionItem(CMD_DO_CHANGE_SPEED, param1=1, param2=6.0, param3=-1),
            MissionItem(CMD_NAV_WAYPOINT, x=deg_to_int(lat + dlat), y=deg_to_int(lon + dlon), z=alt),
            MissionItem(CMD_NAV_RETURN_TO_LAUNCH))


def backends():
    yield pytest.param("fake", id="fake")
    yield pytest.param("real", id="ardupilot", marks=[
        pytest.mark.ardupilot,
        pytest.mark.skipif(not os.environ.get(locate.BINARY_ENV), reason=f"{locate.BINARY_ENV} not set (no ArduPilot SITL)")])


@pytest.mark.timeout(240)
@pytest.mark.parametrize("backend", list(backends()))
def test_launch_upload_verify_fly(backend, tmp_path):
    from sitl.gcs.command_client import CommandClient
    from sitl.mavlink.link import Link
    from sitl.gcs.transfer import MissionClient

    homes = [(1, *HOME, 0.0), (2, HOME[0], HOME[1] + 0.002, HOME[2], 90.0)]
    if backend == "fake":
        kw = dict(binary=FAKE, defaults=tmp_path / "copter.parm", speedup=25,
                  env={"FAKE_SITL_HEARTBEAT_S": "0.2", "FAKE_SITL_STORAGE_S": "5", "FAKE_SITL_EKF_S": "20"})
        (tmp_path / "copter.parm").write_text("FRAME_CLASS 1\n")
        ready_timeout, fly_timeout = 30.0, 30.0
    else:
        kw = dict(binary=None, defaults=None, speedup=10)
        ready_timeout, fly_timeout = 180.0, 150.0
    first = locate.find_free_instances(2, start=random.randint(100, 4000) if backend == "fake" else 0)
    with ArduPilotSITL(vehicles=homes, workdir=tmp_path / "sitl", speed_m_s=8.0, first_instance=first, **kw) as s:
        s.wait_ready(timeout=ready_timeout)
        links = {sid: Link(url).open() for sid, url in s.connections.items()}
        try:
            done: dict[int, threading.Event] = {}
            reached: dict[int, list[int]] = {}
            for sid, link in links.items():
                v = link.wait_vehicle(sid, timeout=10)
                items = mission(homes[sid - 1][1:4])
                # vehicle 2 with upload --pipeline (items ahead of the requests): the same mission, intact
                report = MissionClient(v, pipeline=sid == 2).upload(items, verify=True)  # raises unless it matches
                assert report.n_items == len(items) and report.verified == "download"
                cmd = CommandClient(v)
                assert cmd.param_get("WPNAV_SPEED") == 800.0  # the bridge's missionplan.parm
                reached[sid], done[sid] = [], threading.Event()

                def on_reached(msg, sid=sid):
                    reached[sid].append(msg.seq)
                    if msg.seq >= 4:
                        done[sid].set()

                v.subscribe(on_reached, "MISSION_ITEM_REACHED")
                cmd.set_mode("GUIDED")
                cmd.arm(until_s=60)
                cmd.mission_start()
            for sid in links:
                assert done[sid].wait(fly_timeout), f"vehicle {sid} reached only {reached[sid]}"
                # REACHED is one slot (notes): the waypoint (2) may be reported as the DO item after it (3)
                assert reached[sid][-1] >= 4 and {2, 3} & set(reached[sid])
        finally:
            for link in links.values():
                link.close()


@pytest.mark.ardupilot
@pytest.mark.timeout(600)
@pytest.mark.skipif(not os.environ.get(locate.BINARY_ENV), reason=f"{locate.BINARY_ENV} not set (no ArduPilot SITL)")
def test_demo_on_ardupilot_sitl(tmp_path):
    """``missionplan demo --sim ardupilot`` end to end on real SITL (a short plan; several minutes)."""
    import json
    import subprocess
    import sys

    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "missionplan", "demo", "--sim", "ardupilot", "--steps", "60",
                           "--speedup", "10", "--no-live", "-o", str(out)], capture_output=True, text=True,
                          timeout=580)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "flight-report.json").read_text())
    assert report  # written atomically by the demo; its fields are the demo's tests' business
