"""The mission set directory (issue 4): export, manifest, loader, CLI."""

from __future__ import annotations

import json

import pytest

from helpers.mission_helpers import walk_plan
from missionplan.cli import main as cli
from missionplan.core.errors import InputError
from missionplan.export.build import MissionBuilder, MissionOptions
from missionplan.export.missionset import MANIFEST, export_mission_set, load_mission_set
from missionplan.core.plan import Plan
from missionplan.core.scenario import load_scenario


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from conftest import MISSIONS
    path = MISSIONS / "paper-scenario-1.toml"
    sc = load_scenario(path)
    plan = walk_plan(sc, steps=100, seed=21)
    d = tmp_path_factory.mktemp("ms")
    plan_file = plan.save(d / "in-plan.json")
    return sc, plan, plan_file, d


def test_export_and_load(setup, tmp_path):
    sc, plan, _, _ = setup
    out = tmp_path / "out"
    ms = export_mission_set(plan, sc, out, MissionOptions())
    b = MissionBuilder(MissionOptions()).build(plan, sc)
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([MANIFEST, "plan.json", "search.geojson", "search.kml"] +
                           [f"vehicle-{v.id}{ext}" for v in plan.vehicles
                            for ext in (".plan", ".waypoints", "-fence.waypoints", "-rally.waypoints", ".gpx")])
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    assert ms.ids == (1, 2, 3) and ms.scenario_name == sc.name
    assert ms.scenario_path == sc.path.resolve() and ms.load_scenario().name == sc.name
    assert ms.plan.to_dict() == plan.to_dict() and ms.step_s == sc.step_s and ms.altitude_m == 100.0
    assert ms.altitude_frame == "relative" and ms.search_start_utc is None
    assert ms.origin == sc.area.origin
    x, y = ms.frame.from_int(ms.vehicles[0].home.x, ms.vehicles[0].home.y)
    assert abs(float(x) - sc.vehicles[0].start_m[0]) < 0.02 and abs(float(y) - sc.vehicles[0].start_m[1]) < 0.02
    for got, want in zip(ms.vehicles, b.missions_):
        assert got.mission == want.mission and got.fence == want.fence and got.rally == want.rally
        assert got.search_seq == want.search_seq
        assert got.timeline_s == pytest.approx(want.timeline_s, abs=1e-3)
        assert got.meta["nav_params"]["WPNAV_RADIUS"] == 1000.0
        assert got.meta["fence_params"] == {"FENCE_TYPE": 5.0, "FENCE_ALT_MAX": 130.0}
        assert got.meta["arrival_mission_s"] == want.meta["arrival_mission_s"]
    doc = json.loads((out / MANIFEST).read_text())
    v = doc["vehicles"][0]
    assert set(v) >= {"id", "plan_file", "waypoints_file", "fence_file", "rally_file", "vehicle_type", "cruise_speed_m_s", "search_seq",
                      "timeline_s", "arrival_s", "items"}
    assert v["items"]["mission"] == len(ms.vehicles[0].mission)
    assert doc["arrival_spread_s"] <= sc.step_s


def test_scenario_path_is_relative(setup, tmp_path):
    sc, plan, _, _ = setup
    out = tmp_path / "a"
    export_mission_set(plan, sc, out)
    rel = json.loads((out / MANIFEST).read_text())["scenario"]["path"]
    assert not rel.startswith("/") and (out / rel).resolve() == sc.path.resolve()


