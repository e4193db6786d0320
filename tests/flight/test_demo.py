"""``missionplan demo`` end to end on the built-in simulated autopilots (issue 7, Show)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from missionplan.core.plan import Plan


@pytest.mark.timeout(240)
def test_demo_end_to_end(tmp_path, scenario_path):
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "missionplan", "demo", str(scenario_path("paper-scenario-1")), "-o", str(out),
         "--steps", "60", "--speedup", "100", "--no-live"],
        capture_output=True, text=True, timeout=230,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "missionplan demo: OK" in proc.stdout
    plan = Plan.load(out / "plan.json")
    assert plan.steps == 60 and len(plan.vehicles) == 3
    for name in ["plan.png", "flight-report.json", "flight-report-tracks.png", "flight.tlog",
                 "missions/missions.json", "missions/vehicle-1.plan", "missions/vehicle-3.waypoints"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    report = json.loads((out / "flight-report.json").read_text())
    summary = report["summary"]
    assert summary["verified"] is True and summary["completed"] is True
    assert summary["vehicles_lost"] == []
    # the flown payoff is recomputed from the cells flown over: positive and not above the planned one by much
    assert 0.5 * summary["planned_payoff"] < summary["flown_payoff_path"] <= summary["planned_payoff"] * 1.05
    # the summary the user sees names the headline figures
    for word in ["planned_payoff", "flown_payoff_clock", "arrival_spread_s", "min_separation_flown_m"]:
        assert word in proc.stdout


def test_demo_bad_scenario_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[area\n")
    proc = subprocess.run([sys.executable, "-m", "missionplan", "demo", str(bad), "-o", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert str(bad) in proc.stderr and "TOML" in proc.stderr
    assert "Traceback" not in proc.stderr
