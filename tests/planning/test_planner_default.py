"""Default method: the scenario's [planner].method when it names one, else 'best' (issue 9)."""

from __future__ import annotations

from missionplan.planning.make import DEFAULT_METHOD, make_plan
from missionplan.core.scenario import load_scenario


def test_default_method_is_best_unless_the_scenario_names_one(scenario_path, tmp_path):
    src = scenario_path("paper-scenario-2")
    sc = load_scenario(src)
    assert not sc.planner.method_given and DEFAULT_METHOD == "best"
    assert make_plan(sc, steps=40).method == "best"
    named = tmp_path / "s.toml"
    named.write_text(src.read_text().replace('map = "paper-scenario-2-map.npy"', f'map = "{src.with_name("paper-scenario-2-map.npy")}"')
                     + '\n[planner]\nmethod = "gmm-rhc"\n')
    sc2 = load_scenario(named)
    assert sc2.planner.method_given and make_plan(sc2, steps=40).method == "gmm-rhc"
    assert make_plan(sc2, method="rhc", steps=40).method == "rhc"
