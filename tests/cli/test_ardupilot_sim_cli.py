"""``missionplan sim --ardupilot`` against tests/helpers/fake_arducopter.py (issue 7.2)."""

from __future__ import annotations

import argparse
import random
import re
from pathlib import Path

import pytest

from missionplan.core.errors import CommandError
from missionplan.core.errors import InputError
from sitl.launch import ardupilot_sitl as ap
from sitl.launch import locate
from missionplan.cli import sim
from helpers.paths import ROOT, FAKE_ARDUCOPTER

FAKE = FAKE_ARDUCOPTER
FAST = {"FAKE_SITL_HEARTBEAT_S": "0.3", "FAKE_SITL_STORAGE_S": "0.5", "FAKE_SITL_EKF_S": "1.0"}

pytestmark = pytest.mark.timeout(60)


def parser() -> argparse.ArgumentParser:
    """``missionplan sim``'s options, the ArduPilot SITL ones included."""
    p = argparse.ArgumentParser()
    sim.add_arguments(p)
    return p


HOMES = [(1, (-35.363261, 149.165230, 584.0)), (2, (-35.363261, 149.165340, 584.0))]


@pytest.fixture
def parm(tmp_path):
    p = tmp_path / "copter.parm"
    p.write_text("FRAME_CLASS 1\n")
    return p


def test_options_to_launcher(parm, scenario_path):
    args = parser().parse_args(["--ardupilot", str(FAKE), "--defaults", str(parm), "--speedup", "5",
                                "--param", "SIM_WIND_SPD=3", "--out", "127.0.0.1:14550", "--first-instance", "7",
                                "--scenario", str(scenario_path())])
    kw = sim._ardupilot_options(args, HOMES)
    assert kw["first_instance"] == 7 and kw["speedup"] == 5.0 and kw["extra_params"] == {"SIM_WIND_SPD": 3.0}
    assert kw["extra_args"] == ["--serial1", "udpclient:127.0.0.1:14550"]
    assert kw["speed_m_s"] > 0 and [v.sysid for v in kw["vehicles"]] == [1, 2]
    s = ap.ArduPilotSITL(**kw)
    argv = s.command(0, FAKE, (parm,), 7, None)
    assert argv[argv.index("--serial1") + 1] == "udpclient:127.0.0.1:14550"


@pytest.mark.parametrize("argv, field", [
    (["--loss", "0.1"], "--loss"),
    (["--signing-key", "k"], "--signing-key"),
    (["--param", "NOVALUE"], "--param"),
    (["--param", "A=x"], "--param"),
    (["--first-instance", "many"], "--first-instance"),
    (["--first-instance", "99999"], "--first-instance"),
    (["--out", "a:1", "--out", "b:2", "--out", "c:3"], "--out"),
])
def test_bad_options_name_the_field(argv, field):
    args = parser().parse_args(["--ardupilot", str(FAKE)] + argv)
    with pytest.raises(InputError) as err:
        sim._ardupilot_options(args, HOMES)
    assert err.value.field == field


def test_run_sim_failure_is_one_line_command_error(parm, tmp_path, monkeypatch):
    monkeypatch.setenv("FAKE_SITL_EXIT_AFTER_S", "0.3")
    args = parser().parse_args(["--ardupilot", str(FAKE), "--defaults", str(parm), "--duration", "5",
                                "--first-instance", str(locate.find_free_instances(2, start=random.randint(100, 4000)))])
    with pytest.raises(CommandError, match="exited with code 1"):
        sim._run_ardupilot(args, HOMES, out=lambda *a, **k: None)
    args = parser().parse_args(["--ardupilot", str(tmp_path / "nope"), "--defaults", str(parm)])
    with pytest.raises(InputError, match="no such file"):
        sim._run_ardupilot(args, HOMES, out=lambda *a, **k: None)


def test_sigterm_to_run_sim_tears_down(parm, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    root = ROOT
    first = locate.find_free_instances(2, start=random.randint(100, 4000))
    code = (f"import sys; sys.path[:0] = [{str(root)!r}, {str(Path(__file__).parent)!r}, {str(Path(__file__).parents[1])!r}]\n"
            "from test_ardupilot_sim_cli import parser, HOMES\n"
            "from missionplan.cli.sim import _run_ardupilot\n"
            f"args = parser().parse_args(['--ardupilot', {str(FAKE)!r}, '--defaults', {str(parm)!r}, "
            f"'--first-instance', '{first}'])\n"
            "sys.exit(_run_ardupilot(args, HOMES))\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **FAST})
    pids, lines = [], []
    for line in proc.stdout:
        lines.append(line)
        pids += [int(p) for p in re.findall(r"pid (\d+)", line)]
        if "Ctrl-C to stop" in line:
            break
    text = "".join(lines)
    assert len(pids) == 2, text
    assert f"connect with tcp:127.0.0.1:{5760 + 10 * first}" in text
    assert f"connect with tcp:127.0.0.1:{5770 + 10 * first}" in text
    assert re.search(r"ready after [0-9.]+ s", text)
    proc.send_signal(signal.SIGTERM)
    rest, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "all SITL instances stopped" in rest and "stopping" in err
    time.sleep(0.1)
    assert not any(Path(f"/proc/{p}").exists() for p in pids)


def test_cli_exit_codes(parm, tmp_path, monkeypatch, capsys):
    from missionplan.cli.main import main

    monkeypatch.delenv(locate.BINARY_ENV, raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert main(["sim", "--ardupilot", "--defaults", str(parm)]) == 2  # nothing to run: bad input
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ARDUPILOT_SITL" in err[0] and "arducopter" in err[0]
    assert main(["sim", "--ardupilot", str(FAKE), "--defaults", str(tmp_path / "no.parm")]) == 2
    assert "no.parm" in capsys.readouterr().err
    assert main(["sim", "--ardupilot", str(FAKE), "--loss", "0.2"]) == 2
    for k, v in FAST.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("FAKE_SITL_EXIT_AFTER_S", "0.3")
    first = locate.find_free_instances(1, start=random.randint(100, 4000))
    assert main(["sim", "--ardupilot", str(FAKE), "--defaults", str(parm), "--first-instance", str(first),
                 "--duration", "5"]) == 1
    assert "exited with code 1" in capsys.readouterr().err
