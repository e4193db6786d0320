"""Geofence from fence items (MAVLink "Mission Protocol", fence items 5001-5004) and breach tests.

Inclusion polygons/circles: the vehicle must be inside every one; exclusion
polygons/circles: outside all. Geometry is done in a local tangent plane at
the vehicle (equirectangular, good to centimetres over a few km).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.mavlink.protocol import CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_FENCE_RETURN_POINT

EARTH_R = 6378137.0


@dataclass(frozen=True)
class Zone:
    """One fence zone: a polygon (lat/lon vertices) or a circle (centre, radius m)."""

    inclusion: bool
    lat: np.ndarray  # polygon vertices, or the circle centre (1 element)
    lon: np.ndarray
    radius_m: float = 0.0

    @property
    def is_circle(self) -> bool:
        """Whether the zone is a circle (else a polygon)."""
        return self.radius_m > 0

    def contains(self, lat: float, lon: float) -> bool:
        """Whether (lat, lon) lies inside the zone."""
        k = math.cos(math.radians(lat))
        x = np.radians(self.lon - lon) * EARTH_R * k
        y = np.radians(self.lat - lat) * EARTH_R
        if self.is_circle:
            return float(np.hypot(x[0], y[0])) <= self.radius_m
        # ray casting from the origin (the point) towards +x
        x2, y2 = np.roll(x, -1), np.roll(y, -1)
        crosses = (y > 0) != (y2 > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = x + (0 - y) * (x2 - x) / (y2 - y)
        return bool(np.count_nonzero(crosses & (xi > 0)) % 2)


def parse_fence(items) -> tuple[list[Zone], str | None]:
    """Zones from fence items, and an error text when the fence is invalid (pre-arm check)."""
    zones: list[Zone] = []
    i, n = 0, len(items)
    while i < n:
        it = items[i]
        c = it.command
        if c in (CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            cnt = int(it.param1)
            if cnt < 3:
                return zones, "Fence: polygon needs 3 vertices"
            group = items[i:i + cnt]
            if len(group) < cnt or any(g.command != c or int(g.param1) != cnt for g in group):
                return zones, "Fence: polygon vertex count mismatch"
            zones.append(Zone(c == CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, np.array([g.x / 1e7 for g in group]),
                              np.array([g.y / 1e7 for g in group])))
            i += cnt
        elif c in (CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            if not it.param1 > 0:
                return zones, "Fence: circle radius must be positive"
            zones.append(Zone(c == CMD_NAV_FENCE_CIRCLE_INCLUSION, np.array([it.x / 1e7]), np.array([it.y / 1e7]),
                              float(it.param1)))
            i += 1
        elif c == CMD_NAV_FENCE_RETURN_POINT:
            i += 1
        else:
            return zones, f"Fence: unsupported item {c}"
    return zones, None


def breached(zones, lat: float, lon: float) -> bool:
    """Outside an inclusion zone or inside an exclusion zone."""
    for z in zones:
        if z.contains(lat, lon) != z.inclusion:
            return True
    return False
