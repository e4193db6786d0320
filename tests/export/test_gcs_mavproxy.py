"""MAVProxy loads the exported mission, fence and rally files into a vehicle, and they read back equal (issue 18).

MAVProxy (``mavproxy.py``, the ``test`` extra) runs as an outside process:
``--cmd "wp load F; fence load G; rally load H"`` against the simulated
autopilot (always) and against ArduCopter SITL (where ``ARDUPILOT_SITL`` names
the binary); then missionplan's own client downloads the three lists and they
must equal the mission set's items as ArduPilot stores them: no item, frame,
parameter or 1e-7 degree of difference. And what MAVProxy says about the fence
at boot: "fence present" (ArduCopter with default parameters and no fence), never
"fence breach".
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import numpy as np
import pytest

from helpers import mavproxy_run
from helpers.mavproxy_run import MAVProxyRun
from helpers.mission_helpers import walk_plan
from missionplan.core.scenario import load_scenario
from missionplan.export.formats.wpl import ITEM_KINDS
from missionplan.export.missionset import export_mission_set, item_file, load_mission_set, vehicle_files
from sitl.launch import locate
from sitl.mavlink.ardupilot_profile import stored_item
from sitl.mavlink.protocol import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_NAMES, MISSION_TYPE_RALLY
from sitl.vehicle import SimFleet, VehicleConfig

pytestmark = pytest.mark.skipif(not mavproxy_run.available(),
                                reason="MAVProxy not installed (pip install -e '.[test]')")

KINDS = (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY)
ACKS = tuple(f"TYPE_{MISSION_TYPE_NAMES[k].upper()}: ACCEPTED" for k in KINDS)  # MAVProxy: "Got MISSION_ACK: ..."
LOAD_TIMEOUT_S = 60.0


@pytest.fixture(scope="module")
def mission_set(tmp_path_factory):
    from conftest import MISSIONS
    sc = load_scenario(MISSIONS / "paper-scenario-1.toml")
    return load_mission_set(export_mission_set(walk_plan(sc, steps=80, seed=41), sc,
                                               tmp_path_factory.mktemp("gcs") / "set").directory)


def load_commands(directory, vm) -> list[str]:
    """MAVProxy's commands for a vehicle's mission, fence and rally files."""
    return [f"wp load {directory / vehicle_files(vm.vehicle_id)[1]}"] + [
        f"{kind} load {directory / item_file(vm.vehicle_id, kind)}" for kind in ITEM_KINDS]


def differences(vm, mission_type: int, got) -> list[str]:
    """Items the vehicle holds against the set's, as ArduPilot stores them (home: the vehicle's own)."""
    want = vm.items(mission_type)
    if len(got) != len(want):
        return [f"{MISSION_TYPE_NAMES[mission_type]}: {len(got)} items, the set has {len(want)}"]
    out = []
    for seq, (a, b) in enumerate(zip(want, got)):
        if mission_type == MISSION_TYPE_MISSION and seq == 0:
            continue
        s = stored_item(replace(a, mission_type=mission_type), vm.vehicle_type)
        key_s = (s.command, s.frame, *map(np.float32, s.params), s.x, s.y, round(s.z, 2))
        key_b = (b.command, b.frame, *map(np.float32, b.params), b.x, b.y, round(b.z, 2))
        if mission_type == MISSION_TYPE_MISSION:
            key_s, key_b = key_s + (s.autocontinue,), key_b + (b.autocontinue,)
        if key_s != key_b:
            out.append(f"{MISSION_TYPE_NAMES[mission_type]} {seq}: {b} != {s}")
    return out


def download_all(url: str, sysid: int) -> dict:
    from sitl.gcs.transfer import MissionClient
    from sitl.mavlink.link import Link
    with Link(url) as link:
        client = MissionClient(link.wait_vehicle(sysid, timeout=20))
        return {k: client.download(k) for k in KINDS}


def mavproxy_load(master: str, directory, vm, workdir) -> MAVProxyRun:
    """MAVProxy loads a vehicle's three files; returns the finished run (its output in ``lines``)."""
    with MAVProxyRun(master, load_commands(directory, vm), workdir, target_system=vm.vehicle_id) as run:
        ok = run.wait_for(*ACKS, timeout=LOAD_TIMEOUT_S)
    assert ok, f"MAVProxy did not finish the uploads:\n{run.output()[-3000:]}"
    for kind, what in zip(KINDS, ("waypoints", "fence items", "rally items")):
        assert run.seen(f"Loaded {len(vm.items(kind))} {what} from "), run.output()
    return run


@pytest.mark.timeout(180)
def test_mavproxy_loads_every_vehicle_into_the_simulator_zero_differences(mission_set, tmp_path):
    with SimFleet(len(mission_set.vehicles), base_port=0, speedup=5, seed=3) as fleet:
        for vm, veh in zip(mission_set.vehicles, fleet.vehicles):
            url = f"udpout:127.0.0.1:{veh.port}"
            run = mavproxy_load(url, mission_set.directory, vm, tmp_path / f"mavproxy-{vm.vehicle_id}")
            assert not run.seen("fence breach"), run.output()
            held = download_all(url, vm.vehicle_id)
            assert [d for k in KINDS for d in differences(vm, k, held[k])] == []
            assert veh.fence_error is None and veh.fence_zones


