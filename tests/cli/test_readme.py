"""The README's commands cannot rot: every ``missionplan`` line parses, the tour runs as written (issue 7)."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from missionplan.cli.main import build_parser
from helpers.paths import ROOT

README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```sh\n(.*?)```", README, flags=re.S)


def _commands(block: str) -> list[str]:
    lines = []
    for raw in block.replace("\\\n", " ").splitlines():  # a command continued over lines is one command
        line = raw.strip()
        if line.startswith("#") or not line:
            continue
        for part in re.split(r"&&|;", line):
            part = part.strip().rstrip("&").strip()
            if part.startswith("missionplan "):
                lines.append(part)
    return lines


def test_two_commands_and_ci_agree():
    setup, tests = BLOCKS[0].strip(), BLOCKS[1].strip()
    assert "pip install -e ." in setup and setup.endswith("missionplan demo")
    assert "pytest" in tests
    ci = (ROOT / ".ci" / "run").read_text()
    assert tests in ci, "the .ci/run script must call exactly the README's test command"


def test_every_readme_command_parses():
    cmds = [c for b in BLOCKS for c in _commands(b)]
    assert len(cmds) >= 10
    for cmd in cmds:
        argv = shlex.split(cmd)[1:]
        parser = build_parser(argv[0])
        try:
            parser.parse_args(argv)
        except SystemExit as exc:  # argparse exits on unknown options
            pytest.fail(f"README command does not parse ({exc.code}): {cmd}")


def test_tour_runs_as_written(tmp_path):
    tour = next(b for b in BLOCKS if b.lstrip().startswith("# tour"))
    bindir = Path(sys.executable).parent
    env = dict(os.environ, PATH=f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}", MPLBACKEND="Agg")
    assert (bindir / "missionplan").exists(), "the console script is installed beside the interpreter"
    script = "set -e\n" + tour
    proc = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=400)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = tmp_path / "tour"
    for name in ["scenario.toml", "plan.json", "plan.png", "plan-best.json", "missions/missions.json",
                 "missions/vehicle-1.plan", "flight-report.json", "study/table.md"]:
        assert (out / name).is_file(), name
    report = json.loads((out / "flight-report.json").read_text())
    assert report["summary"]["verified"] is True and report["summary"]["completed"] is True
    best = json.loads((out / "plan-best.json").read_text())
    plain = json.loads((out / "plan.json").read_text())
    assert best["payoff"] >= plain["payoff"] - 1e-9


pytestmark = pytest.mark.timeout(450)
