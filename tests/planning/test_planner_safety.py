"""Flight safety beyond the contract's cell-centre rules: no corner clipping, no swaps or crossings."""

from __future__ import annotations

import numpy as np

from missionplan.world.grid import Grid
from missionplan.core.plan import Plan, VehiclePath, headings_from_cells
from missionplan.planning.make import make_plan
from missionplan.core.scenario import Building, parse_scenario
from missionplan.planning.validate import check_plan


def _scenario(buildings, vehicles, cells=(12, 12), steps=40, fov=50.0):
    doc = {
        "name": "safety", "seed": 3,
        "area": {"origin": {"lat": -35.36, "lon": 149.16, "alt_amsl_m": 584.0}, "cell_size_m": 50.0,
                 "cells": list(cells)},
        "target": {"map": "inline"},
        "sensor": {"detection_probability": 0.9, "fov_radius_m": fov},
        "flight": {"altitude_m": 100.0, "steps": steps, "speed_m_s": 10.0},
        "buildings": buildings, "vehicles": vehicles,
    }
    target = np.ones(cells)
    target[cells[0] // 2:, cells[1] // 2:] += 5.0
    return parse_scenario(doc, "safety.toml", target=target)


def test_segment_hits_is_exact():
    wall = Building("cuboid", (100.0, 100.0), 150.0, size_m=(60.0, 4.0), yaw_deg=-45.0)
    # the diagonal from (75, 75) to (125, 125) crosses the wall's middle; the parallel one does not
    assert wall.segment_hits(75.0, 75.0, 125.0, 125.0)
    assert not wall.segment_hits(75.0, 125.0, 125.0, 175.0)
    assert not wall.contains(75.0, 75.0) and not wall.contains(125.0, 125.0)
    tower = Building("cylinder", (0.0, 0.0), 150.0, radius_m=10.0)
    assert tower.segment_hits(-30.0, 9.0, 30.0, 9.0) and not tower.segment_hits(-30.0, 11.0, 30.0, 11.0)


def test_diagonal_that_clips_a_tall_wall_is_not_a_move():
    # a thin tall wall between the centres of cells (1, 1) and (2, 2), touching neither centre
    wall = {"shape": "cuboid", "center_m": [100.0, 100.0], "size_m": [60.0, 4.0], "yaw_deg": -45.0,
            "height_m": 150.0}
    scen = _scenario([wall], [{"id": 1, "start_m": [75.0, 75.0]}])
    grid = Grid.from_scenario(scen)
    assert not grid.nofly[1, 1] and not grid.nofly[2, 2]
    assert not grid.move_ok[1, 1, 1]          # north-east from (1, 1) clips the wall
    assert grid.move_ok[0, 1, 1]              # east is clear
    plan = make_plan(scen, method="gmm-rhc", steps=40)
    assert check_plan(plan, grid) == []
    # a hand-made path through the wall is reported
    cells = np.array([[1, 1], [2, 2], [3, 3]])
    bad = Plan("safety", "hand", 3, (VehiclePath(1, cells, headings_from_cells(cells)),), 0, 0, 0, 0)
    errs = check_plan(bad, grid, check_payoff=False)
    assert any("clips a tall building" in e for e in errs), errs


def test_swaps_and_crossings_are_collisions():
    scen = _scenario([], [{"id": 1, "start_m": [75.0, 75.0]}, {"id": 2, "start_m": [125.0, 75.0]}])
    grid = Grid.from_scenario(scen)
    for a, b in [([[1, 1], [2, 2]], [[2, 1], [1, 2]]),      # diagonal crossing
                 ([[1, 1], [2, 1]], [[2, 1], [1, 1]])]:     # head-on swap
        a, b = np.array(a), np.array(b)
        plan = Plan("safety", "hand", 2, (VehiclePath(1, a, headings_from_cells(a)),
                                          VehiclePath(2, b, headings_from_cells(b))), 0, 0, 0, 0)
        errs = check_plan(plan, grid, check_payoff=False)
        assert any("closer than 0.8 cell" in e for e in errs), errs


def test_planners_never_swap_or_cross_on_crowded_maps():
    # six vehicles in a small grid: plenty of chances to swap, cross or cut in
    vehicles = [{"id": k + 1, "start_m": [25.0 + 50.0 * (2 * (k % 3)), 25.0 + 50.0 * (k // 3)]} for k in range(6)]
    scen = _scenario([], vehicles, cells=(12, 12), steps=60)
    for method in ("gmm-rhc", "best", "rhc", "hill-climbing", "random", "zamboni", "voronoi-rhc"):
        plan = make_plan(scen, method=method, steps=60, seed=1)
        assert check_plan(plan, scen) == [], method
