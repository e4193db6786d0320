"""The fingerprint check's comparison (tools/plan_fingerprint.py --check): plans exactly, bounds to a relative tolerance (issue 15)."""

from __future__ import annotations

from helpers import plan_fingerprints as fp


def _bound(ub, deadline=None):
    return {"deadline_bound": deadline, "ideal_payoff": 0.9, "release_bound": ub, "upper_bound": ub}


def test_plans_compare_exactly_bounds_to_a_tolerance():
    ref = {"ALL": "x", "a/gmm-rhc/100": "0123", "a/bound/100": _bound(0.5, 0.6)}
    near = {"ALL": "y", "a/gmm-rhc/100": "0123", "a/bound/100": _bound(0.5 * (1 + 1e-12), 0.6)}
    assert fp.compare(ref, near) == ([], [], 2)
    far = dict(near, **{"a/bound/100": _bound(0.5 * (1 + 1e-6), 0.6)})
    assert fp.compare(ref, far)[0] == ["a/bound/100"]
    assert fp.compare(ref, dict(near, **{"a/gmm-rhc/100": "0124"}))[0] == ["a/gmm-rhc/100"]
    assert fp.compare(ref, dict(near, **{"a/bound/100": _bound(0.5)}))[0] == ["a/bound/100"]   # None vs a number
    assert fp.compare(ref, dict(near, **{"b/best/100": "9"})) == ([], ["b/best/100"], 2)
