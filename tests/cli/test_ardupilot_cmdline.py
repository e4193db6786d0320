"""ArduPilot SITL bridge without processes: command lines, parameters, binary/parameter-file lookup (issue 7.2)."""

from __future__ import annotations

import math
import stat
from pathlib import Path

import pytest

from missionplan.core.errors import InputError
from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, FRAME_GLOBAL, MissionItem, deg_to_int
from missionplan.export.mission import VehicleMission
from sitl.launch import locate, parameters
from sitl.launch.ardupilot_sitl import ArduPilotSITL
from sitl.launch.errors import SITLInputError
from sitl.launch.parameters import SITLHome
from helpers.paths import FAKE_ARDUCOPTER

FAKE = FAKE_ARDUCOPTER


@pytest.fixture
def parm(tmp_path):
    p = tmp_path / "copter.parm"
    p.write_text("FRAME_CLASS 1\n")
    return p


@pytest.fixture
def clean_env(monkeypatch):
    monkeypatch.delenv(locate.BINARY_ENV, raising=False)
    monkeypatch.delenv(locate.DEFAULTS_ENV, raising=False)
    return monkeypatch


def _opt(argv, name):
    """Value following option ``name`` (exactly once in argv)."""
    assert argv.count(name) == 1, (name, argv)
    return argv[argv.index(name) + 1]


def test_command_line_per_instance(parm):
    vehicles = [(3, -35.1, 149.2, 584.0, 270.0), SITLHome(7, -35.2, 149.25, 600.5, -90.0)]
    s = ArduPilotSITL(FAKE, parm, vehicles, speedup=20, first_instance=4)
    extra = Path("/w/sysid7/missionplan.parm")
    argv = s.command(1, FAKE, (parm,), 5, extra)
    assert argv[0] == str(FAKE)
    assert _opt(argv, "-I") == "5"
    assert _opt(argv, "--sysid") == "7"
    assert _opt(argv, "--home") == "-35.2000000,149.2500000,600.50,270.0"  # yaw wrapped into 0..360
    assert _opt(argv, "--model") == "+"
    assert _opt(argv, "--speedup") == "20"
    assert _opt(argv, "--defaults") == f"{parm},{extra}"  # the mission's parameters load after the base file
    assert _opt(argv, "--serial0") == "tcp:0"  # boot without waiting for a client (notes)
    assert "-w" in argv
    argv0 = s.command(0, FAKE, (parm,), 4, None)
    assert _opt(argv0, "-I") == "4" and _opt(argv0, "--sysid") == "3" and _opt(argv0, "--defaults") == str(parm)
    assert _opt(argv0, "--home").startswith("-35.1000000,149.2000000,584.00,270.0")


def test_command_line_plane_udp_and_no_wipe(parm):
    s = ArduPilotSITL(FAKE, parm, [(1, 0.5, 1.5, 10.0, 0.0), (2, 0.6, 1.6, 10.0, 0.0)], vehicle="plane",
                      link="udp", udp_ports=[40001, 40011], wipe=False, extra_args=["--synthetic-clock"])
    argv = s.command(1, FAKE, (parm,), 1, None)
    assert _opt(argv, "--model") == "plane"
    assert _opt(argv, "--serial1") == "udpclient:127.0.0.1:40011"
    assert "-w" not in argv and argv[-1] == "--synthetic-clock"


def test_ports_of_instances():
    assert locate.instance_ports(0) == (5760, 5762, 5763)
    assert locate.instance_ports(2) == (5780, 5782, 5783)


@pytest.mark.parametrize("bad", [
    dict(vehicles=[]),
    dict(vehicles=[(1, 0, 0, 0, 0), (1, 1, 1, 0, 0)]),
    dict(vehicles=[(0, 0, 0, 0, 0)]),
    dict(vehicles=[(1, 0, 0, 0, 0)], speedup=0),
    dict(vehicles=[(1, 0, 0, 0, 0)], vehicle="rover"),
    dict(vehicles=[(1, 0, 0, 0, 0)], link="serial"),
])
def test_bad_arguments(parm, bad):
    with pytest.raises(ValueError):
        ArduPilotSITL(FAKE, parm, **bad)


