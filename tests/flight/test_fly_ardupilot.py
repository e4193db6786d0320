"""``fly`` through the ArduPilot SITL bridge (TCP, one process per vehicle, EKF warm-up before arming).

Against the bridge's stand-in ``tests/helpers/fake_arducopter.py`` always; against ArduCopter SITL when
ARDUPILOT_SITL names an ``arducopter`` binary (issue 6 / issue 10 Show).
"""

from __future__ import annotations

import os
import random

import pytest

from helpers.flight_helpers import small_case
from missionplan.export.build import MissionOptions
from sitl.launch import ardupilot_sitl as ap
from sitl.launch import locate
from missionplan.flight.fly import FlyOptions, fly_missions
from helpers.paths import FAKE_ARDUCOPTER

FAKE = FAKE_ARDUCOPTER


@pytest.mark.timeout(120)
def test_fly_through_the_bridge_on_the_stand_in_sitl(tmp_path):
    scen, plan, ms = small_case(steps=30, altitude_m=30.0, sync_margin_s=10.0)
    (tmp_path / "copter.parm").write_text("FRAME_CLASS 1\n")
    first = locate.find_free_instances(2, start=random.randint(100, 4000))
    with ap.ArduPilotSITL.from_missions(list(ms.values()), binary=FAKE, defaults=tmp_path / "copter.parm",
                                        speedup=25, workdir=tmp_path / "sitl", first_instance=first,
                                        env={"FAKE_SITL_HEARTBEAT_S": "0.2", "FAKE_SITL_STORAGE_S": "5",
                                             "FAKE_SITL_EKF_S": "20"}) as sitl:
        sitl.wait_ready(timeout=60)
        r = fly_missions(plan, scen, ms, sitl.connections,
                         FlyOptions(timekeeping="speed", live_view=False,
                                    mission_options=MissionOptions(sync_margin_s=10.0)))
    assert r.verified and r.completed
    assert r.arrival_spread_s <= 2.0
    assert r.payoff_ratio_path > 0.99


@pytest.mark.ardupilot
@pytest.mark.skipif(not os.environ.get(locate.BINARY_ENV), reason=f"{locate.BINARY_ENV} not set (no SITL)")
@pytest.mark.timeout(900)
@pytest.mark.parametrize("mode", ["speed", "guided"])
def test_fly_small_plan_on_arducopter_sitl(mode, tmp_path):
    scen, plan, ms = small_case(steps=30, altitude_m=30.0, sync_margin_s=10.0)
    with ap.ArduPilotSITL.from_missions(list(ms.values()), speedup=10, workdir=tmp_path / "sitl") as sitl:
        sitl.wait_ready()
        r = fly_missions(plan, scen, ms, sitl.connections,
                         FlyOptions(timekeeping=mode, live_view=False, mission_options=MissionOptions(),
                                    report=tmp_path / "report.json", tlog=tmp_path / "flight.tlog"))
    assert r.verified and r.completed
    assert r.arrival_spread_s <= 5.0
    assert r.max_lateness_s < 2 * scen.step_s
    assert r.payoff_ratio_path > 0.95
