"""Lattice motion (Sect. 2.2, Eq. 11-17): tables against brute force, the engine's guarantees."""

from __future__ import annotations

import numpy as np
import pytest

from missionplan.world.grid import Grid
from missionplan.world.reach import INF, ReachTable, Viability, heading_sequences, successors
from missionplan.core.plan import MOVES
from missionplan.planning.engine.fleet import Fleet, rhc_choice, sequence_gains
from helpers.planner_helpers import box, make_scenario


def _grid(shape=(7, 6), walls=((3, 2), (3, 3), (1, 4))):
    return Grid.from_scenario(make_scenario(np.ones(shape), buildings=tuple(box(x, y) for x, y in walls)))


def _forward_sets(grid, h, c, kmax):
    """Brute force: cells reachable in exactly k moves from state (h, c), k = 0..kmax."""
    H, C = np.meshgrid(np.arange(8), np.arange(grid.n), indexing="ij")
    h2, c2, ok = successors(H, C, grid)
    states = np.zeros((8, grid.n), bool)
    states[h, c] = True
    out = [{c}]
    for _ in range(kmax):
        m = states[..., None] & ok
        states = np.zeros_like(states)
        states[h2[m], c2[m]] = True
        out.append(set(np.flatnonzero(states.any(axis=0)).tolist()))
    return out


@pytest.mark.parametrize("shape, walls, goal_cell, hole_bits", [
    ((7, 6), ((3, 2), (3, 3), (1, 4)), (5, 1), None),
    ((5, 5), ((0, 0),), (2, 2), None),          # too small to loop: E_k empties out for large k
    ((7, 6), ((3, 2), (3, 3), (1, 4)), (5, 1), 2),   # holes beyond the bit mask: exact history
])
def test_exact_time_table_matches_brute_force(shape, walls, goal_cell, hole_bits, monkeypatch):
    import missionplan.world.reach as motion

    if hole_bits is not None:
        monkeypatch.setattr(motion, "HOLE_BITS", hole_bits)
    grid = _grid(shape, walls)
    goal = grid.flat(goal_cell)
    tab = ReachTable(grid, np.arange(grid.n) == goal, exact=True, max_k=40)
    assert tab.irregular_ == (hole_bits is not None)
    near = ReachTable(grid, np.arange(grid.n) == goal)
    free = np.flatnonzero(grid.free.ravel())
    for c in free[::2]:
        for h in (0, 3, 6):
            sets = _forward_sets(grid, h, int(c), 20)
            reach = [goal in s for s in sets]
            assert tab.feasible(np.arange(21), h, int(c)).tolist() == reach
            first = reach.index(True) if True in reach else INF
            assert tab.dist_[h, c] == first == near.dist_[h, c]


def test_transfer_paths_are_shortest_and_exact():
    grid = _grid()
    goal = grid.flat((5, 1))
    tab = ReachTable(grid, np.arange(grid.n) == goal, exact=True, max_k=60)
    start = grid.flat((0, 0))
    path = tab.path_from(2, start)
    assert len(path) == tab.dist_[2, start] and path[-1][1] == goal
    for k in range(int(tab.dist_[2, start]), 30):
        if tab.feasible(k, 2, start):
            p = tab.path_from(2, start, k)
            assert len(p) == k and p[-1][1] == goal
            hs = [2] + [h for h, _ in p]
            assert all(((b - a) % 8) in (0, 1, 7) for a, b in zip(hs, hs[1:]))
        else:
            with pytest.raises(ValueError):
                tab.path_from(2, start, k)


def test_viability_dead_end():
    """A one-cell-wide dead-end corridor: flying in is fatal after a few moves."""
    walls = [(x, 1) for x in range(2, 7)] + [(x, 3) for x in range(2, 7)] + [(6, 2)]
    grid = _grid((8, 5), walls)
    via = Viability(grid, 50)
    c = grid.flat((3, 2))
    assert via.life_[0, c] == 2            # east along the corridor: (4,2), (5,2), then the wall
    assert via.life_[0, grid.flat((0, 2))] == 50


def test_heading_sequences():
    H, off = heading_sequences((0,), 3)
    assert H.shape == (9, 3) and set(H[:, 0]) == {0}
    assert np.all(np.isin((H[:, 1:] - H[:, :-1]) % 8, (0, 1, 7)))
    assert off[:, -1].tolist() == np.cumsum(MOVES[H], axis=1)[:, -1].tolist()


def test_fleet_arrives_exactly_and_avoids_collisions():
    """Eq. 14-17: two UAVs with crossing end points, every policy decision random."""
    sc = make_scenario(np.ones((8, 8)), steps=23, buildings=(box(4, 4),),
                       vehicles=((1, (5, 5), (75, 75), 0.0), (2, (75, 5), (5, 75), 90.0)))
    grid = Grid.from_scenario(sc)
    rng = np.random.default_rng(1)
    for _ in range(5):
        fleet = Fleet(grid, grid.vehicles, 23)
        paths = fleet.run(lambda fl, i, cand: int(rng.choice(cand)))
        assert paths[0][-1].tolist() == [7, 7] and paths[1][-1].tolist() == [0, 7]
        assert not (grid.flat(paths[0]) == grid.flat(paths[1])).any()
        assert not grid.nofly[paths[0][:, 0], paths[0][:, 1]].any()
        d0 = paths[0][1] - paths[0][0]
        assert d0[0] == 1                           # within 45 deg of east


def test_failed_step_leaves_the_values_as_they_were():
    """Two UAVs facing each other across the one free cell between two buildings: whichever moves
    first takes it (Eq. 14), every order fails, and Fleet.step must undo the failed attempts' looks
    (its last attempt once left ``value`` None)."""
    sc = make_scenario(np.ones((9, 9)), steps=20, buildings=(box(4, 3), box(4, 5)),
                       vehicles=((1, (35, 45), None, 0.0), (2, (55, 45), None, 180.0)))
    grid = Grid.from_scenario(sc)
    fleet = Fleet(grid, grid.vehicles, 20)
    before = fleet.value.copy()
    assert not fleet.step(lambda fl, i, cand: int(cand[0]))
    assert isinstance(fleet.value, np.ndarray) and np.array_equal(fleet.value, before)
    assert fleet.t == 0 and fleet.cell.tolist() == [grid.flat((3, 4)), grid.flat((5, 4))]


def test_unreachable_end_is_input_error():
    from missionplan.core.errors import InputError

    sc = make_scenario(np.ones((8, 8)), steps=4, vehicles=((1, (5, 5), (75, 75), None),))
    grid = Grid.from_scenario(sc)
    with pytest.raises(InputError, match=r"vehicles\[0\].end_m.*needs at least 8 steps"):
        Fleet(grid, grid.vehicles, 4)


def test_rhc_gain_counts_repeats_and_picks_best():
    """Eq. 33-34: a sequence revisiting a cell gains (1-g) less the second time."""
    p = np.zeros((9, 9)); p[6, 4] = 1.0; p[2, 4] = 0.5
    sc = make_scenario(p, gs=0.5, steps=30, vehicles=((1, (45, 45), None, None),))
    grid = Grid.from_scenario(sc)
    fleet = Fleet(grid, grid.vehicles, 30)
    h, s = rhc_choice(fleet, 0, np.arange(8), 2)
    assert h == 0 and s == pytest.approx(0.5 / 1.5)    # east twice reaches the heavier cell
    H, score = sequence_gains(fleet, 0, 2)
    assert score.max() == pytest.approx(0.5 / 1.5)
