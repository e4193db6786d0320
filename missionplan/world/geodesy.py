"""Grid metres <-> WGS84 through a local projection centred on the area origin.

Spec: scenario-and-plan.md, "Coordinates": the grid's metres are east (x) and
north (y) of ``area.origin``. The projection is an azimuthal equidistant one
on the WGS84 ellipsoid, centred on the origin, with ``always_xy=True`` (so
axis order is always (x=east, y=north) and (lon, lat)): distances and bearings
from the origin are exact, and across a few kilometres the scale error is
below 1e-6 (checked against :class:`pyproj.Geod` in the tests).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pyproj import Geod, Transformer

from missionplan.core.scenario import Origin

GEOD = Geod(ellps="WGS84")
"""The WGS84 ellipsoid for geodesic distances (pyproj.Geod)."""


@dataclass(frozen=True)
class LocalFrame:
    """A local east-north frame in metres centred on ``origin`` (issue 4, "Geodesy").

    ``to_geodetic(x, y) -> (lat, lon)`` and ``to_local(lat, lon) -> (x, y)``
    accept scalars or arrays of any shape and are exact inverses (to < 1e-6 m).
    """

    origin: Origin
    _fwd: Transformer = field(init=False, repr=False, compare=False)
    _inv: Transformer = field(init=False, repr=False, compare=False)

    @property
    def crs(self) -> str:
        """The frame as a PROJ string (for rasterio and pyproj)."""
        return (f"+proj=aeqd +lat_0={self.origin.lat!r} +lon_0={self.origin.lon!r} "
                "+x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs")

    def __post_init__(self) -> None:
        crs = self.crs
        object.__setattr__(self, "_fwd", Transformer.from_crs(crs, "EPSG:4326", always_xy=True))
        object.__setattr__(self, "_inv", Transformer.from_crs("EPSG:4326", crs, always_xy=True))

    def to_geodetic(self, x_m, y_m) -> tuple[np.ndarray, np.ndarray]:
        """Local metres (east, north of the origin) to WGS84 (lat, lon) degrees."""
        lon, lat = self._fwd.transform(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float))
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)

    def to_local(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 (lat, lon) degrees to local metres (east, north of the origin)."""
        x, y = self._inv.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_int(self, x_m, y_m) -> tuple[np.ndarray, np.ndarray]:
        """Local metres to MAVLink's lat/lon as int 1e7, rounded (MISSION_ITEM_INT x, y)."""
        lat, lon = self.to_geodetic(x_m, y_m)
        return np.rint(lat * 1e7).astype(np.int64), np.rint(lon * 1e7).astype(np.int64)

    def from_int(self, x_int, y_int) -> tuple[np.ndarray, np.ndarray]:
        """MAVLink int 1e7 lat/lon back to local metres."""
        return self.to_local(np.asarray(x_int, dtype=float) / 1e7, np.asarray(y_int, dtype=float) / 1e7)


def geodesic_distance_m(lat1, lon1, lat2, lon2) -> np.ndarray:
    """Geodesic distance in metres on WGS84 between points (vectorised, pyproj.Geod.inv)."""
    shape = np.broadcast(np.asarray(lat1), np.asarray(lon1), np.asarray(lat2), np.asarray(lon2)).shape
    b = [np.broadcast_to(np.asarray(a, dtype=float), shape).ravel() for a in (lon1, lat1, lon2, lat2)]
    _, _, dist = GEOD.inv(b[0], b[1], b[2], b[3])
    return np.asarray(dist, dtype=float).reshape(shape)
