"""The grid honours the contract's extensions for real searches (docs/formats.md): polygon buildings
exactly as the other shapes (occupancy, Eq. 3 occlusion, clipped moves), [[nofly]] zones, the area
mask and boundary."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely

from missionplan.core.scenario import Building, NoFlyZone, parse_scenario
from missionplan.planning.make import make_plan
from missionplan.world.geodesy import LocalFrame
from missionplan.world.grid import Grid


def _as_polygons(sc):
    """The same scenario with every cuboid written as the polygon of its corners."""
    return replace(sc, buildings=tuple(
        Building("polygon", b.center_m, b.height_m, vertices_m=tuple(map(tuple, b.polygon_m())))
        if b.shape == "cuboid" else b for b in sc.buildings))


@pytest.mark.parametrize("name", ["paper-scenario-1", "random-1", "random-3"])
def test_a_polygon_building_is_exactly_its_cuboid(scenario_path, name):
    from missionplan.core.scenario import load_scenario

    sc = load_scenario(scenario_path(name)).with_sensor(fov_radius_m=160.0)  # looks 3 cells wide: occlusion counts
    assert sum(b.shape == "cuboid" for b in sc.buildings) >= 4
    a, b = Grid.from_scenario(sc), Grid.from_scenario(_as_polygons(sc))
    for name in ("nofly", "low", "detect", "footprints", "move_ok"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def _field(cells=20, cell=25.0, **extra):
    doc = {"name": "f", "area": {"origin": {"lat": -35.27, "lon": 149.16, "alt_amsl_m": 580.0}, "cell_size_m": cell,
                                 "cells": [cells, cells]},
           "target": {"map": "m.npy"}, "sensor": {"detection_probability": 0.9, "fov_radius_m": 60.0},
           "flight": {"altitude_m": 60.0, "steps": 30, "speed_m_s": 10.0},
           "vehicles": [{"id": 1, "start_m": [12.5, 12.5]}], **extra}
    return doc


def test_nofly_zones_block_cells_and_moves_unless_the_flight_passes_below_or_above():
    zones = [{"vertices_m": [[200, 200], [300, 200], [300, 300], [200, 300]], "name": "heliport"},
             {"center_m": [100.0, 400.0], "radius_m": 40.0},
             {"center_m": [400.0, 100.0], "radius_m": 40.0, "ceiling_m": 45.0},
             {"center_m": [400.0, 400.0], "radius_m": 40.0, "floor_m": 120.0}]
    sc = parse_scenario(_field(nofly=zones), base_dir=".", target=np.ones((20, 20)))
    g = Grid.from_scenario(sc)
    assert [z.blocks(60.0) for z in sc.nofly] == [True, True, False, False]
    assert g.nofly[sc.area.cell_of((250, 250))] and g.nofly[sc.area.cell_of((100, 400))]
    assert not g.nofly[sc.area.cell_of((400, 100))] and not g.nofly[sc.area.cell_of((400, 400))]
    assert (g.detect > 0).all()  # no building anywhere: every cell can be seen, zones included
    # a move whose straight flight clips the circle between two free cell centres is not admissible
    circle = sc.nofly[1]
    ix, iy = np.meshgrid(np.arange(20), np.arange(20), indexing="ij")
    from missionplan.core.plan import MOVES

    for h, (dx, dy) in enumerate(MOVES):
        x0, y0 = (ix + 0.5) * 25.0, (iy + 0.5) * 25.0
        hits = circle.segment_hits(x0, y0, x0 + dx * 25.0, y0 + dy * 25.0)
        assert not (g.move_ok[h] & hits).any()


def test_polygon_buildings_low_ones_hide_cells_behind_them():
    wall = {"shape": "polygon", "vertices_m": [[240, 100], [260, 100], [260, 400], [240, 400]], "height_m": 40.0}
    sc = parse_scenario(_field(buildings=[wall]), base_dir=".", target=np.ones((20, 20)))
    g = Grid.from_scenario(sc)
    src = sc.area.cell_of((237.5, 250.0))
    behind = g.flat(np.array(sc.area.cell_of((262.5, 250.0))))
    near = g.flat(np.array(sc.area.cell_of((212.5, 250.0))))
    fp = g.footprints[g.flat(np.array(src))]
    assert near in fp and behind not in fp  # the 40 m wall blocks the line of sight from 60 m to its far side


def test_the_mask_zeroes_p_and_keeps_the_plan_inside(tmp_path):
    mask = np.zeros((20, 20), dtype=bool)
    mask[2:15, 3:18] = True
    np.save(tmp_path / "mask.npy", mask)
    np.save(tmp_path / "m.npy", np.ones((20, 20)))
    doc = _field()
    doc["area"]["mask"] = "mask.npy"
    doc["vehicles"] = [{"id": 1, "start_m": [112.5, 112.5]}, {"id": 2, "start_m": [212.5, 212.5]}]
    sc = parse_scenario(doc, path=tmp_path / "s.toml")
    assert sc.target[~mask].sum() == 0 and sc.target.sum() == pytest.approx(1.0)
    assert np.allclose(sc.target[mask], 1.0 / mask.sum())
    g = Grid.from_scenario(sc)
    assert np.array_equal(g.nofly, ~mask)
    for method in ("gmm-rhc", "best"):
        plan = make_plan(sc, method=method, steps=30)
        cells = np.concatenate([v.cells for v in plan.vehicles])
        assert mask[cells[:, 0], cells[:, 1]].all(), method


def test_moves_stay_inside_the_boundary_at_a_concave_corner(tmp_path):
    # an L-shaped area: a diagonal between two inside cell centres across the inner corner leaves it
    origin = {"lat": -35.27, "lon": 149.16, "alt_amsl_m": 580.0}
    from missionplan.core.scenario import Origin

    frame = LocalFrame(Origin(**origin))
    ring_m = np.array([[0, 0], [500, 0], [500, 270], [270, 270], [270, 500], [0, 500]], dtype=float)
    lat, lon = frame.to_geodetic(ring_m[:, 0], ring_m[:, 1])
    poly = shapely.Polygon(ring_m)
    ix, iy = np.meshgrid(np.arange(20), np.arange(20), indexing="ij")
    mask = shapely.intersects_xy(poly, (ix + 0.5) * 25.0, (iy + 0.5) * 25.0)
    np.save(tmp_path / "mask.npy", mask)
    np.save(tmp_path / "m.npy", np.ones((20, 20)))
    doc = _field()
    doc["area"].update(mask="mask.npy", boundary=[[[float(a), float(b)] for a, b in zip(lon, lat)]])
    sc = parse_scenario(doc, path=tmp_path / "s.toml")
    g = Grid.from_scenario(sc)
    a = sc.area.cell_of((287.5, 262.5))   # inside, below the notch
    b = sc.area.cell_of((262.5, 287.5))   # inside, left of the notch
    assert mask[a] and mask[b]
    from missionplan.core.plan import heading_index

    h = int(heading_index(np.array([b[0] - a[0], b[1] - a[1]])))
    assert not g.move_ok[h, a[0], a[1]]  # the diagonal a -> b cuts across the notch's corner at (270, 270)
    # without the boundary the same move is fine: only the boundary forbids it
    g2 = Grid.from_scenario(replace(sc, area=replace(sc.area, boundary=None)))
    assert g2.move_ok[h, a[0], a[1]]


def test_nofly_zone_objects_answer_like_buildings():
    z = NoFlyZone("polygon", vertices_m=((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)))
    assert z.contains(np.array([5.0, 10.0, 11.0]), np.array([5.0, 5.0, 5.0])).tolist() == [True, True, False]
    assert z.segment_hits(-5.0, 5.0, 20.0, 5.0) and not z.segment_hits(-5.0, 15.0, 20.0, 15.0)
    assert z.bounds_m == (0.0, 0.0, 10.0, 10.0) and z.blocks(60.0)
