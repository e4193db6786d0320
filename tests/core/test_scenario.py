"""Scenario loader: the contract's fields and one clear error per bad field."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from missionplan.core.errors import ScenarioError
from missionplan.core.scenario import load_scenario


def test_example_scenarios_load(scenario_path):
    for name in ["paper-scenario-1", "paper-scenario-2", "random-1", "random-2", "random-3"]:
        s = load_scenario(scenario_path(name))
        assert s.area.cells == (50, 50)
        assert s.target.shape == (50, 50)
        assert abs(s.target.sum() - 1.0) < 1e-12
        assert len(s.vehicles) == 3
    s = load_scenario(scenario_path("paper-scenario-1"))
    assert s.vehicles[0].end_m == (1000.0, 2200.0)
    assert s.step_s == 5.0
    assert s.area.cell_of((200.0, 200.0)) == (4, 4)
    assert s.area.cell_of((2500.0, 2500.0)) == (49, 49)  # on the boundary: clamped (spec)


def _copy(tmp_path: Path, scenario_path, edit) -> Path:
    src = scenario_path("paper-scenario-1")
    shutil.copy(src.with_name("paper-scenario-1-map.npy"), tmp_path / "paper-scenario-1-map.npy")
    text = edit(src.read_text())
    out = tmp_path / "s.toml"
    out.write_text(text)
    return out


@pytest.mark.parametrize(
    "edit, field, words",
    [
        (lambda t: t.replace("cell_size_m = 50.0", "cell_size_m = -5.0"), "area.cell_size_m", ">"),
        (lambda t: t.replace("steps = 500", 'steps = "many"'), "flight.steps", "number"),
        (lambda t: t.replace("detection_probability = 0.95", "detection_probability = 1.5"),
         "sensor.detection_probability", "<= 1"),
        (lambda t: t.replace("start_m = [800.0, 100.0]", "start_m = [310.0, 380.0]"), "vehicles[1].start_m",
         "no-fly"),
        (lambda t: t.replace("start_m = [800.0, 100.0]", "start_m = [9000.0, 100.0]"), "vehicles[1].start_m",
         "outside"),
        (lambda t: t.replace("id = 2", "id = 1"), "vehicles[1].id", "duplicate"),
        (lambda t: t.replace('shape = "cylinder"', 'shape = "pyramid"', 1), "buildings[3].shape", "cylinder"),
        (lambda t: t.replace("[sensor]", "[sensorx]"), "sensorx", "did you mean 'sensor'"),
        (lambda t: t.replace('map = "paper-scenario-1-map.npy"', 'map = "nope.npy"'), "target.map", "not found"),
        (lambda t: t.replace("[area]", "[area"), None, "TOML"),
    ],
)
def test_bad_fields_are_named(tmp_path, scenario_path, edit, field, words):
    path = _copy(tmp_path, scenario_path, edit)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert msg.startswith(str(path))
    if field:
        assert err.value.field == field, msg
    assert words in msg


@pytest.mark.parametrize(
    "arr, words",
    [
        (np.full((50, 50), np.nan), "non-finite"),
        (-np.ones((50, 50)), "negative"),
        (np.zeros((50, 50)), "all zero"),
        (np.ones((40, 50)), "shape"),
    ],
)
def test_bad_maps(tmp_path, scenario_path, arr, words):
    path = _copy(tmp_path, scenario_path, lambda t: t)
    np.save(tmp_path / "paper-scenario-1-map.npy", arr)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert err.value.field == "target.map"
    assert words in str(err.value)
