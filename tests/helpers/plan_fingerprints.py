"""How ``tools/plan_fingerprint.py --check`` compares fingerprints: plans exactly, bounds to a tolerance.

Plans are hashed (a planner change must leave them bit-identical); a certified bound is a set of
floats that another numpy / scipy build may round differently in the last bits, so its numbers are
compared with a relative tolerance.
"""

from __future__ import annotations

import math

BOUND_RTOL = 1e-9


def same_entry(ref, new, rtol: float = BOUND_RTOL) -> bool:
    """A plan hash equal, or a bound's numbers within ``rtol`` (and the same names, None where None)."""
    if isinstance(ref, str) or isinstance(new, str):
        return ref == new
    if set(ref) != set(new):
        return False
    for name, a in ref.items():
        b = new[name]
        if a is None or b is None:
            if a is not b:
                return False
        elif not math.isclose(a, b, rel_tol=rtol, abs_tol=0.0):
            return False
    return True


def compare(ref: dict, new: dict, rtol: float = BOUND_RTOL) -> tuple[list[str], list[str], int]:
    """(changed keys, keys missing from the reference, number of entries compared); "ALL" is skipped
    (a summary of the plans' entries, each compared on its own)."""
    keys = [k for k in new if k != "ALL"]
    changed = [k for k in keys if k in ref and not same_entry(ref[k], new[k], rtol)]
    missing = [k for k in keys if k not in ref]
    return changed, missing, len(keys) - len(missing)
