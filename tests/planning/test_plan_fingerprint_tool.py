"""tools/plan_fingerprint.py's comparison: plans exactly, bounds to a relative tolerance (issue 15)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[2] / "tools" / "plan_fingerprint.py"


@pytest.fixture(scope="module")
def fp():
    spec = importlib.util.spec_from_file_location("plan_fingerprint", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _bound(ub, deadline=None):
    return {"deadline_bound": deadline, "ideal_payoff": 0.9, "release_bound": ub, "upper_bound": ub}


def test_plans_compare_exactly_bounds_to_a_tolerance(fp):
    ref = {"ALL": "x", "a/gmm-rhc/100": "0123", "a/bound/100": _bound(0.5, 0.6)}
    near = {"ALL": "y", "a/gmm-rhc/100": "0123", "a/bound/100": _bound(0.5 * (1 + 1e-12), 0.6)}
    assert fp.compare(ref, near) == ([], [], 2)
    far = dict(near, **{"a/bound/100": _bound(0.5 * (1 + 1e-6), 0.6)})
    assert fp.compare(ref, far)[0] == ["a/bound/100"]
    assert fp.compare(ref, dict(near, **{"a/gmm-rhc/100": "0124"}))[0] == ["a/gmm-rhc/100"]
    assert fp.compare(ref, dict(near, **{"a/bound/100": _bound(0.5)}))[0] == ["a/bound/100"]   # None vs a number
    assert fp.compare(ref, dict(near, **{"b/best/100": "9"})) == ([], ["b/best/100"], 2)


def test_check_exits_1_on_a_change(fp, tmp_path, monkeypatch, capsys):
    ref = {"ALL": "x", "a/gmm-rhc/100": "0123", "a/bound/100": _bound(0.5)}
    path = tmp_path / "ref.json"
    path.write_text(__import__("json").dumps(ref))
    monkeypatch.setattr(fp, "fingerprints", lambda *a, **k: dict(ref))
    assert fp.main(["--bound", "--check", str(path)]) == 0
    assert "IDENTICAL: 1 plans (exact) and 1 bounds" in capsys.readouterr().out
    monkeypatch.setattr(fp, "fingerprints", lambda *a, **k: dict(ref, **{"a/gmm-rhc/100": "0124"}))
    assert fp.main(["--bound", "--check", str(path)]) == 1
    out = capsys.readouterr().out
    assert "CHANGED a/gmm-rhc/100: 0123 -> 0124" in out and "CHANGED: 1 of 2 entries" in out
