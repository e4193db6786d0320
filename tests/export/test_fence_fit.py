"""Thousands of buildings must not become thousands of fence items (issue 16, Build 1): exclusion zones are
merged to what ArduPilot's fence storage holds, growing and never shrinking, clear of the flown paths."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from missionplan.core.scenario import load_scenario, parse_scenario
from missionplan.export.build import MissionBuilder, MissionOptions
from missionplan.export.fence import CLEARANCE_SLACK_M, FenceZone
from missionplan.export.fence_fit import fit_fence, fits, storage_of
from missionplan.planning.make import make_plan
from sitl.mavlink.ardupilot_profile import FENCE_STORAGE_BYTES, fence_max_items, fence_storage_bytes


def _square(cx, cy, half, inclusion=False, name=""):
    v = np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]])
    return FenceZone("polygon", inclusion, vertices_m=v, sources=(name,) if name else ())


def test_ardupilot_fence_storage_accounting():
    # AC_PolyFence_loader: 4-byte header, 1 type + 1 count + 8 per vertex per polygon, 13 per circle, 1 end byte
    assert fence_storage_bytes([4, 5], 2) == 4 + 1 + (2 + 32) + (2 + 40) + 26
    assert FENCE_STORAGE_BYTES["copter"] == 560 and fence_max_items(560) == 70


def test_many_zones_are_merged_to_fit_and_cover_what_they_replace():
    inc = _square(500, 500, 600, inclusion=True)
    zones = [_square(100 + 40 * i, 100 + 40 * j, 8, name=f"building[{10 * i + j}]") for i in range(10) for j in range(10)]
    out, warnings = fit_fence([inc] + zones, 560)
    assert fits(out, 560) and storage_of(out)[0] <= 560
    assert out[0] is inc
    cover = shapely.union_all([z.geometry() for z in out[1:]])
    for z in zones:  # never shrunk: every building's zone lies inside the merged zones
        assert cover.covers(z.geometry()), z.sources
    assert len(warnings) == 1 and "100 exclusion zones" in warnings[0] and "560-byte fence storage" in warnings[0]
    assert "never shrinking them" in warnings[0]


def test_merged_zones_stay_clear_of_the_paths():
    inc = _square(500, 500, 600, inclusion=True)
    zones = [_square(100 + 40 * i, 100 + 40 * j, 8, name=f"b{i}{j}") for i in range(10) for j in range(10)
             if i != 5]
    path = shapely.LineString([(300.0, -50.0), (300.0, 1050.0)])  # a path down the gap at x = 300
    keepout = path.buffer(CLEARANCE_SLACK_M)
    out, warnings = fit_fence([inc] + zones, 560, keepout)
    assert fits(out, 560)
    assert not any(z.geometry().intersects(keepout) for z in out[1:])
    covered = shapely.union_all([z.geometry() for z in out[1:]])
    dropped = [z for z in zones if not covered.covers(z.geometry())]
    if dropped:  # what does not fit is said, by name
        assert any("no exclusion fence for the" in w for w in warnings)
        assert all(any(z.sources[0] in w for w in warnings) for z in dropped[:8])


def test_a_fence_that_fits_is_left_alone(scenario_path):
    sc = load_scenario(scenario_path("paper-scenario-1"))
    plan = make_plan(sc, method="rhc", steps=80)
    b = MissionBuilder(MissionOptions()).build(plan, sc)
    assert fits(b.zones_, 560)
    out, warnings = fit_fence(b.zones_, 560)
    assert out is b.zones_ and warnings == []
    assert not [w for w in b.warnings_ if w.startswith("fence:")]


def test_an_export_with_eighty_tall_buildings_fits_the_copters_fence_storage(tmp_path):
    blds = [{"shape": "polygon", "height_m": 90.0,
             "vertices_m": [[x, y], [x + 14, y], [x + 14, y + 14], [x, y + 14]]}
            for x in np.arange(300.0, 700.0, 50.0) for y in np.arange(300.0, 800.0, 50.0)]
    doc = {"name": "town", "area": {"origin": {"lat": -35.27, "lon": 149.16, "alt_amsl_m": 580.0}, "cell_size_m": 25.0,
                                    "cells": [40, 40]},
           "target": {"map": "m.npy"}, "sensor": {"detection_probability": 0.9, "fov_radius_m": 25.0},
           "flight": {"altitude_m": 60.0, "steps": 120, "speed_m_s": 10.0}, "buildings": blds,
           "vehicles": [{"id": 1, "start_m": [112.5, 112.5]}, {"id": 2, "start_m": [887.5, 887.5]}]}
    np.save(tmp_path / "m.npy", np.ones((40, 40)))
    sc = parse_scenario(doc, path=tmp_path / "town.toml")
    plan = make_plan(sc, method="rhc", steps=120)
    b = MissionBuilder(MissionOptions(timing="arrival")).build(plan, sc)
    fence = b.missions_[0].fence
    assert len(fence) <= fence_max_items(560)
    assert storage_of(b.zones_)[0] <= 560
    merged = [w for w in b.warnings_ if w.startswith("fence: 80 exclusion zones")]
    assert len(merged) == 1, b.warnings_
    # the flown paths (home to start, the search, all legs) stay clear of every merged zone
    paths = [shapely.LineString(np.vstack([sc.vehicles[i].start_m, sc.area.cell_centre_m(v.cells)]))
             for i, v in enumerate(plan.vehicles)]
    for z in b.zones_[1:]:
        assert all(z.geometry().distance(p) >= CLEARANCE_SLACK_M - 1e-6 for p in paths)


@pytest.mark.parametrize("storage", [300, 1000])
def test_the_storage_option_is_honoured(storage):
    inc = _square(500, 500, 600, inclusion=True)
    zones = [_square(100 + 40 * i, 100 + 40 * j, 8, name=f"b{i}{j}") for i in range(6) for j in range(6)]
    out, _ = fit_fence([inc] + zones, storage)
    assert storage_of(out)[0] <= storage
