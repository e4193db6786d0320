"""Regenerate the README's figures in docs/: a planned search, a real one (lat/lon), and a flown one.

    python tools/make_figures.py            # plan figure only (seconds)
    python tools/make_figures.py --flight   # also fly the demo (about a minute) for the flight figure
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missionplan.flight.demo import DemoOptions, run_demo  # noqa: E402
from missionplan.world.grid import Grid  # noqa: E402
from missionplan.planning.make import make_plan  # noqa: E402
from missionplan.planning.figure import plot_plan  # noqa: E402
from missionplan.core.scenario import load_scenario  # noqa: E402

SCENARIO = ROOT / "missions" / "paper-scenario-1.toml"
REAL = ROOT / "missions" / "mount-ainslie.toml"
DOCS = ROOT / "docs"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flight", action="store_true", help="also fly the demo for the flight-report figure")
    args = ap.parse_args()
    scen = load_scenario(SCENARIO)
    plan = make_plan(scen, method="gmm-rhc")
    out = plot_plan(plan, Grid.from_scenario(scen), DOCS / "plan-paper-scenario-1.png")
    print(f"{out}: gmm-rhc efficiency {plan.efficiency:.1%}")
    real = load_scenario(REAL)
    plan = make_plan(real, method="best")
    out = plot_plan(plan, Grid.from_scenario(real), DOCS / "plan-mount-ainslie.png")
    print(f"{out}: best efficiency {plan.efficiency:.1%}")
    if args.flight:
        with tempfile.TemporaryDirectory() as tmp:
            res = run_demo(SCENARIO, tmp, DemoOptions(live_view=False), progress=lambda s: print(s, file=sys.stderr))
            shutil.copy(Path(tmp) / "flight-report-tracks.png", DOCS / "flight-paper-scenario-1.png")
            print(f"{DOCS / 'flight-paper-scenario-1.png'}: {res.summary}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
