"""The scenario reader's extensions for real searches (docs/formats.md), each bad field named."""

from __future__ import annotations

import numpy as np
import pytest

from missionplan.core.errors import ScenarioError
from missionplan.core.scenario import parse_scenario


def _doc(**extra):
    doc = {"name": "x", "area": {"origin": {"lat": -35.27, "lon": 149.16, "alt_amsl_m": 580.0}, "cell_size_m": 25.0,
                                 "cells": [10, 10]},
           "target": {"map": "m.npy"}, "sensor": {"detection_probability": 0.9, "fov_radius_m": 25.0},
           "flight": {"altitude_m": 60.0, "steps": 20, "speed_m_s": 10.0},
           "vehicles": [{"id": 1, "start_m": [12.5, 12.5]}]}
    for k, v in extra.items():
        if k == "area":
            doc["area"].update(v)
        else:
            doc[k] = v
    return doc


def _parse(tmp_path, doc, mask=None):
    np.save(tmp_path / "m.npy", np.ones((10, 10)))
    if mask is not None:
        np.save(tmp_path / "mask.npy", mask)
    return parse_scenario(doc, path=tmp_path / "s.toml")


def test_polygon_buildings_read_counter_clockwise_with_their_centroid(tmp_path):
    cw = [[100, 100], [100, 150], [150, 150], [150, 100]]
    sc = _parse(tmp_path, _doc(buildings=[{"shape": "polygon", "vertices_m": cw + [cw[0]], "height_m": 12}]))
    b = sc.buildings[0]
    assert b.vertices_m == ((150.0, 100.0), (150.0, 150.0), (100.0, 150.0), (100.0, 100.0))  # CCW, open
    assert b.center_m == pytest.approx((125.0, 125.0)) and not sc.tall(b)


def test_launch_and_land_are_read(tmp_path):
    doc = _doc()
    doc["vehicles"][0].update(launch={"lat": -35.28, "lon": 149.15}, land={"lat": -35.281, "lon": 149.151})
    v = _parse(tmp_path, doc).vehicles[0]
    assert v.launch == (-35.28, 149.15) and v.land == (-35.281, 149.151)


def test_the_mask_zeroes_the_map_outside(tmp_path):
    mask = np.zeros((10, 10), dtype=bool)
    mask[:5] = True
    sc = _parse(tmp_path, _doc(area={"mask": "mask.npy"}), mask)
    assert sc.target[5:].sum() == 0 and sc.target[:5].sum() == pytest.approx(1.0)


@pytest.mark.parametrize("extra, mask, field, words", [
    ({"buildings": [{"shape": "polygon", "vertices_m": [[0, 0], [10, 0]], "height_m": 5}]}, None,
     "buildings[0].vertices_m", "at least 3"),
    ({"buildings": [{"shape": "polygon", "vertices_m": [[0, 0], [10, 10], [10, 0], [0, 10]], "height_m": 5}]}, None,
     "buildings[0].vertices_m", "not a simple polygon"),
    ({"buildings": [{"shape": "pyramid", "center_m": [1, 1], "height_m": 5}]}, None, "buildings[0].shape", "polygon"),
    ({"nofly": [{"radius_m": 10.0}]}, None, "nofly[0]", "needs vertices_m, or center_m and radius_m"),
    ({"nofly": [{"center_m": [50, 50], "radius_m": 10.0, "floor_m": 50, "ceiling_m": 40}]}, None,
     "nofly[0].ceiling_m", "above floor_m"),
    ({"nofly": [{"center_m": [12.5, 12.5], "radius_m": 20.0}]}, None, "vehicles[0].start_m", "nofly[0]"),
    ({"area": {"mask": "mask.npy"}}, np.ones((9, 10), dtype=bool), "area.mask", "shape (9, 10)"),
    ({"area": {"mask": "mask.npy"}}, np.ones((10, 10)), "area.mask", "bool"),
    ({"area": {"mask": "mask.npy"}}, np.eye(10, dtype=bool)[::-1], "vehicles[0].start_m", "outside the search area"),
    ({"area": {"boundary": [[[149.16, -35.27], [149.17, -35.27], [149.17, -35.26]]]}}, None, "area.boundary",
     "needs [area] mask"),
    ({"area": {"mask": "mask.npy", "boundary": [[[-35.27, 149.16], [-35.27, 149.17], [-35.26, 149.17]]]}},
     np.ones((10, 10), dtype=bool), "area.boundary[0][0]", "not a [lon, lat] pair"),
    ({"terrain": {"dem": "dem.tif"}}, None, "terrain", "not supported"),
])
def test_bad_extension_fields_are_named(tmp_path, extra, mask, field, words):
    with pytest.raises(ScenarioError) as err:
        _parse(tmp_path, _doc(**extra), mask)
    assert err.value.field == field, str(err.value)
    assert words in str(err.value)
