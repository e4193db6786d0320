"""``missionplan demo --sim ardupilot`` end to end with tests/helpers/fake_arducopter.py as the SITL binary (issue 7).

The same path real SITL takes (bridge -> readiness -> uploader -> start -> monitor -> report), on the fake,
which runs SITL's protocol timers on its sped-up clock as SITL does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import FAKE_ARDUCOPTER

FAKE = FAKE_ARDUCOPTER

TINY = """
name = "tiny-sitl"
seed = 3
[area]
origin = { lat = -35.363261, lon = 149.165230, alt_amsl_m = 584.0 }
cell_size_m = 40.0
cells = [12, 12]
[target]
map = "tiny-map.npy"
[sensor]
detection_probability = 0.95
fov_radius_m = 40.0
[flight]
altitude_m = 30.0
steps = 25
speed_m_s = 10.0
[[vehicles]]
id = 1
start_m = [60.0, 60.0]
[[vehicles]]
id = 2
start_m = [420.0, 60.0]
"""


def tiny_scenario(d: Path) -> Path:
    """A 12 x 12 grid, 2 vehicles, 25 steps: a short flight."""
    x, y = np.meshgrid(np.arange(12), np.arange(12), indexing="ij")
    np.save(d / "tiny-map.npy", np.exp(-((x - 7.0) ** 2 + (y - 6.0) ** 2) / 8.0))
    (d / "tiny.toml").write_text(TINY)
    return d / "tiny.toml"


@pytest.mark.timeout(180)
def test_demo_on_the_fake_sitl(tmp_path):
    parm = tmp_path / "copter.parm"
    parm.write_text("FRAME_CLASS 1\n")
    out = tmp_path / "demo"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("ARDUPILOT_", "FAKE_SITL_"))}
    proc = subprocess.run(
        [sys.executable, "-m", "missionplan", "demo", str(tiny_scenario(tmp_path)), "-o", str(out),
         "--sim", "ardupilot", "--ardupilot", str(FAKE), "--defaults", str(parm), "--speedup", "50", "--no-live"],
        capture_output=True, text=True, timeout=170, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    summary = json.loads((out / "flight-report.json").read_text())["summary"]
    assert summary["verified"] is True and summary["completed"] is True and summary["vehicles_lost"] == []
    # one working directory per SITL instance, kept under the output folder
    for sysid in (1, 2):
        wd = out / "sitl" / f"sysid{sysid}"
        assert (wd / "eeprom.bin").is_file() and "WPNAV_SPEED" in (wd / "missionplan.parm").read_text()
