"""Property tests on generated small scenarios: every plan meets the contract (issue 2, "Show").

For each generated scenario: the plan passes :func:`check_plan` (T cells,
moves, turns, start/end, start heading, no-fly, Eq. 14, payoff recomputation),
its payoff is at most the ideal payoff (one-cell looks, where the ideal is a
bound), and the reported payoff equals a recomputation from the cells.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from missionplan.objective import payoff_model
from missionplan.core.errors import InputError
from missionplan.world.grid import Grid
from missionplan.planning.make import make_plan
from missionplan.core.scenario import PlannerConfig
from missionplan.planning.validate import check_plan
from helpers.planner_helpers import box, make_scenario

CELL = 10.0
METHODS = ("gmm-rhc", "best")


@st.composite
def scenarios(draw):
    lx = draw(st.integers(6, 13))
    ly = draw(st.integers(6, 13))
    seed = draw(st.integers(0, 2 ** 16))
    rng = np.random.default_rng(seed)
    target = rng.random((lx, ly)) ** draw(st.sampled_from([1, 4, 12]))
    target[rng.integers(lx), rng.integers(ly)] += 0.5
    blds = []
    for _ in range(draw(st.integers(0, 3))):
        w, h = draw(st.integers(1, 2)), draw(st.integers(1, 2))
        blds.append(box(draw(st.integers(0, lx - w)), draw(st.integers(0, ly - h)), CELL,
                        height=draw(st.sampled_from([20.0, 60.0])), w=w, h=h))
    occupied = np.zeros((lx, ly), bool)
    for b in blds:
        if b.height_m >= 50.0:
            ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
            occupied |= b.contains((ix + 0.5) * CELL, (iy + 0.5) * CELL)
    free = np.argwhere(~occupied)
    nv = draw(st.integers(1, 3))
    assume(len(free) >= 20 * nv)          # room to pass each other (Eq. 14, no swaps or crossings)
    picks = rng.permutation(len(free))
    ends = draw(st.booleans())
    vehicles = []
    for i in range(nv):
        s = (free[picks[i]] + 0.5) * CELL
        e = (free[picks[nv + i]] + 0.5) * CELL if ends else None
        hd = draw(st.sampled_from([None, None, 0.0, 90.0, 22.5, 315.0]))
        vehicles.append((i + 1, tuple(s), None if e is None else tuple(e), hd))
    steps = draw(st.integers(2 * (lx + ly), 2 * (lx + ly) + 25)) if ends else draw(st.integers(1, 40))
    fov = draw(st.sampled_from([5.0, 5.0, 15.0, 25.0]))
    cfg = PlannerConfig(horizon=draw(st.integers(1, 4)), max_components=draw(st.integers(1, 4)), samples=400)
    return make_scenario(target, cell=CELL, gs=draw(st.sampled_from([0.95, 0.5, 1.0])), fov=fov, steps=steps,
                         buildings=tuple(blds), vehicles=tuple(vehicles), planner=cfg, seed=seed)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("method", METHODS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(sc=scenarios())
def test_every_plan_meets_the_contract(method, sc):
    grid = Grid.from_scenario(sc)
    try:
        plan = make_plan(sc, method=method, grid=grid, check=False)
    except InputError as exc:           # start in a pocket / end unreachable in exactly T steps
        assume("no admissible path" not in str(exc))
        raise
    except RuntimeError as exc:         # cramped starts where no joint move keeps the 0.8-cell separation
        assume("no collision-free joint move" not in str(exc))
        raise
    assert check_plan(plan, grid) == []
    paths = [v.cells for v in plan.vehicles]
    assert plan.payoff == pytest.approx(payoff_model.payoff_of_paths(grid, paths), rel=1e-12, abs=1e-15)
    if grid.single_cell_looks:
        assert plan.payoff <= plan.ideal_payoff * (1 + 1e-9) + 1e-15
    bound = plan.extra.get("upper_bound")
    if bound is not None:
        assert plan.payoff <= bound * (1 + 1e-9) + 1e-15


def test_check_plan_catches_violations():
    """The validator must fail on each kind of broken plan (so the property test can fail)."""
    from dataclasses import replace

    from missionplan.core.plan import VehiclePath

    sc = make_scenario(np.ones((8, 8)), cell=CELL, steps=12, buildings=(box(4, 4, CELL, height=60.0),),
                       vehicles=((1, (5, 5), None, 0.0), (2, (75, 5), None, None)))
    grid = Grid.from_scenario(sc)
    plan = make_plan(sc, method="gmm-rhc", grid=grid)
    assert check_plan(plan, grid) == []
    v0, v1 = plan.vehicles

    def with_cells(cells0, heads0=None):
        vp = VehiclePath(1, cells0, v0.headings_deg if heads0 is None else heads0)
        return replace(plan, vehicles=(vp, v1))

    c = v0.cells.copy()
    c[5] = c[4]                                     # standing still
    assert any("8-neighbour" in e for e in check_plan(with_cells(c), grid))
    c = v0.cells.copy()
    c[-1] = [-1, c[-1][1]]
    assert any("outside the grid" in e for e in check_plan(with_cells(c), grid))
    assert any("11 cells" in e for e in check_plan(with_cells(v0.cells[:-1], v0.headings_deg[:-1]), grid))
    assert any("payoff" in e for e in check_plan(replace(plan, payoff=plan.payoff * 1.01), grid))
    clash = replace(plan, vehicles=(VehiclePath(1, v1.cells, v1.headings_deg), VehiclePath(2, v1.cells, v1.headings_deg)))
    errs = check_plan(clash, grid)
    assert any("share a cell" in e for e in errs) and any("starts in" in e for e in errs)
    # into the no-fly cell (4, 4): a straight diagonal path from (0, 0)
    diag = np.array([[i, i] for i in range(8)] + [[6 - i, 7] for i in range(4)])
    errs = check_plan(with_cells(diag[:12], np.zeros(12)), grid)
    assert any("no-fly" in e for e in errs) and any("turn" in e for e in errs)
    assert any("start heading" in e or "headings_deg" in e for e in errs)
