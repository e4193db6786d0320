#!/usr/bin/env python3
"""Plan fingerprints: a hash of the paths of a fixed set of plans (issue 9, speed work).

Every speed change of the planner's hot loops must leave the plans identical.
This script plans a fixed set (the example scenarios in missions/, generated
random maps seeds 1..6, a few with end points and start headings, a few with
looks wider than a cell) at T = 100/300/500 with the methods gmm-rhc, rhc,
voronoi-rhc and hill-climbing, and prints one SHA-256 prefix of the paths per
(scenario, method) and one over everything. It also hashes the certified
bound (``--bound``).

``tools/plan_fingerprints.json`` is the reference recorded before the speed work
of issue 9 (numpy 2.4, scikit-learn 1.9, this 2-core x86-64 machine); other
library versions may pick other k-means seeds, so on another set-up record a
reference with ``--save`` before changing the planner and ``--check`` after.

Usage::

    python tools/plan_fingerprint.py                       # print the table
    python tools/plan_fingerprint.py --save fp.json         # record
    python tools/plan_fingerprint.py --check fp.json        # compare; exit 1 on any change
    python tools/plan_fingerprint.py --quick                # a smaller set (T = 100/300, fewer maps)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missionplan.study.generate import generate_scenario  # noqa: E402
from missionplan.world.grid import Grid  # noqa: E402
from missionplan.planning.make import make_plan  # noqa: E402
from missionplan.core.scenario import load_scenario  # noqa: E402

METHODS = ("gmm-rhc", "rhc", "voronoi-rhc", "hill-climbing")
STEPS = (100, 300, 500)
MISSIONS = ("paper-scenario-1", "paper-scenario-2", "random-1", "random-2", "random-3")


def scenarios(quick: bool = False):
    """(label, Scenario) of the fixed set."""
    out = [(m, load_scenario(ROOT / "missions" / f"{m}.toml")) for m in MISSIONS]
    seeds = (1, 2, 3) if quick else (1, 2, 3, 4, 5, 6)
    out += [(f"gen-{s}", generate_scenario(s)) for s in seeds]
    out += [(f"gen-{s}-ends-headings", generate_scenario(s, ends=True, headings=True)) for s in (7, 8)]
    p2 = dict(out)["paper-scenario-2"]
    out += [("paper-scenario-2-fov100", p2.with_sensor(fov_radius_m=100.0)),
            ("gen-1-fov150", dict(out)["gen-1"].with_sensor(fov_radius_m=150.0))]
    return out


def path_hash(paths) -> str:
    """SHA-256 prefix of the paths' cells (int64, in vehicle order)."""
    h = hashlib.sha256()
    for p in paths:
        a = np.ascontiguousarray(np.asarray(p, dtype=np.int64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def fingerprints(quick: bool = False, bound: bool = False, methods=METHODS, steps=STEPS) -> dict:
    """{"label/method/T": hash} and the total under "ALL"; with ``bound`` also "label/bound/T"."""
    out = {}
    for label, sc in scenarios(quick):
        grid = Grid.from_scenario(sc)
        for T in steps:
            if quick and T == 500:
                continue
            for m in methods:
                plan = make_plan(sc, method=m, steps=T, grid=grid, bound=False)
                out[f"{label}/{m}/{T}"] = path_hash([vp.cells for vp in plan.vehicles])
            if bound:
                from missionplan.objective.bounds import certified_bound

                b = certified_bound(grid, T)
                out[f"{label}/bound/{T}"] = hashlib.sha256(repr(sorted(b.items())).encode()).hexdigest()[:16]
    total = hashlib.sha256(json.dumps(out, sort_keys=True).encode()).hexdigest()[:16]
    out["ALL"] = total
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--save", type=Path, help="write the fingerprints as JSON")
    ap.add_argument("--check", type=Path, help="compare with recorded fingerprints; exit 1 on a difference")
    ap.add_argument("--quick", action="store_true", help="fewer maps, T = 100/300 only")
    ap.add_argument("--bound", action="store_true", help="also hash the certified bound")
    ap.add_argument("--methods", default=",".join(METHODS))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    fp = fingerprints(args.quick, args.bound, tuple(args.methods.split(",")))
    for k, v in fp.items():
        print(f"{k:55s} {v}")
    print(f"# {len(fp) - 1} plans/bounds in {time.perf_counter() - t0:.1f} s")
    if args.save:
        args.save.write_text(json.dumps(fp, indent=1, sort_keys=True) + "\n")
    if args.check:
        ref = json.loads(args.check.read_text())
        bad = [k for k in fp if k != "ALL" and k in ref and ref[k] != fp[k]]
        missing = [k for k in fp if k != "ALL" and k not in ref]
        for k in bad:
            print(f"CHANGED {k}: {ref[k]} -> {fp[k]}")
        if missing:
            print(f"# {len(missing)} not in the reference (not compared)")
        print("IDENTICAL" if not bad else f"{len(bad)} CHANGED")
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
