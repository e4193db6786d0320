"""In-flight replanning on the simulated fleet (issue 8 parts 1-2): a vehicle killed mid-mission, a new obstacle."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from helpers.flight_helpers import fleet_for, small_case
from missionplan.export.build import MissionOptions
from missionplan.flight.remaining import replan_remaining
from missionplan.core.scenario import Building
from missionplan.flight.fly import FlyOptions, fly_missions

OPTS = MissionOptions(sync_margin_s=2.0)


def _conns(fleet):
    return {v.sysid: f"udpout:127.0.0.1:{v.port}" for v in fleet.vehicles}


def test_replan_remaining_uses_the_lost_vehicles_area():
    scen, plan, _ = small_case(n_vehicles=3, steps=50)
    r = replan_remaining(scen, plan, 20, lost={2: 8}, method="rhc")
    assert [v.id for v in r.plan.vehicles] == [1, 3] and r.plan.steps == 30
    for v in r.plan.vehicles:
        old = plan.vehicle(v.id)
        assert np.array_equal(v.cells[0], old.cells[20])  # restarts at its plan cell of step 20
        assert np.array_equal(v.cells[-1], old.cells[-1])  # and still ends at its end point
    assert r.payoff_with > r.payoff_without
    whole = r.spliced(plan)
    assert len(whole.vehicle(1).cells) == 50 and np.array_equal(whole.vehicle(2).cells, plan.vehicle(2).cells)


@pytest.mark.timeout(120)
def test_vehicle_killed_mid_mission_the_others_finish_the_replanned_search():
    scen, plan, ms = small_case(n_vehicles=3, steps=50)
    with fleet_for(ms.values(), speedup=25) as fleet:
        def kill():
            v = fleet.by_sysid(2)
            while not (v.mode == "AUTO" and v.nav.current >= ms[2].search_seq[0] + 4):
                time.sleep(0.005)
            v.kill()

        threading.Thread(target=kill, daemon=True).start()
        r = fly_missions(plan, scen, ms, _conns(fleet), FlyOptions(timekeeping="speed", replan=True,
                                                                   live_view=False, mission_options=OPTS))
        held = {v.sysid: len(v.mission) for v in fleet.vehicles}
    (ev,) = r.extra["replan"]
    assert ev["ok"] and ev["lost"]["vehicle"] == 2, ev
    assert sorted(ev["uploads"]) == [1, 3] and all(u["ok"] for u in ev["uploads"].values())
    assert all(held[vid] == u["items"] for vid, u in ev["uploads"].items())  # the new missions are on board
    assert r.vehicle(2).lost
    assert r.vehicle(1).completed and r.vehicle(3).completed  # they reached their end cells
    # the looks actually collected beat what carrying on without replanning would have
    assert r.flown_payoff_clock > ev["payoff_without"] + 0.05
    assert r.flown_payoff_clock > 0.9 * ev["payoff_with"]


@pytest.mark.timeout(120)
def test_obstacle_added_mid_flight_is_avoided():
    scen, plan, ms = small_case(n_vehicles=2, steps=40)
    tower = Building("cylinder", (425.0, 175.0), 200.0, radius_m=20.0)  # on vehicle 1's loop, cell (8, 3)
    cells1 = plan.vehicle(1).cells
    assert (cells1 == [8, 3]).all(axis=1).sum() == 2  # the old plan passes there twice (steps 8 and 28)
    with fleet_for(ms.values(), speedup=25) as fleet:
        r = fly_missions(plan, scen, ms, _conns(fleet), FlyOptions(
            timekeeping="speed", live_view=False, mission_options=OPTS, obstacles=((50.0, (tower,)),)))
    (ev,) = r.extra["replan"]
    assert ev["ok"] and "uploads" in ev, ev
    v1 = r.vehicle(1)
    assert v1.completed
    t_after = r.search_start_s + ev["splice_step"] * scen.step_s
    after = v1.track_xy_m[v1.track_t_s >= t_after]
    assert len(after) > 20
    assert not tower.contains(after[:, 0], after[:, 1]).any()
    assert np.hypot(*(after - np.array(tower.center_m)).T).min() > tower.radius_m
