"""Baselines (issue 3): every method yields contract-valid plans; ideal is the N_u*T-best bound."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from missionplan.study.generate import generate_scenario
from missionplan.world.grid import Grid
from missionplan.planning.make import available_methods, make_plan
from missionplan.planning.methods.baselines import ZamboniPlanner, voronoi_labels
from missionplan.core.plan import Plan
from missionplan.planning.validate import check_plan

BASELINES = ("random", "zamboni", "hill-climbing", "rhc", "voronoi-rhc", "ideal")
FLYABLE = BASELINES[:-1]


def test_all_baselines_are_registered():
    assert set(BASELINES) <= set(available_methods())


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), cells=st.integers(8, 16), vehicles=st.integers(1, 4),
       ends=st.booleans(), steps=st.integers(12, 50), like=st.sampled_from([None, "paper-2"]),
       fov=st.sampled_from([50.0, 50.0, 100.0]), headings=st.booleans())
def test_every_method_yields_a_valid_plan(seed, cells, vehicles, ends, steps, like, fov, headings):
    scen = generate_scenario(seed, cells=cells, vehicles=vehicles, steps=steps, ends=ends, like=like,
                             headings=headings)
    scen = scen.with_sensor(fov_radius_m=fov)
    grid = Grid.from_scenario(scen)
    for method in FLYABLE:
        plan = make_plan(scen, method, grid=grid)  # make_plan also checks, but say it here
        assert check_plan(plan, grid) == [], method
        assert plan.flyable and plan.steps == steps
        if grid.single_cell_looks:  # the ideal is a certified bound for one-cell looks (looks.py)
            assert plan.payoff <= plan.ideal_payoff * (1 + 1e-9), method
            assert 0.0 <= plan.efficiency <= 1.0 + 1e-9
        # the JSON round-trips and is still valid
        again = Plan.from_dict(plan.to_dict())
        assert check_plan(again, grid) == []
    ideal = make_plan(scen, "ideal", grid=grid)
    assert not ideal.flyable and ideal.to_dict()["flyable"] is False
    assert ideal.payoff == pytest.approx(ideal.ideal_payoff, rel=1e-9)
    back = Plan.from_dict(json.loads(json.dumps(ideal.to_dict(), allow_nan=False)))  # JSON has no NaN
    assert not back.flyable and all(np.isfinite(v.headings_deg).all() for v in back.vehicles)


def _brute_force_ideal(scen, steps: int) -> float:
    """Sum of the N_u*T largest look increments g p (1-g)^j over flyable cells (Eq. 9-10)."""
    grid = Grid.from_scenario(scen)
    k = steps * len(scen.vehicles)
    g = grid.detect.ravel()
    p = grid.prob.ravel()
    j = np.arange(k)[:, None]
    incs = (g * p * (1 - g) ** j)[:, g > 0].ravel()
    return float(np.sort(incs)[::-1][:k].sum())


@pytest.mark.parametrize("gs", [0.95, 0.5, 0.2])
def test_ideal_is_the_sum_of_the_largest_increments(gs):
    scen = generate_scenario(5, cells=12, vehicles=3, steps=30).with_sensor(detection_probability=gs)
    want = _brute_force_ideal(scen, 30)
    ideal = make_plan(scen, "ideal")
    assert ideal.payoff == pytest.approx(want, rel=1e-9)
    assert ideal.ideal_payoff == pytest.approx(want, rel=1e-9)
    assert ideal.efficiency == pytest.approx(1.0)
    # it bounds every method
    for method in FLYABLE:
        plan = make_plan(scen, method)
        assert plan.payoff <= want * (1 + 1e-9)
        assert plan.efficiency <= 1 + 1e-9


def test_same_seed_same_random_plan_other_seed_other_plan():
    scen = generate_scenario(2, cells=14, steps=40)
    a, b, c = (make_plan(scen, "random", seed=s) for s in (1, 1, 2))
    assert all(np.array_equal(x.cells, y.cells) for x, y in zip(a.vehicles, b.vehicles))
    assert not all(np.array_equal(x.cells, y.cells) for x, y in zip(a.vehicles, c.vehicles))


def test_baselines_backtrack_with_the_plans_generator(monkeypatch):
    """The engine's randomised backtracking draws from the plan's rng (so from --seed), not from a
    fixed generator of its own: every Fleet a baseline builds holds the rng it was given."""
    from missionplan.planning.methods import baselines

    made = []

    class Recording(baselines.Fleet):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            made.append(self)

    monkeypatch.setattr(baselines, "Fleet", Recording)
    grid = Grid.from_scenario(generate_scenario(1, cells=12, vehicles=3, steps=40, ends=True))
    for planner in (baselines.RandomPlanner(), baselines.HillClimbingPlanner(), baselines.RHCPlanner(),
                    baselines.VoronoiRHCPlanner(), baselines.ZamboniPlanner()):
        rng = np.random.default_rng(5)
        made.clear()
        planner.plan(grid, grid.vehicles, 40, rng)
        assert [fl.rng for fl in made] == [rng], type(planner).__name__


def test_zamboni_backtracks_by_the_seed():
    """zamboni's policy draws nothing, so where its plan needs backtracking (this map does) only the seed of
    the backtracking's random moves tells two plans apart."""
    scen = generate_scenario(1, cells=12, vehicles=3, steps=40, ends=True)
    a, b, c = (make_plan(scen, "zamboni", seed=s, bound=False) for s in (1, 1, 2))
    assert all(np.array_equal(x.cells, y.cells) for x, y in zip(a.vehicles, b.vehicles))
    assert not all(np.array_equal(x.cells, y.cells) for x, y in zip(a.vehicles, c.vehicles))