def test_mission_params_for_planned_speed():
    slow = parameters.mission_params("copter", 5.0)
    assert slow == {"WPNAV_SPEED": 500}  # stock ANGLE_MAX (30 deg) reaches ~10.3 m/s
    fast = parameters.mission_params("copter", 15.0)
    assert fast["WPNAV_SPEED"] == 1500 and 4500 <= fast["ANGLE_MAX"] <= 7000  # notes: 45 deg flew 15 m/s
    angles = [parameters.mission_params("copter", v).get("ANGLE_MAX", 3000) for v in (8, 10, 12, 15, 20, 40)]
    assert angles == sorted(angles) and angles[-1] == 7000
    assert parameters.mission_params("plane", 18.0) == {"AIRSPEED_CRUISE": 18.0}
    assert parameters.mission_params("plane", 30.0)["AIRSPEED_MAX"] > 30.0
    assert parameters.mission_params("copter", None) == {}
    with pytest.raises(ValueError):
        parameters.mission_params("copter", -1.0)
    with pytest.raises(ValueError):
        parameters.mission_params("copter", math.nan)


def test_params_file_text_and_overrides(parm):
    s = ArduPilotSITL(FAKE, parm, [(1, 0, 0, 0, 0)], speed_m_s=12.0, extra_params={"ANGLE_MAX": 3500, "RTL_ALT": 4000})
    params = s.params()
    assert params["WPNAV_SPEED"] == 1200 and params["ANGLE_MAX"] == 3500 and params["RTL_ALT"] == 4000
    text = parameters.format_parm({"WPNAV_SPEED": 1200, "SIM_WIND_SPD": 2.5})
    assert "WPNAV_SPEED 1200\n" in text and "SIM_WIND_SPD 2.5\n" in text
    with pytest.raises(ValueError):
        parameters.format_parm({"BAD NAME": 1})


def test_compass_yaw():
    assert parameters.compass_yaw_deg(90.0) == 0.0  # plan north
    assert parameters.compass_yaw_deg(0.0) == 90.0  # plan east
    assert parameters.compass_yaw_deg(180.0) == 270.0
    assert parameters.compass_yaw_deg(-90.0) == 180.0


# ---------------------------------------------------------------- lookup of binary and parameter file


