"""Whole-path label DP of ``best`` (issue 9, missionplan/planning/improve/label_dp.py): against brute force, under the
contract (check_plan), never worse than its input."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from missionplan.study.generate import generate_scenario
from missionplan.world.grid import Grid
from missionplan.objective.payoff_model import ideal_payoff, payoff_of_paths
from missionplan.core.plan import MOVES, Plan, VehiclePath, headings_from_cells
from missionplan.planning.make import make_plan
from missionplan.planning.methods import best as B
from missionplan.planning.improve.label_dp import LabelDescent, label_construct, label_path
from missionplan.world.separation import MIN_SEPARATION_CELLS, closest_approach
from missionplan.planning.validate import check_plan

from helpers.planner_helpers import make_scenario


def _brute(grid, val, rep, vehicle, T, others):
    """Best path-dependent score (first look val, later looks rep) over every admissible turn sequence."""
    lx, ly = grid.shape
    best = -1.0
    sx, sy = vehicle.start
    for first in vehicle.first_headings:
        for turns in itertools.product((-1, 0, 1), repeat=T - 2):
            h, x, y, seen, s, ok = first, sx, sy, {(sx, sy)}, 0.0, True
            for k, t in enumerate((0,) + turns):
                h = (h + t) % 8
                nx, ny = x + MOVES[h, 0], y + MOVES[h, 1]
                if not (0 <= nx < lx and 0 <= ny < ly) or not grid.move_ok[h, x, y]:
                    ok = False
                    break
                for o in others:
                    a0, a1 = grid.unflat(np.array([o[k], o[k + 1]]))
                    if tuple(a1) == (nx, ny) or closest_approach(np.array([x, y]), np.array([nx, ny]), a0, a1) \
                            < MIN_SEPARATION_CELLS - 1e-9:
                        ok = False
                if not ok:
                    break
                x, y = nx, ny
                c = x * ly + y
                s += rep[c] if (x, y) in seen else val[c]
                seen.add((x, y))
            if ok and (vehicle.end is None or (x, y) == tuple(vehicle.end)):
                best = max(best, s)
    return best


def _score(grid, cells, val, rep):
    seen, s = {int(cells[0])}, 0.0
    for c in cells[1:]:
        s += rep[c] if int(c) in seen else val[c]
        seen.add(int(c))
    return s


def _small(seed, ends=False):
    rng = np.random.default_rng(seed)
    target = rng.random((7, 6)) ** 3 + 1e-3
    vehicles = ((1, (15.0, 15.0), (45.0, 35.0) if ends else None, None), (2, (55.0, 45.0), None, 180.0))
    return make_scenario(target, steps=7, vehicles=vehicles)


@pytest.mark.parametrize("seed,ends,rep_factor", [(1, False, 1.0), (2, True, 1.0), (3, False, 0.0), (4, True, 0.05)])
def test_label_dp_against_brute_force(seed, ends, rep_factor):
    """With repeats paying in full the label DP is the exact Viterbi; with diminishing repeats it never
    claims more than the optimum and its path scores what it should (one label per state)."""
    grid = Grid.from_scenario(_small(seed, ends))
    T = grid.scenario.flight.steps
    val = np.random.default_rng(seed).random(grid.n)
    rep = val * rep_factor
    other = label_path(grid, val, rep, grid.vehicles[1], T, [])
    assert other is not None
    cells = label_path(grid, val, rep, grid.vehicles[0], T, [other])
    assert cells is not None and len(cells) == T
    got = _score(grid, cells, val, rep)
    want = _brute(grid, val, rep, grid.vehicles[0], T, [other])
    if rep_factor == 1.0:
        assert got == pytest.approx(want, rel=1e-12)
    else:
        assert got <= want + 1e-12
        assert got >= 0.8 * want
    # the path obeys the rules the brute force checks: replaying it scores the same under them
    paths = [grid.unflat(cells), grid.unflat(other)]
    assert not check_plan(_plan(grid, paths), grid, check_payoff=False)


def _plan(grid, paths):
    vps = tuple(VehiclePath(v.id, p, headings_from_cells(p, v.start_heading_deg)) for v, p in zip(grid.vehicles, paths))
    pay = payoff_of_paths(grid, paths)
    ideal = ideal_payoff(grid, len(paths[0]))
    return Plan(scenario="t", method="test", steps=len(paths[0]), vehicles=vps, payoff=pay, ideal_payoff=ideal,
                efficiency=pay / ideal, runtime_s=0.0, flyable=True, extra={})


@pytest.mark.timeout(60)
def test_construct_and_descent_valid_never_worse():
    """Sequential construction and coordinate descent give contract-valid plans (ends, start headings,
    separation) and descent never lowers the payoff."""
    sc = generate_scenario(5, cells=24, vehicles=3, steps=80, ends=True, headings=True)
    grid = Grid.from_scenario(sc)
    T = 80
    built = label_construct(grid, grid.vehicles, T)
    assert built is not None
    assert not check_plan(_plan(grid, built), grid)
    base = make_plan(sc, method="gmm-rhc", steps=T, grid=grid, bound=False)
    paths = [vp.cells for vp in base.vehicles]
    ld = LabelDescent(rounds=2)
    out = ld.improve(grid, paths)
    assert payoff_of_paths(grid, out) >= base.payoff - 1e-12
    assert ld.gain_ == pytest.approx(payoff_of_paths(grid, out) - base.payoff, abs=1e-12)
    assert not check_plan(_plan(grid, out), grid)


@pytest.mark.timeout(60)
def test_best_uses_label_dp_and_beats_gmm_rhc():
    """The default planner reports the label DP stages, is valid (make_plan re-checks) and at least as
    good as the paper's method on the same scenario and seed."""
    sc = generate_scenario(3, cells=30, vehicles=3, steps=60)
    grid = Grid.from_scenario(sc)
    best = make_plan(sc, method="best", steps=60, grid=grid, bound=False)
    paper = make_plan(sc, method="gmm-rhc", steps=60, grid=grid, bound=False)
    info = best.extra["best"]
    assert info["source"] == "variant" or info["source"].removeprefix("construct-") in info["construct_payoffs"]
    assert {"forward", "reverse"} <= set(info["construct_payoffs"])
    assert best.payoff >= paper.payoff


