"""gmm-rhc's engine rules (issue 2, missionplan.planning.methods.gmm_rhc module docstring): the tau_T
excess "done" measure, the patch rate of an idle UAV's adoption, the entry table, and the
maps whose diagnosis led to them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from missionplan.planning.engine import kernels as K
from missionplan.study.generate import generate_scenario
from missionplan.world.grid import Grid
from missionplan.objective.payoff_model import ideal_looks, payoff_of_paths
from missionplan.core.plan import VehiclePath, headings_from_cells
from missionplan.planning.make import make_plan
from missionplan.planning.methods.gmm_rhc import GMMRHCPlanner, _entry_table, ideal_tau, patch_rate, subregion_excess
from missionplan.planning.validate import check_plan

from helpers.planner_helpers import make_scenario


def test_excess_hand_values():
    value = np.array([0.5, 0.2, 0.9, 0.35, 0.0])          # sentinel last, as Fleet.value
    idx = np.arange(4)
    assert subregion_excess(value, idx, 0.3) == pytest.approx(0.2 + 0.6 + 0.05)
    assert subregion_excess(value, idx, 0.0) == pytest.approx(1.95)                # tau = 0: the plain sum
    assert subregion_excess(value, idx, 0.85) == 0.0          # 0.05 left: less than one look (tau) is worth
    assert subregion_excess(value, np.array([1]), 0.3) == 0.0  # nothing above tau


def test_excess_kernel_is_numpys_sum():
    rng = np.random.default_rng(5)
    for n in (0, 1, 7, 128, 129, 700, 2500):
        v = rng.random(3000)
        idx = rng.choice(3000, n, replace=False).astype(np.int64)
        e = v[idx] - 0.4
        assert K.region_excess(v, idx, 0.4) == e[e > 0].sum()
        w = v[idx]
        cnt, tot = K.region_worth(v, idx, 0.4)
        assert cnt == int((w >= 0.4).sum()) and tot == pytest.approx(w[w >= 0.4].sum(), rel=1e-12)


def test_patch_rate_hand_values():
    worth = np.array([4.0, 1.0, 3.0, 2.0])
    assert patch_rate(worth, 2, 10) == pytest.approx(10.0 / 6.0)             # all 4 cells after 2 moves
    assert patch_rate(worth, 2, 10, capacity=2) == pytest.approx(3.0 / 4.0)  # teammates take 4 and 3
    assert patch_rate(worth, 2, 3, capacity=2) == pytest.approx(2.0 / 3.0)   # one move left there: the 2
    assert patch_rate(worth, 2, 3) == pytest.approx(4.0 / 3.0)
    assert patch_rate(worth, 2, 10, capacity=4) == 0.0                        # teammates clear it alone
    assert patch_rate(worth, 5, 5) == 0.0                                     # not reachable in time
    assert patch_rate(worth[:0], 1, 10) == 0.0


def test_entry_table_targets_only_cells_worth_a_look():
    target = np.ones((8, 8))
    target[5:, 5:] = 20.0
    grid = Grid.from_scenario(make_scenario(target, steps=10))
    value = np.append((grid.prob * grid.detect).ravel(), 0.0)
    region = np.zeros(grid.n, dtype=bool)
    region[:40] = True                                         # rows x = 0..4: the poor part
    region[grid.flat((6, 6))] = True
    tau = float(value[grid.flat((6, 6))])
    tab = _entry_table(grid, region, value, tau)
    assert np.flatnonzero(tab.target).tolist() == [grid.flat((6, 6))]
    assert tab.dist_[:, grid.flat((6, 6))].min() == 0
    assert _entry_table(grid, region & (value[:-1] < tau), value, tau) is None
    assert np.count_nonzero(_entry_table(grid, region, value, 0.0).target) == int(region.sum())


def test_tau_is_the_ideal_plans_smallest_look():
    grid = Grid.from_scenario(generate_scenario(4).with_steps(100))
    flat = ideal_looks(grid, 100, 3)
    incr = (grid.prob * grid.detect).ravel()[np.unique(flat)]
    assert ideal_tau(grid, 300) == pytest.approx(incr.min())


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed, steps, before, floor", [
    (9, 100, 0.727, 0.85),      # entered its subregion at the 3-sigma rim, drifted away from its heart
    (8, 100, 0.683, 0.75),      # a UAV with a worthless route ran the whole-map RHC in poor cells
    (19, 300, 0.825, 0.85),     # a subregion kept "undone" by one cell above tau_T: a rich blob never flown
    (3, 300, 0.717, 0.83),
])
def test_diagnosed_maps_gain(seed, steps, before, floor):
    """The maps whose plans showed the failures the rules fix (efficiency before -> floor now)."""
    sc = generate_scenario(seed)
    plan = make_plan(sc, "gmm-rhc", steps, bound=False)
    assert plan.efficiency >= floor > before


@pytest.mark.timeout(120)
def test_threshold_off_plans_meet_the_contract():
    """threshold=None (tau = 0): every cell is worth a look, the rules reduce to whole sums."""
    sc = generate_scenario(2).with_steps(120)
    grid = Grid.from_scenario(sc)
    plan = make_plan(sc, "gmm-rhc", 120, bound=False, grid=grid)
    out = GMMRHCPlanner.from_config(sc.planner, threshold=None).plan(grid, grid.vehicles, 120,
                                                                    np.random.default_rng(sc.seed))
    paths = [np.asarray(p, dtype=np.int64) for p in out.paths]
    payoff = payoff_of_paths(grid, paths)
    vps = tuple(VehiclePath(v.id, p, headings_from_cells(p, v.start_heading_deg)) for v, p in zip(grid.vehicles, paths))
    off = replace(plan, vehicles=vps, payoff=payoff, efficiency=payoff / plan.ideal_payoff)
    assert 0 < payoff <= plan.ideal_payoff
    assert check_plan(off, grid) == []