def _exe(path: Path) -> Path:
    path.write_text("#!/bin/sh\nexit 0\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def test_binary_explicit_env_and_path(tmp_path, clean_env):
    exe = _exe(tmp_path / "arducopter")
    assert locate.resolve_binary(exe) == exe.resolve()
    clean_env.setenv(locate.BINARY_ENV, str(exe))
    assert locate.resolve_binary(None) == exe.resolve()
    clean_env.delenv(locate.BINARY_ENV)
    clean_env.setenv("PATH", str(tmp_path))
    assert locate.resolve_binary(None) == exe.resolve()
    plane = _exe(tmp_path / "arduplane")
    assert locate.resolve_binary(None, "plane") == plane.resolve()


def test_binary_missing_names_what_was_looked_for(tmp_path, clean_env):
    clean_env.setenv("PATH", str(tmp_path))
    with pytest.raises(SITLInputError) as err:
        locate.resolve_binary(None)
    msg = str(err.value)
    assert locate.BINARY_ENV in msg and "'arducopter' on PATH" in msg
    assert isinstance(err.value, InputError)  # the CLI maps it to exit code 2
    with pytest.raises(SITLInputError, match="no such file") as err:
        locate.resolve_binary(tmp_path / "nope" / "arducopter")
    assert str(tmp_path / "nope" / "arducopter") in str(err.value)
    notexe = tmp_path / "arducopter.txt"
    notexe.write_text("")
    with pytest.raises(SITLInputError, match="not executable"):
        locate.resolve_binary(notexe)
    clean_env.setenv(locate.BINARY_ENV, str(tmp_path / "gone"))
    with pytest.raises(SITLInputError, match=r"\$ARDUPILOT_SITL=.*gone \(no such file\)"):
        locate.resolve_binary(None)


def test_defaults_explicit_env_shipped_and_missing(tmp_path, parm, clean_env):
    assert locate.resolve_defaults(parm) == (parm.resolve(),)
    other = tmp_path / "more.parm"
    other.write_text("")
    assert locate.resolve_defaults(f"{parm},{other}") == (parm.resolve(), other.resolve())
    clean_env.setenv(locate.DEFAULTS_ENV, str(parm))
    assert locate.resolve_defaults(None) == (parm.resolve(),)
    clean_env.delenv(locate.DEFAULTS_ENV)
    # ArduPilot's source tree: build/sitl/bin/arducopter and Tools/autotest/default_params/copter.parm
    tree = tmp_path / "ardupilot"
    (tree / "build/sitl/bin").mkdir(parents=True)
    exe = _exe(tree / "build/sitl/bin/arducopter")
    with pytest.raises(SITLInputError, match="default_params/copter.parm"):
        locate.resolve_defaults(None, exe)
    shipped = tree / locate.SHIPPED_DEFAULTS["copter"]
    shipped.parent.mkdir(parents=True)
    shipped.write_text("")
    assert locate.resolve_defaults(None, exe) == (shipped.resolve(),)
    with pytest.raises(SITLInputError) as err:
        locate.resolve_defaults(tmp_path / "missing.parm")
    assert str(err.value).startswith(str(tmp_path / "missing.parm")) and "parameter file not found" in str(err.value)
    with pytest.raises(SITLInputError, match=r"\$ARDUPILOT_DEFAULTS not set"):
        locate.resolve_defaults(None)


def test_start_with_missing_inputs_launches_nothing(tmp_path, parm, clean_env):
    clean_env.setenv("PATH", str(tmp_path))
    s = ArduPilotSITL(None, parm, [(1, 0, 0, 0, 0)], workdir=tmp_path / "run")
    with pytest.raises(SITLInputError):
        s.start()
    s = ArduPilotSITL(FAKE, tmp_path / "absent.parm", [(1, 0, 0, 0, 0)], workdir=tmp_path / "run")
    with pytest.raises(SITLInputError, match="absent.parm"):
        s.start()
    assert not (tmp_path / "run").exists() and s.pids_ == {}


def test_homes_from_missions():
    home = MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL, x=deg_to_int(-35.0), y=deg_to_int(149.0), z=584.0)
    take = MissionItem(CMD_NAV_TAKEOFF, z=100.0)
    wps = [MissionItem(CMD_NAV_WAYPOINT, x=deg_to_int(-35.0), y=deg_to_int(149.0 + 0.001 * k), z=100.0)
           for k in range(3)]
    speed = MissionItem(CMD_DO_CHANGE_SPEED, param1=1, param2=10.0, param3=-1)
    vm = VehicleMission(4, (home, take, wps[0], speed, wps[1], wps[2]), search_seq=(2, 5), cruise_speed_m_s=14.0)
    homes = parameters.homes_from_missions([vm])
    assert homes == [SITLHome(4, -35.0, 149.0, 584.0, pytest.approx(90.0, abs=1e-6))]  # first leg flies east
    s = ArduPilotSITL.from_missions([vm], FAKE, "x.parm")
    assert s.vehicles[0].sysid == 4 and s.params(4)["WPNAV_SPEED"] == 1400
    # the mission builder's recommended parameters win, per vehicle
    vm5 = VehicleMission(5, (home, take, wps[2]), cruise_speed_m_s=14.0,
                         meta={"nav_params": {"WPNAV_SPEED": 1300, "WPNAV_RADIUS": 1000.0}})
    s = ArduPilotSITL.from_missions([vm, vm5], FAKE, "x.parm")
    assert s.params(4)["WPNAV_SPEED"] == 1400 and "WPNAV_RADIUS" not in s.params(4)
    assert s.params(5)["WPNAV_SPEED"] == 1300 and s.params(5)["WPNAV_RADIUS"] == 1000.0
    assert s.params(5)["ANGLE_MAX"] == parameters.mission_params("copter", 14.0)["ANGLE_MAX"]
    assert parameters.homes_from_missions([vm5])[0].yaw_deg == pytest.approx(90.0, abs=1e-6)
    with pytest.raises(ValueError, match="vehicle_params"):
        ArduPilotSITL(FAKE, "x.parm", [(1, 0, 0, 0, 0)], vehicle_params={2: {"A": 1}})
    plane = VehicleMission(6, (home, take), vehicle_type="plane", cruise_speed_m_s=20.0)
    assert ArduPilotSITL.from_missions([plane], FAKE, "x.parm").vehicle == "plane"
    with pytest.raises(ValueError, match="mix"):
        ArduPilotSITL.from_missions([vm, plane], FAKE, "x.parm")
