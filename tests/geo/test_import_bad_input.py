"""Bad input to ``missionplan import`` (issue 16, Build 4): one line naming the file, the feature and the
field, exit code 2, no traceback, nothing written."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers.geo_files import (caltopo_geojson, google_earth_kml, offset_ll, qgc_plan, square_ll, utm_geotiff,
                               utm_of)
from missionplan.cli.main import main


def _run(capsys, tmp_path, *args):
    before = sorted(p.name for p in tmp_path.iterdir())
    rc = main(["import", str(tmp_path / "out.toml"), "--steps", "30", *map(str, args)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written, not even a staging folder
    return err


def test_not_a_geo_file(tmp_path, capsys):
    csv = tmp_path / "area.csv"
    csv.write_text("lat,lon\n-35.27,149.16\n")
    err = _run(capsys, tmp_path, "--area", csv)
    assert str(csv) in err and "not a GeoJSON, KML/KMZ, QGroundControl .plan or GPX file" in err


def test_a_self_crossing_area_names_the_placemark(tmp_path, capsys):
    a, b, c, d = square_ll(500.0)
    kml = google_earth_kml(tmp_path / "bow.kml", "Sector B", [a, c, b, d])  # a bow tie
    err = _run(capsys, tmp_path, "--area", kml)
    assert str(kml) in err and 'Placemark[0] "Sector B".geometry' in err and "not simple" in err


def test_an_empty_area(tmp_path, capsys):
    p = offset_ll(0, 0)
    kml = google_earth_kml(tmp_path / "dot.kml", "Sector C", [p, p, p])  # a polygon drawn with one click
    err = _run(capsys, tmp_path, "--area", kml)
    assert 'Placemark[0] "Sector C".geometry' in err and "3 distinct vertices" in err


def test_geojson_written_lat_lon_is_caught_as_swapped(tmp_path, capsys):
    ring = square_ll(500.0)
    doc = {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"name": "area"},
           "geometry": {"type": "Polygon", "coordinates": [[[lat, lon] for lat, lon in ring + ring[:1]]]}}]}
    path = tmp_path / "swapped.geojson"
    path.write_text(json.dumps(doc))
    err = _run(capsys, tmp_path, "--area", path)
    assert str(path) in err and 'features[0] "area".geometry' in err and "swapped? this format writes [lon, lat]" in err


def test_a_qgc_plan_written_lon_lat_is_caught_as_swapped(tmp_path, capsys):
    plan = qgc_plan(tmp_path / "fence.plan", inclusion=[(lon, lat) for lat, lon in square_ll(500.0)])
    err = _run(capsys, tmp_path, "--area", plan)
    assert "geoFence.polygons[0].polygon[0]" in err and "swapped? this format writes [lat, lon]" in err


def test_a_launch_point_on_the_other_side_of_the_world(tmp_path, capsys):
    zurich = square_ll(500.0, centre=(47.37, 8.54))
    kml = google_earth_kml(tmp_path / "area.kml", "area", zurich)
    err = _run(capsys, tmp_path, "--area", kml, "--launch", "8.54,47.37")  # typed lon,lat
    assert "--launch point (8.54, 47.37) lies" in err and "swapped" in err


def test_a_raster_that_does_not_overlap_the_area(tmp_path, capsys):
    kml = google_earth_kml(tmp_path / "area.kml", "area", square_ll(500.0))
    e, n = utm_of(*offset_ll(30000.0, 0.0))
    tif = utm_geotiff(tmp_path / "far.tif", np.ones((20, 20)), e, n, 30.0)
    err = _run(capsys, tmp_path, "--area", kml, "--prior-raster", tif)
    assert str(tif) in err and "does not overlap the search area" in err


def test_a_raster_without_a_crs(tmp_path, capsys):
    kml = google_earth_kml(tmp_path / "area.kml", "area", square_ll(500.0))
    e, n = utm_of(*offset_ll(-500.0, 500.0))
    tif = utm_geotiff(tmp_path / "nocrs.tif", np.ones((20, 20)), e, n, 50.0, crs=None)
    err = _run(capsys, tmp_path, "--area", kml, "--prior-raster", tif)
    assert f"{tif}: crs: the raster has no CRS" in err


@pytest.mark.parametrize("props, words", [({"poa": 10}, 'features[2] "AB".properties.POA: missing'),
                                          ({"POA": -5}, 'features[2] "AB".properties.POA: POA -5 is negative'),
                                          ({"POA": "high"}, "'high' is not a number")])
def test_a_missing_negative_or_unreadable_poa(tmp_path, capsys, props, words):
    area = google_earth_kml(tmp_path / "area.kml", "area", square_ll(800.0))
    segs = caltopo_geojson(tmp_path / "segments.json", [
        {"title": "AA", "ring": square_ll(100.0, centre=offset_ll(-300, 0)), "cls": "Assignment", "props": {"POA": 30}},
        {"title": "AB", "ring": square_ll(100.0, centre=offset_ll(300, 0)), "cls": "Assignment", "props": props}])
    err = _run(capsys, tmp_path, "--area", area, "--prior-segments", segs, "--poa-field", "POA")
    assert str(segs) in err and words in err


def test_a_qualifier_before_its_prior(tmp_path, capsys):
    area = google_earth_kml(tmp_path / "area.kml", "area", square_ll(800.0))
    err = _run(capsys, tmp_path, "--area", area, "--rings", "1,2,3,4km")
    assert "--rings: must follow the prior option it qualifies" in err


def test_a_picked_title_that_is_not_there(tmp_path, capsys):
    gj = caltopo_geojson(tmp_path / "map.json", [{"title": "Sector A", "ring": square_ll(300.0)}])
    err = _run(capsys, tmp_path, "--area", f"{gj}#Sector Q")
    assert "#Sector Q: no feature of that title or name (there are: Sector A, Search)" in err or \
        "#Sector Q: no feature of that title or name (there are: Sector A)" in err
