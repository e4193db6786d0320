"""The simulated copter corners like ArduCopter (issue 10 part 1).

Flies the recorded grid mission (tests/data/grid-flight-mission-v1.waypoints)
on a simulated vehicle over UDP: navigation parameters set with PARAM_SET
(echoed by PARAM_VALUE), mission uploaded, armed, MISSION_START, flown at the
fastest speedup the machine allows. The search duration and the lateness per
turn must be within 20 % of ArduCopter SITL's (tests/data/grid_flight_reference.json,
extracted from the tlogs by tools/extract_grid_flight.py).
"""

from __future__ import annotations

import json
import time

import pytest

from missionplan.export.formats.wpl import read_wpl
from sitl.vehicle import SimFleet, VehicleConfig

from helpers.sim_client import SimClient
from helpers.paths import DATA

TOLERANCE = 0.20


def reference() -> dict:
    ref = json.loads((DATA / "grid_flight_reference.json").read_text())
    for f in ref["flights"].values():
        f["legs"] = [dict(zip(f["leg_columns"], row)) for row in f["legs"]]
    return ref


def waypoint_times(reached_log, seqs) -> dict[int, float]:
    """Waypoint k's time: its MISSION_ITEM_REACHED, or the DO item's right after it (single slot)."""
    first: dict[int, float] = {}
    for t, s in reached_log:
        first.setdefault(s, t)
    return {k: first.get(k, first.get(k + 1)) for k in seqs}


@pytest.mark.timeout(90)
@pytest.mark.parametrize("setting", ["default", "tuned"])
def test_grid_mission_duration_and_lateness_per_turn(setting):
    ref = reference()
    flight = ref["flights"][setting]
    items = read_wpl(DATA / ref["mission"])
    home = (items[0].lat, items[0].lon, items[0].z)
    cfg = VehicleConfig(home=home, telemetry_max_wall_hz=5.0)
    with SimFleet([cfg], base_port=0, speedup=5000) as fleet:  # as fast as the physics steps go
        v = fleet.vehicles[0]
        c = SimClient(v.port)
        try:
            c.hello()
            for name, value in flight["params"].items():
                c.mav.param_set_send(1, 1, name.encode(), value, 9)
                echo = c.wait("PARAM_VALUE", lambda m, n=name: m.param_id == n)
                assert echo is not None and echo.param_value == pytest.approx(value)
            assert c.upload(items) == 0
            assert c.arm() == 0
            assert c.command(300) == 0
            last = flight["last_seq"]
            end = time.monotonic() + 60
            while time.monotonic() < end and not any(s >= last for _, s in v.reached_log):
                time.sleep(0.05)
        finally:
            c.close()
        seqs = [flight["first_seq"], flight["last_seq"]]
        times = waypoint_times(v.reached_log, seqs)
        assert None not in times.values(), "mission not finished"
        duration = times[flight["last_seq"]] - times[flight["first_seq"]]
        lateness = (duration - flight["planned_s"]) / flight["turns"]
        print(f"{setting}: search {duration:.1f} s (ArduPilot {flight['duration_s']}), lateness per turn "
              f"{lateness:.3f} s (ArduPilot {flight['lateness_per_turn_s']})")
        assert duration == pytest.approx(flight["duration_s"], rel=TOLERANCE)
        assert lateness == pytest.approx(flight["lateness_per_turn_s"], rel=TOLERANCE)
        assert fleet.loop_errors == 0
