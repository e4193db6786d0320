"""``missionplan plan``: the plan JSON of the contract, the figure, one-line errors (issue 2, "CLI")."""

from __future__ import annotations

import json

import numpy as np
import pytest

from missionplan.cli.main import main
from missionplan.world.grid import Grid
from missionplan.core.plan import Plan
from missionplan.planning.make import available_methods, make_plan
from missionplan.core.scenario import load_scenario
from missionplan.planning.validate import check_plan


@pytest.mark.timeout(120)
def test_plan_command_writes_valid_plan_and_plot(scenario_path, tmp_path, capsys):
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    rc = main(["plan", str(scenario_path("paper-scenario-2")), "-o", str(out), "--steps", "80",
               "--seed", "5", "--plot", str(png)])
    assert rc == 0
    err = capsys.readouterr().err
    assert "efficiency" in err
    doc = json.loads(out.read_text())
    assert doc["method"] == "best" and doc["steps"] == 80 and len(doc["vehicles"]) == 3
    assert all(len(v["cells"]) == 80 and len(v["headings_deg"]) == 80 for v in doc["vehicles"])
    assert 0 < doc["payoff"] <= doc["upper_bound"] <= doc["ideal_payoff"] + 1e-12
    assert doc["efficiency"] == pytest.approx(doc["payoff"] / doc["ideal_payoff"])
    assert doc["subregions"] and doc["allocation"]["method"] == "exhaustive"
    sc = load_scenario(scenario_path("paper-scenario-2"))
    assert check_plan(Plan.load(out), sc.with_steps(80)) == []
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


@pytest.mark.parametrize("args, text", [
    (["--method", "nope"], "method: unknown method 'nope'"),
    (["--steps", "0"], "--steps: must be >= 1"),
])
def test_plan_command_bad_input(scenario_path, tmp_path, capsys, args, text):
    rc = main(["plan", str(scenario_path("paper-scenario-1")), "-o", str(tmp_path / "p.json"), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and text in err[0]
    assert not (tmp_path / "p.json").exists()


def test_plan_command_missing_scenario(tmp_path, capsys):
    rc = main(["plan", str(tmp_path / "none.toml"), "-o", str(tmp_path / "p.json")])
    assert rc == 2 and "none.toml: file not found" in capsys.readouterr().err


def test_registry_and_seed_determinism(scenario_path):
    assert {"gmm-rhc", "best"} <= set(available_methods())
    sc = load_scenario(scenario_path("random-1"))
    grid = Grid.from_scenario(sc)
    a = make_plan(sc, steps=60, seed=3, grid=grid)
    b = make_plan(sc, steps=60, seed=3, grid=grid)
    assert all(np.array_equal(u.cells, v.cells) for u, v in zip(a.vehicles, b.vehicles))
    assert a.payoff == b.payoff and a.flyable


@pytest.mark.timeout(120)
def test_best_not_worse_than_gmm_rhc(scenario_path):
    """The improved planner has GMM-RHC's own plan as its first candidate and only improves (DP is monotone)."""
    sc = load_scenario(scenario_path("paper-scenario-2"))
    grid = Grid.from_scenario(sc)
    g = make_plan(sc, method="gmm-rhc", steps=150, grid=grid)
    b = make_plan(sc, method="best", steps=150, grid=grid)
    assert b.payoff >= g.payoff - 1e-12
    assert b.extra["best"]["variant_payoffs"][0] == pytest.approx(g.payoff, abs=1e-6)
    assert b.payoff <= b.extra["upper_bound"] + 1e-12
