"""``missionplan sim`` as users run it: a subprocess, ports base+k, Ctrl-C ends cleanly (issue 5 item 1)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from helpers.sim_client import SimClient
from helpers.sim_missions import free_base_port


@pytest.mark.timeout(60)
def test_sim_command_serves_vehicles_and_stops_on_ctrl_c(tmp_path):
    base = free_base_port(2)
    proc = subprocess.Popen([sys.executable, "-m", "missionplan", "sim", "--vehicles", "2", "--base-port", str(base),
                             "--speedup", "5", "--home=-35.3632610,149.1652300,584", "--seed", "3",
                             "--param", "WPNAV_RADIUS=1000"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        lines = [proc.stdout.readline() for _ in range(3)]
        assert f"udp 127.0.0.1:{base + 1}" in lines[0] and f"udp 127.0.0.1:{base + 2}" in lines[1]
        for k in (1, 2):
            c = SimClient(base + k, target=k)
            try:
                hb = c.hello(timeout=10)
                assert hb.autopilot == 3 and hb.type == 2
                c.mav.param_request_read_send(k, 1, b"WPNAV_RADIUS", -1)
                assert c.wait("PARAM_VALUE", lambda m: m.param_id == "WPNAV_RADIUS").param_value == 1000.0
            finally:
                c.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert "vehicle 2:" in out


def test_sim_command_bad_input_is_one_line(tmp_path):
    from missionplan.cli.main import main

    assert main(["sim", "--home", "91,0,0", "--base-port", "0", "--duration", "0"]) == 2
    assert main(["sim", "--loss", "1.5", "--base-port", "0", "--duration", "0"]) == 2
    assert main(["sim", "--param", "NO_SUCH=1", "--base-port", "0", "--duration", "0"]) == 2
    assert main(["sim", "--param", "WPNAV_RADIUS", "--base-port", "0", "--duration", "0"]) == 2
    assert main(["sim", "--scenario", str(tmp_path / "missing.toml"), "--base-port", "0", "--duration", "0"]) == 2