def test_bad_mission_sets(setup, tmp_path):
    sc, plan, _, _ = setup
    out = tmp_path / "b"
    export_mission_set(plan, sc, out)
    with pytest.raises(InputError, match="not a mission set directory"):
        load_mission_set(tmp_path)
    doc = json.loads((out / MANIFEST).read_text())
    doc["vehicles"][1]["timeline_s"] = doc["vehicles"][1]["timeline_s"][:-1]
    (out / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"missions\.json: vehicles\[1\]\.timeline_s: holds"):
        load_mission_set(out)
    export_mission_set(plan, sc, out)
    doc = json.loads((out / MANIFEST).read_text())
    doc["version"] = 99
    (out / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"missions\.json: version"):
        load_mission_set(out)
    export_mission_set(plan, sc, out)
    wp = out / "vehicle-2.waypoints"
    lines = wp.read_text().splitlines()
    k = next(i for i in range(5, len(lines)) if lines[i].split("\t")[3] == "16")
    cols = lines[k].split("\t")
    cols[8] = "%.8f" % (float(cols[8]) + 1e-5)
    lines[k] = "\t".join(cols)
    wp.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=rf"vehicle-2\.waypoints: seq {cols[0]}: differs from vehicle-2\.plan"):
        load_mission_set(out)
    export_mission_set(plan, sc, out)
    fence = out / "vehicle-2-fence.waypoints"
    lines = fence.read_text().splitlines()
    fence.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(InputError, match=r"vehicle-2-fence\.waypoints: holds \d+ items, vehicle-2\.plan holds"):
        load_mission_set(out)
    export_mission_set(plan, sc, out)
    rally = out / "vehicle-1-rally.waypoints"
    rally.write_text(rally.read_text().replace("\t5100\t", "\t16\t"))
    with pytest.raises(InputError, match=r"vehicle-1-rally\.waypoints: seq 1: differs from vehicle-1\.plan"):
        load_mission_set(out)
    export_mission_set(plan, sc, out)
    (out / "vehicle-3.plan").unlink()
    with pytest.raises(InputError, match=r"vehicle-3\.plan: file not found"):
        load_mission_set(out)


def test_cli_export(setup, tmp_path, capsys):
    sc, plan, plan_file, _ = setup
    out = tmp_path / "cli"
    rc = cli.main(["export", str(plan_file), "--scenario", str(sc.path), "-o", str(out), "--timing", "arrival",
                   "--finish", "rtl", "--start-at", "08:00:00"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "vehicle 1:" in text and "arrival spread" in text
    ms = load_mission_set(out)
    assert ms.options["timing"] == "arrival" and ms.search_start_utc == "08:00:00"


def test_cli_refusals_are_one_line(setup, tmp_path, capsys):
    sc, plan, plan_file, d = setup
    ideal = Plan.from_dict({**plan.to_dict(), "flyable": False, "method": "ideal"}).save(d / "ideal.json")
    rc = cli.main(["export", str(ideal), "--scenario", str(sc.path), "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and "ideal.json: flyable: the plan is not flyable" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
    rc = cli.main(["export", str(plan_file), "--scenario", str(sc.path), "-o", str(tmp_path / "y"),
                   "--max-items", "40"])
    err = capsys.readouterr().err
    assert rc == 2 and "--max-items 40" in err and len(err.strip().splitlines()) == 1
    rc = cli.main(["export", str(plan_file), "--scenario", str(sc.path), "-o", str(tmp_path / "z"),
                   "--max-speed", "11"])
    err = capsys.readouterr().err
    assert rc == 2 and "--timing arrival (needs" in err
    (tmp_path / "file").write_text("x")
    rc = cli.main(["export", str(plan_file), "--scenario", str(sc.path), "-o", str(tmp_path / "file")])
    err = capsys.readouterr().err
    assert rc == 2 and "file: exists and is not a directory" in err


def test_plan_export_shortcut(tmp_path, capsys):
    from conftest import MISSIONS
    out = tmp_path / "ms"
    rc = cli.main(["plan", str(MISSIONS / "paper-scenario-2.toml"), "-o", str(tmp_path / "p.json"), "--steps", "40",
                   "--export", str(out), "--timing", "arrival", "-q"])
    assert rc == 0
    ms = load_mission_set(out)
    assert ms.plan.steps == 40 and ms.options["timing"] == "arrival"
    assert ms.plan.to_dict()["vehicles"] == Plan.load(tmp_path / "p.json").to_dict()["vehicles"]


def test_start_at_lead_wraps_to_the_next_day():
    import datetime

    from missionplan.cli.export import start_at_lead_s
    now = datetime.datetime(2026, 1, 1, 10, 0, 0, tzinfo=datetime.timezone.utc)
    assert start_at_lead_s("10:05:00", now) == 300.0
    assert start_at_lead_s("09:59:00", now) == 24 * 3600 - 60.0
