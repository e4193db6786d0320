"""``missionplan import`` -> ``plan`` -> ``export`` -> ``demo`` on an imported scenario (issue 16, Show), as a
user runs them, and the missions/ example imports as its README says."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.geo_files import caltopo_geojson, google_earth_kml, gpx_waypoints, offset_ll, overpass_geojson, square_ll
from missionplan.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def _mp(*args, cwd=None, timeout=240):
    proc = subprocess.run([sys.executable, "-m", "missionplan", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


@pytest.mark.timeout(300)
def test_import_plan_export_demo(tmp_path):
    area = google_earth_kml(tmp_path / "area.kml", "Sector 1", square_ll(450.0, rot_deg=12.0, n=6), crlf=True)
    segs = caltopo_geojson(tmp_path / "caltopo.json", [
        {"title": "A1", "ring": square_ll(120.0, centre=offset_ll(150, 150)), "cls": "Assignment", "props": {"POA": 60}},
        {"title": "A2", "ring": square_ll(120.0, centre=offset_ll(-200, -50)), "cls": "Assignment", "props": {"POA": 40}}])
    osm = overpass_geojson(tmp_path / "osm.geojson", [(square_ll(15.0, centre=offset_ll(-50, 200)),
                                                       {"building": "yes", "height": "75 m"})])
    gpx = gpx_waypoints(tmp_path / "launch.gpx", [("Base", offset_ll(0.0, -750.0))])
    scen = tmp_path / "real.toml"
    out = _mp("import", scen, "--area", area, "--prior-segments", segs, "--poa-field", "POA", "--buildings", osm,
              "--launch", gpx, "--vehicles", "2", "--cell-size", "50", "--endurance", "9min")
    assert f"wrote {scen}" in out.stdout and "T = " in out.stdout
    assert "lies outside the search area" in out.stderr
    sc = load_scenario(scen)
    assert sc.area.boundary is not None and sc.area.mask is not None and len(sc.vehicles) == 2
    _mp("plan", scen, "-o", tmp_path / "plan.json", "--method", "gmm-rhc", "--plot", tmp_path / "plan.png", "-q")
    assert (tmp_path / "plan.png").stat().st_size > 10_000
    exp = _mp("export", tmp_path / "plan.json", "--scenario", scen, "-o", tmp_path / "missions")
    manifest = json.loads((tmp_path / "missions" / "missions.json").read_text())
    assert manifest["kml"] == "search.kml" and all(v["gpx_file"] for v in manifest["vehicles"])
    assert "UNSAFE" not in exp.stdout
    demo = _mp("demo", scen, "-o", tmp_path / "demo", "--speedup", "100", "--no-live", timeout=280)
    assert "missionplan demo: OK" in demo.stdout
    summary = json.loads((tmp_path / "demo" / "flight-report.json").read_text())["summary"]
    assert summary["verified"] and summary["completed"] and summary["fence_incursions"] == 0
    for name in ("flight-tracks.geojson", "flight-tracks.gpx", "flight-pod.tif", "missions/search.kml"):
        assert (tmp_path / "demo" / name).stat().st_size > 0, name


def test_the_missions_example_imports_as_its_readme_says(tmp_path):
    readme = (ROOT / "missions" / "mount-ainslie" / "README.md").read_text()
    block = readme.split("```sh\n", 1)[1].split("```", 1)[0]
    args = shlex.split(block.replace("\\\n", " "))
    assert args[:2] == ["missionplan", "import"]
    args[2] = str(tmp_path / "mount-ainslie.toml")
    _mp(*args[1:], cwd=ROOT / "missions")
    mine, shipped = load_scenario(tmp_path / "mount-ainslie.toml"), load_scenario(ROOT / "missions" / "mount-ainslie.toml")
    assert mine.area == shipped.area and mine.flight == shipped.flight and mine.vehicles == shipped.vehicles
    assert mine.buildings == shipped.buildings and mine.nofly == shipped.nofly
    assert (mine.target == shipped.target).all() and (mine.area.mask == shipped.area.mask).all()
