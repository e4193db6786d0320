"""The imported prior (issue 16, Show): segments keep their mass, the ring model its split, the raster
its mass and nodata; the components mix by weight; the sum is 1 inside the area."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from helpers.geo_files import (CENTRE, caltopo_geojson, google_earth_kml, offset_ll, square_ll, utm_geotiff,
                               utm_of)
from missionplan.core.scenario import Origin
from missionplan.geo.importer import ImportOptions, import_scenario
from missionplan.geo.prior import PriorSpec
from missionplan.world.geodesy import LocalFrame


def _area(tmp_path, half_m=1500.0):
    return str(google_earth_kml(tmp_path / "area.kml", "area", square_ll(half_m, rot_deg=7.0)))


def _mass_in(r, ring_ll, cell):
    """Prior mass in the cells that overlap a polygon given in (lat, lon)."""
    frame = LocalFrame(Origin(**r.doc["area"]["origin"]))
    lat, lon = np.asarray(ring_ll).T
    x, y = frame.to_local(lat, lon)
    poly = shapely.Polygon(np.column_stack([x, y]))
    lx, ly = r.target.shape
    ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
    boxes = shapely.box(ix * cell, iy * cell, (ix + 1) * cell, (iy + 1) * cell)
    return float(r.target[shapely.intersects(boxes, poly) & ~shapely.touches(boxes, poly)].sum())


def test_caltopo_segments_keep_their_poa_share_after_rasterising(tmp_path):
    segs = [("AA", square_ll(300.0, centre=offset_ll(-700.0, 400.0), rot_deg=20.0), 40),
            ("AB", square_ll(250.0, centre=offset_ll(600.0, 500.0), rot_deg=-12.0), "25"),
            ("AC", square_ll(400.0, centre=offset_ll(100.0, -600.0), n=5), 35.0)]
    gj = caltopo_geojson(tmp_path / "segments.json",
                         [{"title": t, "ring": ring, "cls": "Assignment", "props": {"POA": poa}} for t, ring, poa in segs],
                         markers=[{"title": "IPP", "at": CENTRE}])
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=50.0, steps=30, vehicles=1,
                                      priors=(PriorSpec("segments", str(gj), poa_field="POA"),)))
    assert abs(r.target.sum() - 1.0) < 1e-9
    # each segment's share is its POA over the segments' total (numbers, or text as CalTopo's fields hold it)
    frame = LocalFrame(Origin(**r.doc["area"]["origin"]))
    values = [40.0, 25.0, 35.0]
    total = sum(values)
    for (_, ring, _), v in zip(segs, values):
        lat, lon = np.asarray(ring).T
        x, y = frame.to_local(lat, lon)
        poly = shapely.Polygon(np.column_stack([x, y]))
        lx, ly = r.target.shape
        ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
        boxes = shapely.box(ix * 50.0, iy * 50.0, (ix + 1) * 50.0, (iy + 1) * 50.0)
        share = shapely.area(shapely.intersection(boxes, poly)) / 2500.0
        # the cells a segment overlaps hold its POA share (the segments lie apart: no cell holds two)
        assert float(r.target[share > 0].sum()) == pytest.approx(v / total, rel=0.01)
        # and within them the mass follows the overlap: a cell half in the segment holds half a full one's
        full = r.target[share > 1.0 - 1e-9]
        assert np.allclose(full, full.mean()) and np.allclose(r.target[share > 0], share[share > 0] * full.mean())


def test_the_ring_model_inside_the_area_keeps_its_split(tmp_path):
    lat, lon = offset_ll(80.0, -60.0)
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=10.0, steps=30, vehicles=1,
                                      priors=(PriorSpec("point", f"{lat},{lon}", rings_m=(150.0, 350.0, 600.0, 900.0)),)))
    assert abs(r.target.sum() - 1.0) < 1e-9
    frame = LocalFrame(Origin(**r.doc["area"]["origin"]))
    px, py = frame.to_local(lat, lon)
    lx, ly = r.target.shape
    ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
    d = np.hypot((ix + 0.5) * 10.0 - float(px), (iy + 0.5) * 10.0 - float(py))
    bands = [d < 150, (d >= 150) & (d < 350), (d >= 350) & (d < 600), (d >= 600) & (d < 900), d >= 900]
    got = [float(r.target[b].sum()) for b in bands]
    assert got == pytest.approx([0.25, 0.25, 0.25, 0.20, 0.05], abs=0.01)


def test_rings_beyond_the_area_are_clipped_and_renormalised(tmp_path):
    r = import_scenario(ImportOptions(areas=(_area(tmp_path, 300.0),), cell_size_m=20.0, steps=30, vehicles=1,
                                      priors=(PriorSpec("point", f"{CENTRE[0]},{CENTRE[1]}",
                                                        rings_m=(100.0, 1000.0, 2000.0, 4000.0)),)))
    assert abs(r.target.sum() - 1.0) < 1e-9 and r.target[~r.mask].sum() == 0
    # the inner disc (25 % over 0.03 km^2) is far denser than the ring around it (25 % over 3.1 km^2)
    frame = LocalFrame(Origin(**r.doc["area"]["origin"]))
    px, py = frame.to_local(*CENTRE)
    lx, ly = r.target.shape
    ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
    d = np.hypot((ix + 0.5) * 20.0 - float(px), (iy + 0.5) * 20.0 - float(py))
    inner = r.target[d < 90].mean()
    outer = r.target[(d > 110) & r.mask].mean()
    assert inner / outer == pytest.approx((0.25 / (np.pi * 100 ** 2)) / (0.25 / (np.pi * (1000 ** 2 - 100 ** 2))),
                                          rel=0.05)


@pytest.mark.parametrize("pixel_m", [20.0, 5.0])  # coarser than half a cell; finer (summed in blocks first)
def test_a_utm_geotiff_with_nodata_is_resampled_conserving_mass(tmp_path, pixel_m):
    # pixels in UTM 55S over the area; a block holding 3/4 of the mass, one holding 1/4, and nodata
    # pixels with a huge value that must count as nothing
    k = int(20.0 / pixel_m)
    e0, n0 = utm_of(*offset_ll(-1400.0, 1400.0))
    vals = np.full((140 * k, 140 * k), 0.0)
    vals[20 * k:40 * k, 20 * k:40 * k] = 3.0 / 400.0     # rows from the north: a block in the north-west
    vals[100 * k:120 * k, 90 * k:110 * k] = 1.0 / 400.0  # and one in the south-east
    vals[60 * k:70 * k, 60 * k:70 * k] = -9999.0         # nodata
    tif = utm_geotiff(tmp_path / "prior.tif", vals, e0, n0, pixel_m)
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=50.0, steps=30, vehicles=1,
                                      priors=(PriorSpec("raster", str(tif)),)))
    assert abs(r.target.sum() - 1.0) < 1e-9
    frame = LocalFrame(Origin(**r.doc["area"]["origin"]))
    from pyproj import Transformer

    to_ll = Transformer.from_crs("EPSG:32755", "EPSG:4326", always_xy=True)

    def block(r0, c0, n):  # the block's footprint as (lat, lon)
        es = [e0 + c0 * 20.0, e0 + (c0 + n) * 20.0]
        ns = [n0 - r0 * 20.0, n0 - (r0 + n) * 20.0]
        corners = [(es[0], ns[0]), (es[1], ns[0]), (es[1], ns[1]), (es[0], ns[1])]
        return [to_ll.transform(e, n)[::-1] for e, n in corners]

    # mass conserved: the cells the blocks cover (by centre, grown by the 50 m cells' reach) hold 3/4 and 1/4
    for ring, share in ((block(20, 20, 20), 0.75), (block(100, 90, 20), 0.25)):
        lat, lon = np.asarray(ring).T
        x, y = frame.to_local(lat, lon)
        poly = shapely.Polygon(np.column_stack([x, y])).buffer(50.0)
        lx, ly = r.target.shape
        ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
        got = float(r.target[shapely.intersects_xy(poly, (ix + 0.5) * 50.0, (iy + 0.5) * 50.0)].sum())
        assert got == pytest.approx(share, abs=0.01)
    assert r.target.max() < 0.05  # the nodata pixels (value -9999) put no mass anywhere


def test_priors_mix_by_their_normalised_weights(tmp_path):
    lat, lon = offset_ll(-600.0, -600.0)
    gj = caltopo_geojson(tmp_path / "seg.json", [{"title": "AA", "ring": square_ll(200.0, centre=offset_ll(700, 700)),
                                                  "props": {"poa": 1}}])
    r = import_scenario(ImportOptions(
        areas=(_area(tmp_path),), cell_size_m=50.0, steps=30, vehicles=1,
        priors=(PriorSpec("point", f"{lat},{lon}", weight=3.0, rings_m=(50.0, 100.0, 150.0, 200.0)),
                PriorSpec("segments", str(gj), weight=1.0, poa_field="poa"))))
    assert abs(r.target.sum() - 1.0) < 1e-9
    # weights 3 : 1 -> the segment holds 1/4 (plus the ring model's thin 5 % tail spread over the area)
    assert _mass_in(r, square_ll(200.0, centre=offset_ll(700, 700)), 50.0) == pytest.approx(0.25, abs=0.01)


def test_no_prior_is_uniform_over_the_area(tmp_path):
    r = import_scenario(ImportOptions(areas=(_area(tmp_path),), cell_size_m=50.0, steps=30, vehicles=1))
    inside = r.target[r.mask]
    assert np.allclose(inside, 1.0 / r.mask.sum()) and r.target[~r.mask].sum() == 0