def test_the_example_missions_load_too(tmp_path):
    """One vehicle of a set in missions/ (551 items) through MAVProxy into the simulator."""
    from conftest import MISSIONS
    ms = load_mission_set(MISSIONS / "paper-scenario-1")
    vm = ms.vehicles[0]
    with SimFleet(1, base_port=0, speedup=5, seed=4) as fleet:
        url = f"udpout:127.0.0.1:{fleet.vehicles[0].port}"
        mavproxy_load(url, ms.directory, vm, tmp_path / "mavproxy")
        held = download_all(url, 1)
    assert [d for k in KINDS for d in differences(vm, k, held[k])] == []


def fence_messages(run: MAVProxyRun) -> list[str]:
    return [line.strip() for line in run.lines if line.strip().startswith("fence ")]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("fence_enable, expected", [(0.0, ["fence present"]),
                                                    (1.0, ["fence present", "fence enabled"])])
def test_mavproxy_hears_fence_present_at_boot_not_breach(fence_enable, expected, tmp_path):
    """With no fence loaded: ArduCopter (FENCE_ENABLE 0 by default) makes MAVProxy say "fence present"."""
    cfg = VehicleConfig(params=(("FENCE_ENABLE", fence_enable),))
    with SimFleet(1, base_port=0, speedup=5, seed=2, config=cfg) as fleet:
        with MAVProxyRun(f"udpout:127.0.0.1:{fleet.vehicles[0].port}", (), tmp_path) as run:
            assert run.wait_for(*expected, timeout=30), run.output()
            time.sleep(2.0)  # ten more SYS_STATUS at 5x: no change of mind
    assert fence_messages(run) == expected


# ------------------------------------------------------------ ArduCopter SITL

needs_sitl = [pytest.mark.ardupilot,
              pytest.mark.skipif(not os.environ.get(locate.BINARY_ENV), reason=f"{locate.BINARY_ENV} not set")]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("source", [pytest.param("fresh", marks=needs_sitl),
                                    pytest.param("missions", marks=needs_sitl)])
def test_mavproxy_loads_into_arducopter_sitl_zero_differences(source, mission_set, tmp_path):
    """A fresh export and the 551-item mission of missions/paper-scenario-1 (ArduCopter SITL stores 650)."""
    from conftest import MISSIONS
    from sitl.launch.ardupilot_sitl import ArduPilotSITL
    ms = mission_set if source == "fresh" else load_mission_set(MISSIONS / "paper-scenario-1")
    vm = ms.vehicles[0]
    home = (vm.home.x / 1e7, vm.home.y / 1e7, vm.home.z)
    with ArduPilotSITL(vehicles=[(vm.vehicle_id, *home, 0.0)], workdir=tmp_path / "sitl", speedup=5,
                       first_instance="auto") as sitl:
        sitl.wait_ready(timeout=180)
        url = sitl.connections[vm.vehicle_id]
        run = mavproxy_load(url, ms.directory, vm, tmp_path / "mavproxy")
        held = download_all(url, vm.vehicle_id)
    assert [d for k in KINDS for d in differences(vm, k, held[k])] == []
    # ArduCopter with the default parameters and no fence before the upload: "fence present" only
    assert fence_messages(run)[:1] == ["fence present"] and "fence breach" not in fence_messages(run)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("_", [pytest.param(0, marks=needs_sitl, id="ardupilot")])
def test_what_qgc_master_loads_from_the_waypoints_flies_the_second_take_off_at_once(_, mission_set, tmp_path):
    """QGC master loads the take-off copy too (two take-offs); ArduCopter completes the second at once."""
    from helpers import gcs_loaders as gl
    from missionplan.export.formats import wpl_text
    from sitl.gcs.command_client import CommandClient
    from sitl.gcs.transfer import MissionClient
    from sitl.launch.ardupilot_sitl import ArduPilotSITL
    from sitl.mavlink.link import Link
    vm = mission_set.vehicles[0]
    items = gl.qgc_waypoints(wpl_text(vm), "master").mission[:8]  # home, take-off twice, speed, the first legs
    assert [it.command for it in items[1:3]] == [22, 22]
    home = (vm.home.x / 1e7, vm.home.y / 1e7, vm.home.z)
    texts: list[tuple[float, str]] = []
    with ArduPilotSITL(vehicles=[(1, *home, 0.0)], workdir=tmp_path / "sitl", speedup=5, first_instance="auto") as s:
        s.wait_ready(timeout=180)
        with Link(s.connections[1]) as link:
            v = link.wait_vehicle(1, timeout=20)
            MissionClient(v).upload(items, verify=True)
            v.subscribe(lambda m: texts.append((time.monotonic(), m.text)), "STATUSTEXT")
            cmd = CommandClient(v)
            cmd.set_mode("GUIDED")
            cmd.arm(until_s=60)
            cmd.mission_start()
            end = time.monotonic() + 120
            while time.monotonic() < end and not any(t.startswith("Mission: 5") for _, t in texts):
                time.sleep(0.1)
    started = {t.split()[1]: at for at, t in texts if t.startswith("Mission: ")}
    assert {"2", "3", "4", "5"} <= set(started), texts
    assert started["3"] - started["2"] < 0.5  # wall s at 5x: the second take-off is done in the same pass
