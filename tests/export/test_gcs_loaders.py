"""The loader check (issue 18): every exported file as QGroundControl 4.4 / 5.0 / master, Mission Planner and MAVProxy
load it (tests/helpers/gcs_loaders.py), on every set in missions/ and on fresh exports; the README's table.

The second half shows the check can fail: each rule it encodes is broken once on
purpose (the forms the files had before issue 18 among them) and the ground
station that has the rule refuses the file or uploads something else.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from helpers import gcs_loaders as gl
from helpers.gcs_table import TAKEOFF_TWICE, Outcome, outcome, outcomes, same_items
from helpers.mission_helpers import walk_plan
from missionplan.core.scenario import load_scenario
from missionplan.export.build import MissionOptions
from missionplan.export.formats import items_wpl_text, plan_document, wpl_text
from missionplan.export.missionset import export_mission_set, load_mission_set
from sitl.mavlink.protocol import CMD_NAV_TAKEOFF, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY

pytest.importorskip("MAVProxy")

ALL = ("mission", "fence", "rally")
QGC = tuple(f"QGC {v}" for v in gl.QGC_VERSIONS)
EXPECTED = {
    **{("plan", g): Outcome(same=ALL) for g in QGC},
    ("plan", "Mission Planner"): Outcome(same=("mission",), not_read=("fence", "rally")),
    ("waypoints", "QGC 4.4"): Outcome(same=("mission",)),
    ("waypoints", "QGC 5.0"): Outcome(same=("mission",)),
    ("waypoints", "QGC master"): Outcome(differ=(TAKEOFF_TWICE,)),
    ("waypoints", "Mission Planner"): Outcome(same=("mission",)),
    ("waypoints", "MAVProxy"): Outcome(same=("mission",)),
    **{(k, g): Outcome(no_loader=True) for k in ("fence", "rally") for g in QGC},
    **{(k, g): Outcome(same=(k,)) for k in ("fence", "rally") for g in ("Mission Planner", "MAVProxy")},
}


def check(directories) -> None:
    results = outcomes(directories)
    for (kind, gcs), got in results.items():
        if (kind, gcs) == ("plan", "MAVProxy"):  # `wp load` reads QGC WPL only
            assert all(o.error == "wp load: Unsupported waypoint format '{'" for _, o in got)
            continue
        bad = [(p.parent.name, p.name, o) for p, o in got if o != EXPECTED[(kind, gcs)]]
        assert bad == [], f"{kind} in {gcs}"


def test_every_file_in_missions_passes_the_loader_check():
    from conftest import MISSIONS
    sets = sorted(p.parent for p in MISSIONS.glob("*/missions.json"))
    assert len(sets) >= 4
    check(sets)


@pytest.mark.parametrize("options", [MissionOptions(), MissionOptions(finish="rtl", start_at="12:00:00"),
                                     MissionOptions(timing="arrival", finish="loiter"),
                                     MissionOptions(vehicle_type="plane", finish="land")],
                         ids=["copter", "rtl-utc", "arrival", "plane"])
def test_a_fresh_export_passes_the_loader_check(options, tmp_path):
    from conftest import MISSIONS
    sc = load_scenario(MISSIONS / "paper-scenario-2.toml")
    out = tmp_path / "set"
    export_mission_set(walk_plan(sc, steps=70, seed=5), sc, out, options)
    check([out])


def test_readme_table_is_current():
    import importlib.util
    tool_path = Path(__file__).parents[2] / "tools" / "gcs_table.py"
    spec = importlib.util.spec_from_file_location("gcs_table_tool", tool_path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    assert tool.main(["--check"]) == 0, "run python tools/gcs_table.py --write"


# ------------------------------------------------------------ the check can fail


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from conftest import MISSIONS
    sc = load_scenario(MISSIONS / "paper-scenario-1.toml")
    out = tmp_path_factory.mktemp("loaders") / "set"
    export_mission_set(walk_plan(sc, steps=60, seed=8), sc, out)
    return load_mission_set(out)


def plan_text(vm, edit) -> str:
    doc = plan_document(vm)
    edit(doc)
    return json.dumps(doc, indent=2)


def test_mission_planner_refuses_a_decimal_point_in_an_int_field(exported):
    vm = exported.vehicles[0]
    assert same_items(gl.mission_planner_plan(plan_text(vm, lambda d: None)).mission, vm.mission, "copter", 0)

    def speed_as_float(d):  # what every .plan carried before issue 18
        d["mission"]["cruiseSpeed"] = 10.0
    with pytest.raises(gl.LoadError, match=r"Input string '10.0' is not a valid integer. Path 'mission.cruiseSpeed'"):
        gl.mission_planner_plan(plan_text(vm, speed_as_float))
    for version in gl.QGC_VERSIONS:  # QGroundControl takes it: a JSON number is a double to Qt
        gl.qgc_plan(plan_text(vm, speed_as_float), version)

    def command_as_float(d):
        d["mission"]["items"][0]["command"] = 22.0
    with pytest.raises(gl.LoadError, match=r"not a valid integer. Path 'mission.items\[0\].command'"):
        gl.mission_planner_plan(plan_text(vm, command_as_float))

    def null_home(d):
        d["mission"]["plannedHomePosition"][2] = None
    with pytest.raises(gl.LoadError, match=r"Error converting value \{null\} to type 'System.Double'"):
        gl.mission_planner_plan(plan_text(vm, null_home))


def test_qgc_master_refuses_null_altitudes_the_released_ones_take_them(exported):
    vm = exported.vehicles[0]

    def null_amsl(d):  # the previous form: "AMSLAltAboveTerrain": null
        d["mission"]["items"][0]["AMSLAltAboveTerrain"] = None
    for version in ("4.4", "5.0"):
        assert same_items(gl.qgc_plan(plan_text(vm, null_amsl), version).mission, vm.mission, "copter", 0)
    with pytest.raises(gl.LoadError, match="AMSLAltAboveTerrain:Null:Double"):
        gl.qgc_plan(plan_text(vm, null_amsl), "master")


def test_qgc_ignores_an_unversioned_fence_and_refuses_an_unversioned_rally(exported):
    vm = exported.vehicles[0]

    def no_fence_version(d):
        del d["geoFence"]["version"]
    assert gl.qgc_plan(plan_text(vm, no_fence_version), "5.0").fence == ()  # "loads", with no fence

    def no_rally_version(d):
        del d["rallyPoints"]["version"]
    with pytest.raises(gl.LoadError, match="required keys are missing: version"):
        gl.qgc_plan(plan_text(vm, no_rally_version), "4.4")

    def coordinate_key(d):
        d["mission"]["items"][2]["coordinate"] = [0, 0, 0]
    with pytest.raises(gl.LoadError, match="7 values"):
        gl.qgc_plan(plan_text(vm, coordinate_key), "master")


def test_without_the_take_off_copy_qgc_up_to_5_0_loses_the_take_off(exported, tmp_path):
    vm = exported.vehicles[0]
    plain = "\n".join(line for line in wpl_text(vm).splitlines() if not line.startswith("#")) + "\n"
    for version in ("4.4", "5.0"):
        got = gl.qgc_waypoints(plain, version).mission
        assert len(got) == len(vm.mission) - 1 and CMD_NAV_TAKEOFF not in [it.command for it in got]
        assert got[1].command == vm.mission[2].command  # the item after the take-off took its place
    assert same_items(gl.qgc_waypoints(plain, "master").mission, vm.mission, "copter", 0)
    # with the copy: the released ones load the mission, Mission Planner and MAVProxy skip the copy
    for version in ("4.4", "5.0"):
        assert same_items(gl.qgc_waypoints(wpl_text(vm), version).mission, vm.mission, "copter", 0)
    assert same_items(gl.mission_planner_waypoints(wpl_text(vm)).mission, vm.mission, "copter", 0)
    path = tmp_path / "m.waypoints"
    path.write_text(wpl_text(vm))
    assert same_items(gl.mavproxy(path).mission, vm.mission, "copter", 0)


def test_exact_decimals_come_out_1e7_short_in_the_truncating_loaders(exported, tmp_path):
    vm = exported.vehicles[0]
    exact = []
    for line in wpl_text(vm).splitlines():
        cols = line.split("\t")
        if len(cols) == 12 and cols[8] != "0.00000000":  # write lat/lon as the plain decimal of the int
            cols[8], cols[9] = (f"{float(c) - (0.1e-7 if float(c) > 0 else -0.1e-7):.7f}" for c in cols[8:10])
        exact.append("\t".join(cols))
    path = tmp_path / "exact.waypoints"
    path.write_text("\n".join(exact) + "\n")
    got = gl.mavproxy(path).mission
    short = [seq for seq, (a, b) in enumerate(zip(got, vm.mission)) if (a.x, a.y) != (b.x, b.y) and seq]
    assert short, "no coordinate of this mission truncates short: pick another seed"
    assert all(abs(got[s].x - vm.mission[s].x) <= 1 and abs(got[s].y - vm.mission[s].y) <= 1 for s in short)
    assert not same_items(gl.qgc_waypoints(path.read_text(), "master").mission, vm.mission, "copter", 0)


def test_blank_lines_corrupt_the_file_for_qgc_only(exported, tmp_path):
    vm = exported.vehicles[0]
    text = wpl_text(vm).replace("\n", "\n\n", 3)
    with pytest.raises(gl.LoadError, match="corrupted"):
        gl.qgc_waypoints(text, "master")
    assert same_items(gl.mission_planner_waypoints(text).mission, vm.mission, "copter", 0)


def test_a_home_line_in_a_fence_file_becomes_a_fence_item_in_mavproxy(exported, tmp_path):
    vm = exported.vehicles[0]
    good = items_wpl_text(vm.fence)
    with_home = good.replace("\n", "\n" + wpl_text(vm).splitlines()[1] + "\n", 1)
    path = tmp_path / "fence.waypoints"
    path.write_text(with_home)
    assert len(gl.mavproxy(path, MISSION_TYPE_FENCE).fence) == len(vm.fence) + 1
    assert same_items(gl.mission_planner_waypoints(with_home, MISSION_TYPE_FENCE).fence, vm.fence, "copter", 1)
    # the written form: both the same; and a rally file read as a fence is caught
    path.write_text(good)
    assert same_items(gl.mavproxy(path, MISSION_TYPE_FENCE).fence, vm.fence, "copter", 1)
    rally = tmp_path / "vehicle-1-rally.waypoints"
    rally.write_text(items_wpl_text(vm.rally))
    assert outcome("MAVProxy", rally, "rally", vm).ok
    assert not outcome("MAVProxy", rally, "rally", replace(vm, rally=vm.fence[:1])).ok
    assert outcome("Mission Planner", rally, "rally", vm) == Outcome(same=("rally",))
    # Mission Planner in Rally mode on a mission file: home dropped, the mission's items become "rally points"
    assert len(gl.mission_planner_waypoints(wpl_text(vm), MISSION_TYPE_RALLY).rally) == len(vm.mission) - 1