@pytest.mark.timeout(60)
def test_wide_looks_keep_window_pipeline():
    """Looks wider than a cell: no label stage (it never won there), the plan is still valid and at
    least as good as the paper's."""
    sc = generate_scenario(4, cells=20, vehicles=2, steps=40).with_sensor(fov_radius_m=100.0)
    grid = Grid.from_scenario(sc)
    assert not grid.single_cell_looks
    best = make_plan(sc, method="best", steps=40, grid=grid, bound=False)
    paper = make_plan(sc, method="gmm-rhc", steps=40, grid=grid, bound=False)
    assert best.extra["best"]["source"] == "variant" and best.extra["best"]["construct_payoffs"] == {}
    assert best.payoff >= paper.payoff


@pytest.mark.parametrize("nv, T, cells, single, variants, label_rounds, constructs, windows, n_rules", [
    (3, 100, 2500, True, 5, 2, ("forward", "reverse", "rot1"), B.WINDOWS, 0),        # the full pipeline
    (3, 500, 2500, True, 1, 0, ("forward", "reverse"), B.WINDOWS, 1),                # > FEW_VARIANTS_LOOKS
    (3, 100, 2500, False, 5, 0, (), B.WINDOWS * 2, 2),                               # wide looks
    (1, 100, 2500, True, 5, 2, ("forward",), B.WINDOWS, 0),                          # one order for one UAV
    (5, 1000, 10000, True, 5, 0, (), B.WINDOWS * 2, 2),                              # > LABEL_MAX_WORK
    (10, 1000, 10000, True, 1, 0, (), B.LARGE_WINDOWS, 3),                           # > LARGE_LOOKS
    (20, 2000, 40000, True, 1, 0, (), (), 4),                                        # > HUGE_LOOKS
])
def test_pipeline_follows_the_problem_size(nv, T, cells, single, variants, label_rounds, constructs, windows,
                                           n_rules):
    pipe = B.choose_pipeline(nv, T, cells, single)
    assert pipe.variants == B.VARIANTS[:variants] and pipe.label_rounds == label_rounds
    assert pipe.constructs == constructs and pipe.windows == windows and len(pipe.rules) == n_rules
    assert pipe.label_dp == bool(label_rounds or constructs)


def test_pipeline_keeps_asked_for_stages_and_is_in_the_plan():
    assert B.choose_pipeline(3, 100, 2500, windows=()).windows == ()                  # no doubling of none
    assert B.choose_pipeline(3, 100, 2500, label_rounds=0, constructs=()).windows == B.WINDOWS * 2
    assert B.choose_pipeline(10, 1000, 10000, windows=()).windows == ()
    sc = generate_scenario(3, cells=20, vehicles=2, steps=40)
    plan = make_plan(sc, method="best", steps=40, bound=False)
    got = plan.extra["best_pipeline"]
    want = B.choose_pipeline(2, 40, 400).to_dict()
    assert got == want and got["label_rounds"] == 2 and got["windows"] == [list(w) for w in B.WINDOWS]
    assert Plan.from_dict(plan.to_dict()).extra["best_pipeline"] == want      # survives the plan JSON