def test_guided_methods_beat_random_on_average():
    eff = {m: [] for m in ("random", "hill-climbing", "rhc", "voronoi-rhc")}
    for seed in range(4):
        scen = generate_scenario(seed, cells=20, steps=60)
        for m in eff:
            eff[m].append(make_plan(scen, m).efficiency)
    mean = {m: float(np.mean(v)) for m, v in eff.items()}
    assert mean["rhc"] > mean["random"] and mean["hill-climbing"] > mean["random"]
    assert mean["voronoi-rhc"] > mean["random"]


def test_zamboni_sweeps_lanes_without_revisits():
    scen = generate_scenario(3, cells=20, vehicles=2, steps=150)
    scen = type(scen)(**{**scen.__dict__, "buildings": ()})  # open field
    grid = Grid.from_scenario(scen)
    plan = make_plan(scen, "zamboni", grid=grid)
    for v in plan.vehicles:
        cells = v.cells[20:]  # after the transfer to the first lane
        assert len({tuple(c) for c in cells}) >= 0.9 * len(cells)
        # mostly north-south moves along lanes
        moves = np.diff(cells, axis=0)
        assert np.mean(moves[:, 0] == 0) > 0.7
    # one strip per vehicle, lanes in Zamboni order (lane 0, lane h, lane 1, ...)
    wps = ZamboniPlanner().waypoints(grid, grid.vehicles)
    xs = [wp[0] for wp in wps[0][::2]]
    h = (len(xs) + 1) // 2
    assert xs[:4] == [xs[0], xs[0] + h, xs[0] + 1, xs[0] + h + 1]


def test_voronoi_labels_are_nearest_start():
    scen = generate_scenario(4, cells=16)
    grid = Grid.from_scenario(scen)
    starts = grid.start_cells
    lab = voronoi_labels(grid, starts)
    assert lab.shape == grid.shape
    for i, s in enumerate(starts):
        assert lab[tuple(s)] == i
    c = np.argwhere(np.ones(grid.shape, bool))
    d = ((c[:, None, :] - starts[None]) ** 2).sum(-1)
    assert np.all(d[np.arange(len(c)), lab.ravel()] == d.min(axis=1))
