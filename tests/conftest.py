"""Shared fixtures: paths to the example scenarios copied into missions/."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the same hypothesis examples every time (a red CI must mean a regression, not a new draw);
# locally every run explores new ones.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

# Tests that fly simulated autopilots or move datagrams on real sockets at a speedup: their outcome
# depends on the machine's scheduling (at 100x, a 50 ms stall is 5 s of flight). On a loaded CI machine
# each gets up to two reruns (reported as R in the summary); a real regression fails all three runs.
# Locally they run once, so flakiness shows.
REALTIME_MODULES = {
    "test_ardupilot_cmdline", "test_ardupilot_demo", "test_ardupilot_flight", "test_ardupilot_launch",
    "test_ardupilot_sim_cli", "test_demo", "test_import_demo", "test_faults_campaign", "test_fly_ardupilot",
    "test_fly_paper", "test_fly_replan", "test_fly_small", "test_gcs_mavproxy", "test_link_basic", "test_mission_mavsdk",
    "test_readme",
    "test_relay_basic", "test_sim_cli", "test_sim_clients", "test_sim_commands",
    "test_sim_copter_calibration", "test_sim_flight", "test_sim_protocol", "test_sim_signing_fuzz",
    "test_sim_smoke", "test_transfer_cli", "test_transfer_load", "test_transfer_mavsdk", "test_transfer_sim",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module is not None and item.module.__name__.rpartition(".")[2] in REALTIME_MODULES:
            item.add_marker(pytest.mark.realtime)
            if os.environ.get("CI"):
                item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=2))


ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


@pytest.fixture
def scenario_path():
    """Path of an example scenario in missions/ by name (e.g. 'paper-scenario-1')."""

    def get(name: str = "paper-scenario-1") -> Path:
        return MISSIONS / f"{name}.toml"

    return get
