"""A full flight of paper-scenario-1 (3 vehicles, T = 500, 544-643 items each) on the simulated autopilot at 50x."""

from __future__ import annotations

import pytest

from helpers.flight_helpers import fleet_for
from missionplan.export.missionset import load_mission_set
from missionplan.flight.fly import FlyOptions, fly_mission_set
from helpers.paths import ROOT

MISSIONS = ROOT / "missions" / "paper-scenario-1"


@pytest.mark.timeout(180)
def test_paper_scenario_1_flight_arrives_together(tmp_path):
    """Guided time keeping: at 50x the simulator streams positions at only ~0.8 Hz of its own clock
    (40 Hz wall cap), too coarse for the speed loop's corner front-running (tools/bench_timekeeping.py
    measures both modes at 20x); the time-stamped trajectory keeps the clock. At 100x on a loaded
    machine a 50 ms stall is 5 s of flight: the payoff on the clock fell to 0.84-0.89 there (0.96 at 50x)."""
    ms = load_mission_set(MISSIONS)
    # ArduCopter SITL's item limit (650): the largest mission has 643 items on the wire
    with fleet_for(ms.vehicles, speedup=50, item_limit=650) as fleet:
        conns = {v.sysid: f"udpout:127.0.0.1:{v.port}" for v in fleet.vehicles}
        r = fly_mission_set(MISSIONS, conns, FlyOptions(timekeeping="guided", live_view=False,
                                                        report=tmp_path / "report.json"))
        modes = [v.mode for v in fleet.vehicles]
    assert r.verified and r.completed
    assert r.arrival_spread_s < 5.0  # typically about 1 s
    for v in r.vehicles:
        assert abs(v.arrival_lateness_s) < 10.0
    assert r.lateness_p95_s < 15.0  # typically 3-5 s (10.6 seen at 100x on a loaded CI machine); without time keeping the maximum is 250-400 s
    assert r.payoff_ratio_clock > 0.85  # typically 0.95
    assert r.payoff_ratio_path > 0.9
    # the plan keeps >= 0.894 cell between simultaneous moves (missionplan/world/separation.py); at 50-100x the
    # simulator's coarse telemetry lets guided flights come 24-44 m close (issue 10's 0.8-cell target is
    # measured at 20x by tools/bench_timekeeping.py): here only a collision floor
    assert r.min_separation_planned_path_m >= 0.89 * scen_cell(ms)
    assert r.min_separation_flown_m > 0.3 * scen_cell(ms)
    assert all(m in ("AUTO", "LAND") for m in modes), modes  # handed back to the missions at the end
    assert (tmp_path / "report-tracks.png").exists() and (tmp_path / "report-lateness.png").exists()


def scen_cell(ms) -> float:
    return ms.load_scenario().area.cell_size_m
