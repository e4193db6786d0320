"""``missionplan upload`` / ``download`` on an exported mission set against simulated vehicles (issue 6 part 7),
and uploader-side signing against a signing vehicle (issue 8 part 4)."""

from __future__ import annotations

import json
import os
import time

import pytest

from missionplan.cli.main import main
from sitl.mavlink.link import Link, LinkError
from missionplan.export.missionset import load_mission_set
from sitl.mavlink.signing import write_signing_key
from sitl.gcs.transfer import MissionClient
from sitl.gcs.verify import compare_items
from sitl.vehicle import SimFleet, VehicleConfig

from helpers.flight_helpers import write_small_mission_set
from helpers.sim_missions import mission

pytestmark = pytest.mark.timeout(60)


def test_upload_and_download_cli(tmp_path, capsys):
    mdir = write_small_mission_set(tmp_path, steps=20, n_vehicles=2)
    missions = load_mission_set(mdir).vehicles
    cfgs = [VehicleConfig(sysid=vm.vehicle_id, home=(vm.home.lat, vm.home.lon, vm.home.z)) for vm in missions]
    with SimFleet(cfgs, base_port=0) as fleet:
        time.sleep(0.15)
        args = ["upload", str(mdir), "--verify", "--retries", "1"]
        for v in fleet.vehicles:
            args += ["--connect", f"{v.sysid}=udpout:127.0.0.1:{v.port}"]
        assert main(args) == 0
        out = capsys.readouterr()
        assert out.out.count("ok:") == 2 and "verified" in out.out
        for vm, veh in zip(missions, fleet.vehicles):
            assert compare_items(vm.mission, veh.mission) == []
            assert compare_items(vm.fence, veh.fence, 1) == []
        v1 = fleet.vehicles[0]
        assert main(["download", "--connect", f"1=udpout:127.0.0.1:{v1.port}", "--type", "all",
                     "--out", str(tmp_path / "dl")]) == 0
        doc = json.loads((tmp_path / "dl" / "vehicle-1.json").read_text())
        assert len(doc["mission"]) == len(missions[0].mission) and len(doc["fence"]) == len(missions[0].fence)
        assert main(["clear", "--connect", f"1=udpout:127.0.0.1:{v1.port}", "--type", "all"]) == 0
        assert len(v1.mission) <= 1 and v1.fence == () and v1.rally == ()
        assert len(fleet.vehicles[1].mission) == len(missions[1].mission)
        # a vehicle that is not there fails alone, named, exit 1
        args = ["upload", str(mdir), "--wait", "2.5", "--retries", "0",
                "--connect", f"1=udpout:127.0.0.1:{v1.port}", "--connect", "2=udpout:127.0.0.1:9"]
        assert main(args) == 1
        out = capsys.readouterr()
        assert "vehicle 1: ok" in out.out and "vehicle 2: FAILED" in out.out and "no HEARTBEAT" in out.out


def test_upload_names_skipped_vehicles_only_when_it_uploads_others(tmp_path, capsys):
    """Vehicles without --connect are skipped with a note while others upload; with none connected the
    command refuses (exit 2) naming them all, and does not also claim to be skipping them."""
    mdir = write_small_mission_set(tmp_path, steps=10, n_vehicles=2)
    assert main(["upload", str(mdir), "--connect", "9=udpout:127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert "no connection for vehicle(s) 1, 2" in err
    assert "not uploading" not in err
    vm = load_mission_set(mdir).vehicles[0]
    with SimFleet([VehicleConfig(sysid=vm.vehicle_id, home=(vm.home.lat, vm.home.lon, vm.home.z))],
                  base_port=0) as fleet:
        time.sleep(0.15)
        assert main(["upload", str(mdir), "--connect", f"1=udpout:127.0.0.1:{fleet.vehicles[0].port}"]) == 0
    err = capsys.readouterr().err
    assert "not uploading vehicle(s) 2: no --connect given" in err


def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    mdir = write_small_mission_set(tmp_path, steps=10, n_vehicles=1)
    assert main(["upload", str(mdir), "--connect", "x=udpout:1.2.3.4:5"]) == 2
    assert main(["upload", str(mdir), "--connect", "1=serial:/dev/tty"]) == 2
    assert main(["upload", str(tmp_path / "nope"), "--connect", "1=udpout:127.0.0.1:5"]) == 2
    key = tmp_path / "key"
    write_signing_key(key)
    os.chmod(key, 0o644)
    assert main(["upload", str(mdir), "--connect", "1=udpout:127.0.0.1:5", "--signing-key", str(key)]) == 2
    err = capsys.readouterr().err
    assert "--connect" in err and "group/others" in err and "Traceback" not in err


def test_signed_upload_to_a_signing_vehicle(tmp_path, capsys):
    key = write_signing_key(tmp_path / "key")
    cfg = VehicleConfig(signing_key=key)
    with SimFleet(1, base_port=0, config=cfg) as fleet:
        time.sleep(0.15)
        veh = fleet.vehicles[0]
        url = f"udpout:127.0.0.1:{veh.port}"
        with Link(url, signing_key=key) as link:
            client = MissionClient(link.wait_vehicle(timeout=5))
            items = mission(150)
            assert client.upload(items, verify=True).verified == "download"
            assert compare_items(items, veh.mission) == []
        # unsigned and wrongly signed ground stations are not heard (no reply, no heartbeat)
        for other in (None, b"\x07" * 32):
            with Link(url, signing_key=other) as link:
                with pytest.raises(LinkError):
                    link.wait_vehicle(timeout=1.0)
        mdir = write_small_mission_set(tmp_path, steps=10, n_vehicles=1)
        assert main(["upload", str(mdir), "--verify", "--connect", f"1={url}", "--signing-key",
                     str(tmp_path / "key")]) == 0
        assert compare_items(load_mission_set(mdir).vehicles[0].mission, veh.mission) == []


def test_command_client_flies_the_simulated_vehicle(tmp_path):
    """sitl.gcs.command_client against the simulated autopilot: the calls the flight monitor makes, with their ACKs."""
    from sitl.gcs.command_client import CommandClient, CommandFailed

    with SimFleet(1, base_port=0, speedup=20) as fleet:
        time.sleep(0.15)
        veh = fleet.vehicles[0]
        with Link(f"udpout:127.0.0.1:{veh.port}", tlog=tmp_path / "f.tlog") as link:
            v = link.wait_vehicle(timeout=5)
            MissionClient(v).upload(mission(20))
            cmd = CommandClient(v)
            assert cmd.param_set("WPNAV_SPEED", 1200) == 1200 and cmd.param_get("WPNAV_SPEED") == 1200
            cmd.set_mode("GUIDED")
            cmd.arm(until_s=5)
            cmd.mission_start()
            cmd.change_speed(8.0)
            seen = v.wait_for("MISSION_CURRENT", timeout=3)
            assert seen is not None
            assert veh.armed and veh.mode == "AUTO"
            with pytest.raises(CommandFailed) as ei:
                cmd.command_long(31999)  # unknown command: UNSUPPORTED (or DENIED), named
            assert "MAV_CMD 31999" in str(ei.value)
        assert (tmp_path / "f.tlog").stat().st_size > 1000
