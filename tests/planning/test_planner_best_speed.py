"""best planner internals (issue 9): the numba DP kernel against brute force, shared set-up,
end-point windows, the move_bits bound."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from missionplan.objective.bounds import certified_bound
from missionplan.study.generate import generate_scenario
from missionplan.world.grid import Grid
from missionplan.planning.improve.lattice_dp import NEG
from missionplan.planning.improve.window_dp import SegmentImprover, _viterbi
from missionplan.world.separation import CLOSE, MIN_SEPARATION_CELLS, closest_approach
from missionplan.objective.payoff_model import payoff_of_paths
from missionplan.core.plan import MOVES
from missionplan.planning.make import make_plan
from missionplan.planning.methods.best import BestPlanner
from missionplan.planning.methods.gmm_rhc import GMMRHCPlanner


def _brute(gain, mok, h_a, ax, ay, Lm, ox, oy, sx, sy, end):
    """Best score over all 3^Lm turn sequences (same rules as the kernel), per final state."""
    wx, wy = gain.shape
    best = {}
    for turns in itertools.product((-1, 0, 1), repeat=Lm):
        h, x, y, s, ok = h_a, ax, ay, 0.0, True
        for k, t in enumerate(turns):
            h = (h + t) % 8
            nx, ny = x + MOVES[h, 0], y + MOVES[h, 1]
            if not (0 <= nx < wx and 0 <= ny < wy) or not mok[h, x, y]:
                ok = False
                break
            for o in range(ox.shape[0]):
                if (ox[o, k], oy[o, k]) == (nx, ny) or closest_approach(
                        np.array([x, y]), np.array([nx, ny]), np.array([sx[o, k], sy[o, k]]),
                        np.array([ox[o, k], oy[o, k]])) < MIN_SEPARATION_CELLS - 1e-9:
                    ok = False
            if not ok:
                break
            x, y = nx, ny
            if k < Lm - 1 or end is None:
                s += gain[x, y]
        if ok and (end is None or (x, y) == end):
            best[(h, x, y)] = max(best.get((h, x, y), NEG), s)
    return best


@pytest.mark.parametrize("seed,free_end", [(1, False), (2, True), (3, False)])
def test_viterbi_matches_brute_force(seed, free_end):
    rng = np.random.default_rng(seed)
    wx, wy, Lm = 7, 6, 6
    gain = rng.random((wx, wy))
    mok = rng.random((8, wx, wy)) > 0.15
    ax, ay, h_a = 3, 2, int(rng.integers(8))
    # one other vehicle flying a straight line through the box (cells after / before each move)
    ox = np.array([[k + 1 for k in range(Lm)]]); oy = np.full((1, Lm), 3)
    sx = np.array([[k for k in range(Lm)]]); sy = np.full((1, Lm), 3)
    oh = np.zeros((1, Lm), dtype=np.int64)  # flying east
    ref_all = _brute(gain, mok, h_a, ax, ay, Lm, ox, oy, sx, sy, None)
    if free_end:
        end, ex, ey = None, -1, -1
    else:
        (_, ex, ey) = max(ref_all, key=ref_all.get)          # a reachable end cell
        end = (ex, ey)
    ref = _brute(gain, mok, h_a, ax, ay, Lm, ox, oy, sx, sy, end)
    best, back = _viterbi(gain, mok, h_a, ax, ay, ex, ey, Lm, ox, oy, sx, sy, oh, CLOSE, free_end)
    got = {(h, x, y): best[h, x, y] for h in range(8) for x in range(wx) for y in range(wy) if best[h, x, y] > NEG / 2}
    if not free_end:
        got = {k: v for k, v in got.items() if k[1:] == end}
    assert ref and got.keys() == ref.keys()
    for k in ref:
        assert got[k] == pytest.approx(ref[k], abs=1e-12)


def test_shared_setup_gives_gmm_rhc_plans():
    """Planners differing only in their RHC policy fly the same plans on one shared GMMSetup as on
    set-ups of their own (fitted from the same generator state)."""
    sc = generate_scenario(4, cells=24, vehicles=2, steps=80)
    grid = Grid.from_scenario(sc)
    rng = np.random.default_rng(3)
    setup = GMMRHCPlanner.from_config(sc.planner, samples=2000).prepare(grid, grid.vehicles, 80, rng)
    after_fit = rng.bit_generator.state
    for kw in ({}, {"threshold": 2.0}, {"horizon": 5}, {"region_gain_only": True}):
        planner = GMMRHCPlanner.from_config(sc.planner, samples=2000, **kw)
        a = planner.plan(grid, grid.vehicles, 80, np.random.default_rng(3))
        r = np.random.default_rng(0)
        r.bit_generator.state = after_fit
        b = planner.plan(grid, grid.vehicles, 80, r, setup=setup)
        assert planner.setup_ is setup
        for pa, pb in zip(a.paths, b.paths):
            np.testing.assert_array_equal(pa, pb)
    weighted = GMMRHCPlanner.from_config(sc.planner, samples=2000, weighted_gmm=True)
    other = weighted.prepare(grid, grid.vehicles, 80, np.random.default_rng(4), tables_from=setup)
    assert other.viability is setup.viability and other.end_tables is setup.end_tables
    with pytest.raises(ValueError, match="other GMM or allocation settings"):
        weighted.plan(grid, grid.vehicles, 80, np.random.default_rng(3), setup=setup)
    with pytest.raises(ValueError, match="another problem"):
        GMMRHCPlanner.from_config(sc.planner, samples=2000).plan(grid, grid.vehicles, 60, rng, setup=setup)


def test_improver_keeps_end_points_and_never_loses():
    sc = generate_scenario(5, cells=24, vehicles=3, steps=60, ends=True)
    grid = Grid.from_scenario(sc)
    out = GMMRHCPlanner.from_config(sc.planner).plan(grid, grid.vehicles, 60, np.random.default_rng(0))
    before = payoff_of_paths(grid, out.paths)
    imp = SegmentImprover(window=16, passes=3)
    new = imp.improve(grid, out.paths, grid.vehicles)
    after = payoff_of_paths(grid, new)
    assert after >= before - 1e-12
    assert after - before == pytest.approx(imp.gain_, abs=1e-9)
    for p_old, p_new in zip(out.paths, new):
        np.testing.assert_array_equal(p_old[[0, -1]], p_new[[0, -1]])


def test_best_beats_gmm_rhc_and_stays_under_bound():
    sc = generate_scenario(6, cells=30, vehicles=3, steps=120)
    gm = make_plan(sc, method="gmm-rhc", steps=120)          # make_plan validates both plans
    be = make_plan(sc, method="best", steps=120)
    assert be.payoff >= gm.payoff - 1e-12
    assert be.payoff <= be.extra["upper_bound"] + 1e-9
    assert be.extra["upper_bound"] <= certified_bound(Grid.from_scenario(sc), 120)["ideal_payoff"] + 1e-12
    assert BestPlanner(sc.planner).windows[0][0] < BestPlanner(sc.planner).windows[-1][0]


def test_improver_since_limits_the_windows_tried():
    sc = generate_scenario(5, cells=24, vehicles=2, steps=60)
    grid = Grid.from_scenario(sc)
    out = GMMRHCPlanner.from_config(sc.planner).plan(grid, grid.vehicles, 60, np.random.default_rng(1))
    imp = SegmentImprover(window=12, passes=2)
    same = imp.improve(grid, out.paths, grid.vehicles, since=[])
    assert imp.accepted_ == 0 and imp.changed_ == []
    for a, b in zip(out.paths, same):
        np.testing.assert_array_equal(a, b)
    imp.improve(grid, out.paths, grid.vehicles)
    assert all(0 <= a < b <= 59 for a, b in imp.changed_) and len(imp.changed_) == imp.accepted_
