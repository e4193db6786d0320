"""``missionplan generate OUT.toml --seed S``: write a random scenario (issue 3, "Scenario generator")."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from missionplan.study.generate import PRESETS, ScenarioGenerator, write_scenario
from missionplan.core.scenario import load_scenario

NAME = "generate"
HELP = "write a random scenario TOML (and its .npy map) like the paper's test cases"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``missionplan generate``."""
    parser.add_argument("out", metavar="OUT.toml", type=Path, help="scenario file to write (map beside it)")
    parser.add_argument("--seed", type=int, required=True, help="random seed (also the scenario's seed)")
    parser.add_argument("--cells", type=int, default=50, help="grid side in cells (default 50)")
    parser.add_argument("--vehicles", type=int, default=3, help="number of UAVs (default 3)")
    parser.add_argument("--steps", type=int, default=300, help="time steps T (default 300)")
    parser.add_argument("--ends", action="store_true", help="give every vehicle an end point")
    parser.add_argument("--headings", action="store_true", help="give every vehicle a start heading")
    parser.add_argument("--like", choices=PRESETS, default=None, help="preset: paper-2 (far heavy cluster)")


def run(args: argparse.Namespace) -> int:
    """Draw the scenario, write TOML + map atomically, and check that it loads under the contract."""
    gen = ScenarioGenerator(cells=args.cells, vehicles=args.vehicles, steps=args.steps, ends=args.ends,
                            like=args.like, headings=args.headings)
    doc, target = gen.document(args.seed)
    write_scenario(args.out, doc, target)
    scen = load_scenario(args.out)
    tall = sum(scen.tall(b) for b in scen.buildings)
    print(f"{args.out}: {scen.area.cells[0]}x{scen.area.cells[1]} cells, {len(scen.vehicles)} vehicles, "
          f"{len(scen.buildings)} buildings ({tall} tall), T = {scen.flight.steps}", file=sys.stderr)
    return 0
