"""The flight report's files for the team's map (issue 16, Build 2): flown tracks as GeoJSON and GPX, and the
achieved probability of detection per cell as a GeoTIFF that GIS tools place on the map."""

from __future__ import annotations

import json

import gpxpy
import numpy as np
import pytest
import rasterio

from helpers.flight_helpers import small_case, synthetic_track
from missionplan.objective.payoff_model import look_counts
from missionplan.world.geodesy import LocalFrame
from missionplan.world.grid import Grid
from sitl.gcs.report import build_report
from sitl.gcs.report_files import POD_TIFF, TRACKS_GEOJSON, TRACKS_GPX, write_report_files


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    scen, plan, ms = small_case()
    tracks = {vid: synthetic_track(vm, scen) for vid, vm in ms.items()}
    report = build_report(plan, scen, ms, tracks)
    d = tmp_path_factory.mktemp("report")
    paths = write_report_files(report, scen, d / "flight-report.json")
    return scen, plan, report, d, paths


def test_the_pod_geotiff_is_one_minus_the_misses_of_the_looks_flown(written):
    scen, plan, report, d, paths = written
    assert [p.name for p in paths] == [TRACKS_GEOJSON, TRACKS_GPX, POD_TIFF]
    grid = Grid.from_scenario(scen)
    n = look_counts(grid, [v.cells for v in plan.vehicles]).reshape(grid.shape)
    expected = 1.0 - (1.0 - grid.detect) ** n
    frame = LocalFrame(scen.area.origin)
    with rasterio.open(d / POD_TIFF) as src:
        assert src.count == 1 and src.dtypes[0] == "float32"
        assert src.crs.to_proj4().startswith("+proj=aeqd")
        band = src.read(1)
        # every pixel's centre, through the file's own transform and CRS, is its cell's centre
        lx, ly = grid.shape
        for ix, iy in [(0, 0), (lx - 1, 0), (3, ly - 2)]:
            row, col = ly - 1 - iy, ix
            x, y = src.xy(row, col)
            assert (x, y) == pytest.approx(tuple(scen.area.cell_centre_m((ix, iy))))
        assert np.allclose(np.flipud(band).T, expected, atol=1e-6)
    g = scen.sensor.detection_probability
    assert (expected > 0).sum() > 10  # looked at once: g; twice (the loops cross): 1 - (1 - g)^2
    assert set(np.round(np.unique(expected), 9)) <= {round(1.0 - (1.0 - g) ** k, 9) for k in range(4)}
    # the CRS is the scenario's frame: a pixel centre maps to the right latitude and longitude
    from pyproj import Transformer

    with rasterio.open(d / POD_TIFF) as src:
        lon, lat = Transformer.from_crs(src.crs.to_wkt(), "EPSG:4326", always_xy=True).transform(*src.xy(0, 0))
    want_lat, want_lon = frame.to_geodetic(*scen.area.cell_centre_m((0, grid.shape[1] - 1)))
    assert (lat, lon) == pytest.approx((float(want_lat), float(want_lon)), abs=1e-8)


def test_flown_tracks_as_geojson_and_gpx(written):
    scen, plan, report, d, _ = written
    doc = json.loads((d / TRACKS_GEOJSON).read_text())
    flown = [f for f in doc["features"] if f["properties"]["kind"] == "flown-track"]
    assert sorted(f["properties"]["vehicle_id"] for f in flown) == [v.vehicle_id for v in report.vehicles]
    frame = LocalFrame(scen.area.origin)
    for f, v in zip(flown, report.vehicles):
        c = np.asarray(f["geometry"]["coordinates"])
        x, y = frame.to_local(c[:, 1], c[:, 0])
        assert np.allclose(np.column_stack([x, y]), v.track_xy_m, atol=0.02)
        assert len(f["properties"]["t_s"]) == len(c)
    gpx = gpxpy.parse((d / TRACKS_GPX).read_text())
    assert [t.name for t in gpx.tracks] == [f"UAV {v.vehicle_id} flown" for v in report.vehicles]
    assert all(len(t.segments[0].points) == len(v.track_t_s) for t, v in zip(gpx.tracks, report.vehicles))
