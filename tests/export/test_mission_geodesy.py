"""Geodesy accuracy against pyproj.Geod (issue 4, Show: < 0.01 m round trip, distances within 0.1 %)."""

from __future__ import annotations

import numpy as np
import pytest

from missionplan.world.geodesy import GEOD, LocalFrame, geodesic_distance_m
from missionplan.core.scenario import Origin

ORIGINS = [Origin(-35.363261, 149.165230, 584.0), Origin(47.397742, 8.545594, 488.0), Origin(64.0, -21.9, 0.0)]


@pytest.mark.parametrize("origin", ORIGINS, ids=["canberra", "zurich", "reykjavik"])
def test_round_trip_below_1cm(origin):
    f = LocalFrame(origin)
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-500, 5500, 5000), rng.uniform(-500, 5500, 5000)
    lat, lon = f.to_geodetic(x, y)
    x2, y2 = f.to_local(lat, lon)
    assert np.max(np.hypot(x2 - x, y2 - y)) < 0.01
    # through MAVLink's int 1e7 the loss is the rounding only (1e-7 deg ~ 1.1 cm)
    xi, yi = f.to_int(x, y)
    x3, y3 = f.from_int(xi, yi)
    assert np.max(np.hypot(x3 - x, y3 - y)) < 0.02


@pytest.mark.parametrize("origin", ORIGINS, ids=["canberra", "zurich", "reykjavik"])
def test_distances_match_geodesic(origin):
    f = LocalFrame(origin)
    rng = np.random.default_rng(2)
    a = rng.uniform(0, 5000, (2000, 2))
    b = rng.uniform(0, 5000, (2000, 2))
    la, lo = f.to_geodetic(a[:, 0], a[:, 1])
    lb, lob = f.to_geodetic(b[:, 0], b[:, 1])
    geo = geodesic_distance_m(la, lo, lb, lob)
    flat = np.hypot(*(a - b).T)
    keep = flat > 10
    assert np.max(np.abs(geo[keep] / flat[keep] - 1)) < 1e-3
    # azimuthal equidistant: distance and azimuth from the origin are exact
    az, _, d0 = GEOD.inv(np.full(len(la), origin.lon), np.full(len(la), origin.lat), lo, la)
    assert np.allclose(d0, np.hypot(a[:, 0], a[:, 1]), atol=1e-4)
    assert np.allclose(np.radians(az), np.arctan2(a[:, 0], a[:, 1]), atol=1e-6)


def test_axis_order_east_north():
    o = ORIGINS[0]
    f = LocalFrame(o)
    lat, lon = f.to_geodetic(0.0, 1000.0)  # 1 km north
    assert float(lat) > o.lat and abs(float(lon) - o.lon) < 1e-9
    lat, lon = f.to_geodetic(1000.0, 0.0)  # 1 km east
    assert float(lon) > o.lon and abs(float(lat) - o.lat) < 1e-4
    x, y = f.to_local(o.lat, o.lon)
    assert abs(float(x)) < 1e-6 and abs(float(y)) < 1e-6
