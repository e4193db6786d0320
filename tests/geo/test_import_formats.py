"""``missionplan import`` on files in each real format (issue 16, Show): the area, its grid and fence.

Every input file is written by the tests in the shape the tool writes it (tests/helpers/geo_files.py):
CalTopo/SARTopo GeoJSON, Google Earth KML (Polygon, closed LineString, CRLF), KMZ, QGroundControl
.plan ([lat, lon]: inclusion fence and Survey polygon) and a typed circle.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from helpers.geo_files import (CENTRE, caltopo_geojson, google_earth_kml, kmz, offset_ll, qgc_plan, square_ll)
from missionplan.core.scenario import Origin, load_scenario
from missionplan.export.build import MissionBuilder, MissionOptions
from missionplan.geo.importer import ImportOptions, import_scenario
from missionplan.planning.make import make_plan
from missionplan.world.geodesy import LocalFrame
from missionplan.world.grid import Grid

RING = square_ll(600.0, rot_deg=10.0, n=7)  # a heptagon, 1.7 km across, tilted: nothing lines up with the grid


def _ring_m(ring_ll, frame: LocalFrame):
    lat, lon = np.asarray(ring_ll).T
    x, y = frame.to_local(lat, lon)
    return shapely.Polygon(np.column_stack([x, y]))


def _area_files(tmp_path):
    """Every way a team hands over the same area, as (label, --area spec)."""
    gj = caltopo_geojson(tmp_path / "caltopo.json", [
        {"title": "Search area", "ring": RING},
        {"title": "AA", "ring": square_ll(100.0, centre=offset_ll(2000.0, 0.0)), "cls": "Assignment"}],
        markers=[{"title": "LKP", "at": CENTRE}])
    kml = google_earth_kml(tmp_path / "area.kml", "Search area", RING)
    line = google_earth_kml(tmp_path / "line.kml", "Search area", RING, line=True)
    crlf = google_earth_kml(tmp_path / "crlf.kml", "Search area", RING, crlf=True)
    plan = qgc_plan(tmp_path / "fence.plan", inclusion=RING, circles=[(offset_ll(0.0, 0.0), 50.0)])
    survey = qgc_plan(tmp_path / "survey.plan", survey=RING)
    return [("caltopo-geojson#title", f"{gj}#Search area"), ("kml-polygon", str(kml)), ("kml-closed-line", str(line)),
            ("kml-crlf", str(crlf)), ("kmz", str(kmz(tmp_path / "area.kmz", kml))), ("qgc-inclusion", str(plan)),
            ("qgc-survey", str(survey))]


def test_every_area_format_gives_the_same_grid_and_a_prior_summing_to_one_inside(tmp_path):
    grids = {}
    for label, spec in _area_files(tmp_path):
        r = import_scenario(ImportOptions(areas=(spec,), cell_size_m=40.0, steps=50, vehicles=2))
        assert abs(r.target.sum() - 1.0) < 1e-9, label
        assert r.target[~r.mask].sum() == 0.0, label
        frame = LocalFrame(Origin(**r.doc["area"]["origin"]))
        area_m = _ring_m(RING, frame)
        # the mask is the cells whose centre is inside the polygon
        lx, ly = r.doc["area"]["cells"]
        ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
        inside = shapely.intersects_xy(area_m, (ix + 0.5) * 40.0, (iy + 0.5) * 40.0)
        assert np.array_equal(inside, r.mask), label
        # the grid's south-west corner is the area's: no vertex west or south of it, none a cell beyond
        x0, y0, x1, y1 = area_m.bounds
        assert -1e-3 < x0 < 1e-3 and -1e-3 < y0 < 1e-3, label
        assert (lx - 1) * 40.0 < x1 <= lx * 40.0 and (ly - 1) * 40.0 < y1 <= ly * 40.0, label
        boundary = r.doc["area"]["boundary"]
        assert len(boundary) == 1 and len(boundary[0]) == len(RING), label
        assert np.allclose(np.asarray(boundary[0]), np.asarray(RING)[:, ::-1], atol=1e-8), label  # [lon, lat]
        grids[label] = (tuple(r.doc["area"]["cells"]), int(r.mask.sum()))
    assert len(set(grids.values())) == 1, grids


def test_a_typed_circle_is_an_area(tmp_path):
    lat, lon = CENTRE
    r = import_scenario(ImportOptions(areas=(f"{lat},{lon},500",), cell_size_m=25.0, steps=20, vehicles=1))
    frame = LocalFrame(Origin(**r.doc["area"]["origin"]))
    x, y = frame.to_local(lat, lon)
    assert r.mask.sum() * 25.0 ** 2 == pytest.approx(np.pi * 500.0 ** 2, rel=0.03)
    assert abs(float(x) - 500.0) < 1.0 and abs(float(y) - 500.0) < 1.0  # the box's corner is the circle's


def _plan_and_fence(tmp_path, r, out="s.toml"):
    path = r.write(tmp_path / out)
    sc = load_scenario(path)
    plan = make_plan(sc, method="rhc", steps=sc.flight.steps)
    b = MissionBuilder(MissionOptions(timing="arrival")).build(plan, sc)
    return sc, plan, b


def test_the_inclusion_fence_is_the_real_polygon_within_a_metre(tmp_path):
    kml = google_earth_kml(tmp_path / "area.kml", "Search area", RING)
    r = import_scenario(ImportOptions(areas=(str(kml),), cell_size_m=50.0, steps=40, vehicles=2,
                                      launch=(f"{CENTRE[0]},{CENTRE[1]}",)))
    sc, _, b = _plan_and_fence(tmp_path, r)
    inc = b.missions_[0].fence
    fence_ll = np.array([[it.x / 1e7, it.y / 1e7] for it in inc if it.command == 5001])
    frame = LocalFrame(sc.area.origin)
    area = _ring_m(RING, frame)
    fx, fy = frame.to_local(fence_ll[:, 0], fence_ll[:, 1])
    # every fence vertex is a vertex of the input polygon (within 1 m), and every input vertex is in the fence
    d = shapely.distance(area.exterior, shapely.points(fx, fy))
    assert d.max() < 1.0
    verts = np.asarray(area.exterior.coords)[:-1]
    gap = np.min(np.hypot(verts[:, None, 0] - fx[None], verts[:, None, 1] - fy[None]), axis=1)
    assert len(fence_ll) == len(RING) and gap.max() < 1.0
    # the same in every vehicle's fence, and in the QGC file the set carries (margin 0 by default)
    assert all(vm.fence == inc for vm in b.missions_)
    assert b.zones_[0].margin_m == 0.0


def test_a_launch_point_outside_the_area_gets_a_corridor_in_the_fence(tmp_path):
    kml = google_earth_kml(tmp_path / "area.kml", "Search area", RING)
    launch = offset_ll(0.0, -1100.0)  # 500 m south of the heptagon's southern edge
    r = import_scenario(ImportOptions(areas=(str(kml),), cell_size_m=50.0, steps=40, vehicles=3,
                                      launch=(f"{launch[0]},{launch[1]}",)))
    assert any("outside the search area" in w and "vehicles 1, 2, 3" in w for w in r.warnings)
    sc, _, b = _plan_and_fence(tmp_path, r)
    fence = shapely.Polygon(b.zones_[0].vertices_m)
    frame = LocalFrame(sc.area.origin)
    hx, hy = frame.to_local(*launch)
    assert fence.covers(shapely.Point(float(hx), float(hy)).buffer(20.0))
    area = _ring_m(RING, frame)
    assert fence.covers(area.buffer(-0.01))  # the area (to the boundary's 1e-9 degree rounding) and a corridor
    assert fence.area < area.area + 1100 * 2 * 60.0
    for v in sc.vehicles:
        assert v.launch == pytest.approx(launch)
        leg = shapely.LineString([(float(hx), float(hy)), v.start_m])
        assert fence.covers(leg)
    assert not [w for w in b.warnings_ if "outside the inclusion fence" in w]
    # every home is the launch point: the missions take off there
    assert {(vm.home.x, vm.home.y) for vm in b.missions_} == {(round(launch[0] * 1e7), round(launch[1] * 1e7))}


def test_the_imported_scenario_loads_and_rasterises_like_the_contract_says(tmp_path):
    kml = google_earth_kml(tmp_path / "area.kml", "Search area", RING)
    r = import_scenario(ImportOptions(areas=(str(kml),), cell_size_m=50.0, steps=40, vehicles=2))
    sc = load_scenario(r.write(tmp_path / "s.toml"))
    grid = Grid.from_scenario(sc)
    assert np.array_equal(grid.nofly, ~r.mask)  # outside the area: never flown
    assert np.all(grid.prob[~r.mask] == 0.0) and abs(grid.prob.sum() - 1.0) < 1e-12
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("s")) == \
        ["s-map.npy", "s-mask.npy", "s.toml"]
