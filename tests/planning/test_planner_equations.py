"""Planner equations against hand-computed values (Eq. 3-10, 18, 24-32)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from missionplan.objective import payoff_model
from missionplan.planning.stages.allocate import Allocator, prioritise
from missionplan.planning.stages.decompose import Subregion, ellipse_cells, largest_remainder
from missionplan.world.grid import Grid, first_headings, footprint_offsets
from helpers.planner_helpers import box, make_scenario


def test_payoff_and_increments_by_hand():
    """Eq. 6-8 on p = [0.75, 0.25], g = 0.5, two looks at cell 0 and one at cell 1."""
    grid = Grid.from_scenario(make_scenario([[0.75], [0.25]], gs=0.5))
    L = payoff_model.look_counts(grid, [np.array([[0, 0], [0, 0], [1, 0]])])
    assert L.tolist() == [2, 1]
    assert payoff_model.payoff_from_counts(grid, L) == pytest.approx(0.75 * 0.75 + 0.25 * 0.5)
    assert payoff_model.increments(grid, L).tolist() == pytest.approx([0.75 * 0.5 * 0.25, 0.25 * 0.5 * 0.5])
    assert payoff_model.payoff_of_paths(grid, [[[0, 0], [0, 0], [1, 0]]]) == pytest.approx(0.6875)


def test_ideal_is_top_increments():
    """Eq. 9-10: increments 0.375, 0.1875, 0.125, 0.09375, ... -> top 3 sum to 0.6875."""
    grid = Grid.from_scenario(make_scenario([[0.75], [0.25]], gs=0.5))
    assert payoff_model.ideal_payoff(grid, 3, 1) == pytest.approx(0.375 + 0.1875 + 0.125)
    assert payoff_model.ideal_payoff(grid, 2, 2) == pytest.approx(0.375 + 0.1875 + 0.125 + 0.09375)
    cells = payoff_model.ideal_looks(grid, 3, 1)
    assert cells.ravel().tolist() == [0, 0, 1]
    # g = 1: each cell has exactly one increment; more looks than cells add nothing
    g1 = Grid.from_scenario(make_scenario([[0.75], [0.25]], gs=1.0))
    assert payoff_model.ideal_payoff(g1, 5, 1) == pytest.approx(1.0)


def test_ideal_bounds_random_paths():
    rng = np.random.default_rng(3)
    grid = Grid.from_scenario(make_scenario(rng.random((6, 5)) ** 3, gs=0.7))
    ideal = payoff_model.ideal_payoff(grid, 10, 2)
    for _ in range(20):
        paths = [rng.integers(0, 5, size=(10, 2)) for _ in range(2)]
        assert payoff_model.payoff_of_paths(grid, paths) <= ideal + 1e-12


def test_payoff_curves_sum_to_payoff():
    rng = np.random.default_rng(4)
    grid = Grid.from_scenario(make_scenario(rng.random((6, 6)), gs=0.6, fov=15.0))
    paths = [rng.integers(0, 6, size=(12, 2)) for _ in range(3)]
    group, per = payoff_model.payoff_curves(grid, paths)
    assert group[-1] == pytest.approx(payoff_model.payoff_of_paths(grid, paths))
    assert np.all(np.diff(group) >= -1e-15)
    assert per.sum(0) == pytest.approx(group)


def test_footprint_offsets_strictly_within_radius():
    """Eq. 3: centres strictly within R_s; R_s = 1 cell -> the cell only, 2 cells -> 9 (not (2, 0))."""
    assert footprint_offsets(50.0, 50.0).tolist() == [[0, 0]]
    off = footprint_offsets(100.0, 50.0)
    assert len(off) == 9 and [2, 0] not in off.tolist() and off[0].tolist() == [0, 0]
    assert len(footprint_offsets(25.0, 10.0)) == 21


def test_visibility_blocks_line_of_sight():
    """A 48 m building between a UAV at H = 60 m and a cell 2 cells away hides it (Eq. 3)."""
    sc = make_scenario(np.ones((10, 10)), cell=10.0, fov=25.0, altitude=60.0,
                       buildings=(box(5, 5, height=48.0),))
    grid = Grid.from_scenario(sc)
    fp = set(grid.footprints[grid.flat((4, 5))].tolist())
    assert grid.flat((6, 5)) not in fp           # line passes x = 55 m at z = 30 m < 48 m
    assert grid.flat((2, 5)) in fp               # the other way is clear
    assert grid.flat((5, 5)) not in fp           # the low building itself: g = 0 (X^D)
    assert grid.low[5, 5] and not grid.nofly[5, 5] and grid.detect[5, 5] == 0.0
    # a lower building (10 m) does not block the same line (z = 30 m there)
    g2 = Grid.from_scenario(make_scenario(np.ones((10, 10)), cell=10.0, fov=25.0, altitude=60.0,
                                          buildings=(box(5, 5, height=10.0),)))
    assert g2.flat((6, 5)) in set(g2.footprints[g2.flat((4, 5))].tolist())


def test_tall_building_is_nofly():
    grid = Grid.from_scenario(make_scenario(np.ones((6, 6)), altitude=50.0, buildings=(box(2, 2, height=50.0),)))
    assert grid.nofly[2, 2] and grid.nofly.sum() == 1 and grid.detect[2, 2] == 0


def test_first_headings_rule():
    assert first_headings(None) == tuple(range(8))
    assert first_headings(90.0) == (1, 2, 3)
    assert first_headings(22.5) == (0, 1)
    assert first_headings(-45.0) == (0, 6, 7)


def test_largest_remainder_exact_count():
    """Eq. 18 rounding: 7 * [0.5, 0.3, 0.2] = [3.5, 2.1, 1.4] -> [4, 2, 1]."""
    assert largest_remainder(np.array([0.5, 0.3, 0.2]), 7).tolist() == [4, 2, 1]
    c = largest_remainder(np.random.default_rng(0).random(100), 10000)
    assert c.sum() == 10000


def test_ellipse_cells_three_sigma():
    """Eq. 24: unit covariance, 3 sigma -> the 29 cell centres within 3 cells of the mean."""
    grid = Grid.from_scenario(make_scenario(np.ones((12, 12))))
    mask, axes, _ = ellipse_cells(grid, np.array([5.5, 5.5]), np.eye(2))
    assert mask.sum() == 29 and axes == pytest.approx((3.0, 3.0))
    mask, axes, angle = ellipse_cells(grid, np.array([6.0, 6.0]), np.array([[4.0, 0.0], [0.0, 0.25]]))
    assert axes == pytest.approx((6.0, 1.5)) and abs(math.sin(math.radians(angle))) < 1e-9


def test_priorities_by_hand():
    """Eq. 25-28: EP = g R / L; the denser region first; overlaps claimed by the first."""
    p = np.zeros((10, 4))
    p[0:2, :] = 1.0        # 8 cells, mass 8
    p[5:10, :] = 0.5       # 20 cells, mass 10
    grid = Grid.from_scenario(make_scenario(p, gs=0.5))
    a = np.zeros((10, 4), bool); a[0:3, :] = True       # 12 cells, R = 8/18
    b = np.zeros((10, 4), bool); b[2:10, :] = True      # 32 cells, R = 10/18 (overlap with a: row 2)
    subs = [Subregion(0, 0.5, np.zeros(2), np.eye(2), cells=b.ravel()),
            Subregion(1, 0.5, np.zeros(2), np.eye(2), cells=a.ravel())]
    pri = prioritise(grid, subs)
    assert pri.order == (1, 0)
    assert pri.R.tolist() == pytest.approx([8 / 18, 10 / 18])
    assert pri.A.tolist() == [12, 28]
    assert pri.EP.tolist() == pytest.approx([0.5 * (8 / 18) / 12, 0.5 * (10 / 18) / 28])
    assert not (pri.cells[0] & pri.cells[1]).any()


def test_allocation_by_hand():
    """Eq. 29-32: near subregion to each UAV gives EA_i = [6, 6], EA = 0.7*6 + 0.3*12 = 7.8."""
    start_to = np.array([[1.0, 10.0], [10.0, 1.0]])
    between = np.array([[0.0, 3.0], [3.0, 0.0]])
    L = np.array([5.0, 5.0])
    al = Allocator((0.7, 0.3)).fit(start_to, between, np.zeros((2, 2)), np.zeros(2), L).allocation_
    assert al.routes == ((0,), (1,))
    assert al.EA_i.tolist() == [6.0, 6.0] and al.EA == pytest.approx(7.8)
    # a UAV with an end point pays the final transfer; a huge one moves the work to the other UAV
    to_end = np.array([[2.0, 0.0], [2.0, 0.0]])
    al = Allocator((0.7, 0.3)).fit(start_to, between, to_end, np.array([2.0, 0.0]), L).allocation_
    assert al.EA_i.tolist() == [8.0, 6.0]
    # the insertion fallback agrees on this easy case
    al2 = Allocator((0.7, 0.3), max_exhaustive=1).fit(start_to, between, np.zeros((2, 2)), np.zeros(2), L).allocation_
    assert al2.routes == ((0,), (1,)) and al2.method == "insertion"


def test_weighted_gmm_recovers_two_blobs():
    """Eq. 19-23 on weighted cells: two separated uniform squares, weights 3:1."""
    from missionplan.planning.stages.decompose import WeightedGMM

    xs, ys = np.meshgrid(np.arange(4) + 0.5, np.arange(4) + 0.5, indexing="ij")
    a = np.column_stack([xs.ravel(), ys.ravel()])
    X = np.vstack([a, a + 20.0])
    w = np.r_[np.full(16, 3.0), np.full(16, 1.0)]
    gmm = WeightedGMM(2, random_state=0).fit(X, w / w.sum())
    order = np.argsort(-gmm.weights_)
    assert gmm.weights_[order].tolist() == pytest.approx([0.75, 0.25], abs=1e-6)
    assert gmm.means_[order].ravel().tolist() == pytest.approx([2.0, 2.0, 22.0, 22.0], abs=1e-6)
    # a 4 x 4 block of unit cells is a uniform square of side 4: variance 16 / 12 per axis
    assert gmm.covariances_[order[0]].diagonal().tolist() == pytest.approx([16 / 12 + 1e-3] * 2, abs=1e-6)
