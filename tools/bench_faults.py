"""Fault-injection campaign (issue 8, Show: "faults injected, runs, runs that lost data (0)").

Every run injects one fault into a real transfer (UDP on 127.0.0.1, pymavlink's
codec, the simulated autopilot of ``sitl/vehicle``, missionplan's own clients)
or into a real ``missionplan`` subprocess, and then judges the result from the
ground truth (the simulated vehicle's stored mission, the files on disk):

* **success**: the run ended the way the fault kind demands (an upload that
  reports success and equals the vehicle's mission; a kill that fails with the
  vehicle's holdings named and then succeeds on retry; a rejected stranger...).
* **lost data** (must be 0): the vehicle holds a mission that is neither the old
  one nor the complete new one and the client did not say so (``TransferError``
  naming exactly what the vehicle holds), or the client reported success and
  the vehicle's mission differs, or a file on disk is half-written, unreadable
  or a mix of two writes after an interruption.

Old missions are pre-loaded on every vehicle so "the old one" is a real
mission, and each run's new mission is distinct (seeded). Uploads of one fault
kind run concurrently (one vehicle each), so the median time includes the
contention of N simultaneous transfers on a 2-core machine.

    python tools/bench_faults.py [--runs 20] [--kinds loss10 relay30 kill ...] [--seed 1] [-v]

Prints one Markdown table row per fault kind; exit code 0 only when no run lost data. The
campaign itself (fault kinds, judge, runs) is ``tests/helpers/fault_campaign.py``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from helpers import fault_campaign as fc  # noqa: E402
from helpers.fault_runs import pool_map  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs per fault kind (load: always 20 vehicles; "
                    "upload-*: runs // 2; fly: runs // 20 flights each way)")
    ap.add_argument("--kinds", nargs="+", default=fc.KINDS, choices=fc.KINDS)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("-v", "--verbose", action="store_true", help="print every run's note")
    args = ap.parse_args(argv)
    extras = {}
    t_all = time.monotonic()
    done: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as td:
        for kind in args.kinds:
            if kind in done:
                continue
            group = [k for k in fc.CONCURRENT if k in args.kinds] if kind in fc.CONCURRENT else [kind]
            t0 = time.monotonic()
            for k in group:
                (Path(td) / k).mkdir()
            outs = pool_map(lambda k: fc.run_kind(k, args.runs, args.seed, Path(td) / k), group)
            for k, (res, extra) in zip(group, outs):
                done[k] = res
                if extra:
                    extras[k] = extra
                n_ok, n_lost = sum(r.ok for r in res), sum(r.lost for r in res)
                print(f"  {k:12s} {n_ok}/{len(res)} ok, {n_lost} lost ({time.monotonic() - t0:.0f} s"
                      f"{', run together with ' + ', '.join(set(group) - {k}) if len(group) > 1 else ''})",
                      file=sys.stderr, flush=True)
                for r in res:
                    if args.verbose or r.lost or not r.ok:
                        print(f"    {'LOST ' if r.lost else ''}{'ok' if r.ok else 'FAIL'} {r.seconds:.2f} s: {r.note}",
                              file=sys.stderr, flush=True)
    rows = [(k, done[k]) for k in args.kinds if k in done]
    print(f"Fault-injection campaign (tools/bench_faults.py --runs {args.runs} --seed {args.seed}), "
          f"{time.monotonic() - t_all:.0f} s; median time per run")
    print()
    print("| fault injected | runs | successes | runs that lost data | median time |")
    print("|---|---|---|---|---|")
    for kind, res in rows:
        med = statistics.median(r.seconds for r in res) if res else float("nan")
        print(f"| {fc.title(kind)} | {len(res)} | {sum(r.ok for r in res)} | {sum(r.lost for r in res)} | {med:.2f} s |")
    if "fly" in extras:
        p = extras["fly"]
        f = lambda xs: ", ".join("n/a" if x is None else f"{x:.3f}" for x in xs)  # noqa: E731
        print()
        print(f"Vehicle lost mid-flight: flown payoff with replanning {f(p['with'])}, carrying on without "
              f"{f(p['without'])} (replanner's estimates: with {f(p['planned_with'])}, "
              f"without {f(p['planned_without'])})")
    return 0 if all(not r.lost for _, res in rows for r in res) else 1


if __name__ == "__main__":
    sys.exit(main())
