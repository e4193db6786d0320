"""Bad input gets one clear line naming file and field, exit code 2, no traceback; nothing is lost (issue 8.5)."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from missionplan.core.errors import InputError, ScenarioError
from missionplan.core.fileio import atomic_write_json, atomic_write_text
from missionplan.core.scenario import load_scenario, parse_scenario
from helpers.paths import ROOT

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "missionplan", *args], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def assert_clear_error(proc: subprocess.CompletedProcess, *words: str) -> None:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture
def scen_dir(tmp_path, scenario_path) -> Path:
    src = scenario_path("paper-scenario-1")
    shutil.copy(src, tmp_path / "s.toml")
    shutil.copy(src.with_name("paper-scenario-1-map.npy"), tmp_path / "paper-scenario-1-map.npy")
    return tmp_path


def edit(path: Path, old: str, new: str) -> Path:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("steps = 500", "steps = 20", "vehicles[0].end_m"),  # T too short to reach the end
        ("start_m = [200.0, 200.0]", "start_m = [300.0, 372.0]", "vehicles[0].start_m"),  # in a no-fly zone
        ("start_m = [200.0, 200.0]", "start_m = [-10.0, 200.0]", "vehicles[0].start_m"),  # out of the grid
        ("end_m = [1000.0, 2200.0]", "end_m = [1059.7, 1056.9]", "vehicles[0].end_m"),  # end inside a tall building
        ("cells = [50, 50]", "cells = [50]", "area.cells"),
        ("speed_m_s = 10.0", "speed_m_s = nan", "flight.speed_m_s"),
        ("fov_radius_m = 50.0", "fov_radius_m = -1.0", "sensor.fov_radius_m"),
        ("[[vehicles]]", "[[vehicle]]", "vehicles"),
    ],
)
def test_plan_rejects_bad_scenarios(scen_dir, old, new, field):
    path = edit(scen_dir / "s.toml", old, new)
    proc = cli("plan", str(path), "-o", str(scen_dir / "p.json"))
    assert_clear_error(proc, str(path), field)
    assert not (scen_dir / "p.json").exists()


@pytest.mark.parametrize("kind", ["truncated", "binary", "empty", "wrong-type"])
def test_plan_rejects_broken_files(scen_dir, kind):
    path = scen_dir / "s.toml"
    text = path.read_text()
    if kind == "truncated":
        path.write_text(text[: len(text) // 3].rsplit("=", 1)[0] + "= [")
    elif kind == "binary":
        path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    elif kind == "empty":
        path.write_text("")
    else:
        path.write_text(text.replace('name = "paper-scenario-1"', "name = 5"))
    proc = cli("plan", str(path), "-o", str(scen_dir / "p.json"))
    assert_clear_error(proc, str(path))


@pytest.mark.parametrize("arr", [np.full((50, 50), np.nan), -np.ones((50, 50)), np.zeros((50, 50)),
                                 np.zeros((0, 0)), np.array(["a", "b"])])
def test_plan_rejects_bad_maps(scen_dir, arr):
    np.save(scen_dir / "paper-scenario-1-map.npy", arr)
    proc = cli("plan", str(scen_dir / "s.toml"), "-o", str(scen_dir / "p.json"))
    assert_clear_error(proc, "target.map")


@pytest.mark.parametrize("doc, field", [
    ('{"steps": 5', None),
    ("[1, 2]", None),
    ('{"steps": 3, "vehicles": [{"id": 1, "cells": [[0, 0], [0, 1]]}], "payoff": 0, "ideal_payoff": 1, '
     '"efficiency": 0, "runtime_s": 0}', "vehicles[0].cells"),
    ('{"steps": 2, "vehicles": [{"id": 1, "cells": [[0, 0], [0, 1]]}], "payoff": "x", "ideal_payoff": 1, '
     '"efficiency": 0, "runtime_s": 0}', "payoff"),
])
def test_export_rejects_bad_plans(scen_dir, doc, field):
    plan = scen_dir / "plan.json"
    plan.write_text(doc)
    proc = cli("export", str(plan), "--scenario", str(scen_dir / "s.toml"), "-o", str(scen_dir / "out"))
    assert_clear_error(proc, str(plan), *([field] if field else []))


def test_upload_rejects_a_folder_that_is_no_mission_set(tmp_path):
    proc = cli("upload", str(tmp_path), "--connect", "1=udpout:127.0.0.1:9")
    assert_clear_error(proc, "missions.json")


# ------------------------------------------------------------------ fuzzing the loader

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                     st.text(max_size=8))
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                          st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                       max_leaves=12)


@pytest.fixture(scope="module")
def good_doc(scenario_path=None):
    root = ROOT / "missions" / "paper-scenario-1.toml"
    return root, tomllib.loads(root.read_text())


def _mutate(doc: dict, path: list, value) -> dict:
    out = json.loads(json.dumps(doc))
    node = out
    for key in path[:-1]:
        if isinstance(node, dict) and key in node:
            node = node[key]
        elif isinstance(node, list) and isinstance(key, int) and key < len(node):
            node = node[key]
        else:
            return out
    last = path[-1]
    if isinstance(node, dict):
        node[last] = value
    elif isinstance(node, list) and isinstance(last, int) and last < len(node):
        node[last] = value
    return out


_paths = st.sampled_from([
    ["name"], ["seed"], ["area"], ["area", "origin"], ["area", "origin", "lat"], ["area", "cell_size_m"],
    ["area", "cells"], ["area", "cells", 0], ["target"], ["target", "map"], ["sensor", "detection_probability"],
    ["sensor", "fov_radius_m"], ["flight", "altitude_m"], ["flight", "steps"], ["flight", "speed_m_s"],
    ["buildings"], ["buildings", 0], ["buildings", 0, "shape"], ["buildings", 0, "size_m"], ["buildings", 3, "radius_m"],
    ["vehicles"], ["vehicles", 0], ["vehicles", 0, "id"], ["vehicles", 1, "start_m"], ["vehicles", 2, "end_m"],
    ["vehicles", 0, "start_heading_deg"], ["planner"], ["planner", "horizon"], ["planner", "weights"],
])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(path=_paths, value=_values)
def test_fuzzed_scenarios_raise_only_scenario_errors(good_doc, path, value):
    root, doc = good_doc
    bad = _mutate(doc, path, value)
    try:
        scen = parse_scenario(bad, root)
    except ScenarioError as err:
        assert str(root) in str(err)
        assert err.field or err.message
    else:
        assert scen.target.shape == scen.area.cells
        assert math.isclose(float(scen.target.sum()), 1.0)


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_as_scenario(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fz") / "x.toml"
    path.write_bytes(data)
    with pytest.raises(ScenarioError):
        load_scenario(path)


# ------------------------------------------------------------------ nothing lost on interruption


def test_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "plan.json"
    atomic_write_json(target, {"old": True})

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(target, "x" * 100000)
    monkeypatch.undo()
    assert json.loads(target.read_text()) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["plan.json"]  # no temp file left behind


def test_interrupted_plan_run_leaves_old_plan(scen_dir):
    out = scen_dir / "p.json"
    out.write_text('{"old": true}')
    proc = subprocess.Popen([sys.executable, "-m", "missionplan", "plan", str(scen_dir / "s.toml"), "-o", str(out),
                             "--plot", str(scen_dir / "p.png")], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    import signal
    import time

    time.sleep(1.0)  # interrupt while importing / planning
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    text = out.read_text()
    assert text == '{"old": true}' or json.loads(text)["steps"] == 500  # old file, or the whole new one
    assert not [p for p in scen_dir.iterdir() if p.name.endswith(".tmp")]


def test_input_error_format():
    err = InputError("a.toml", "vehicles[2].start_m", "inside no-fly zone")
    assert str(err) == "a.toml: vehicles[2].start_m: inside no-fly zone"


def test_export_refuses_to_replace_a_folder_with_other_files(scen_dir):
    plan = scen_dir / "p.json"
    assert cli("plan", str(scen_dir / "s.toml"), "-o", str(plan), "--method", "zamboni", "--steps", "120",
               "-q").returncode == 0
    out = scen_dir / "out"
    assert cli("export", str(plan), "--scenario", str(scen_dir / "s.toml"), "-o", str(out)).returncode == 0
    first = sorted(p.name for p in out.iterdir())
    # re-export over an earlier set: replaced whole, nothing left over
    assert cli("export", str(plan), "--scenario", str(scen_dir / "s.toml"), "-o", str(out)).returncode == 0
    assert sorted(p.name for p in out.iterdir()) == first
    (out / "notes.txt").write_text("mine")
    proc = cli("export", str(plan), "--scenario", str(scen_dir / "s.toml"), "-o", str(out))
    assert_clear_error(proc, str(out), "notes.txt")
    assert (out / "notes.txt").read_text() == "mine"
    assert not [p for p in scen_dir.iterdir() if p.name.startswith(".out.")]
