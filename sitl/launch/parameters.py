"""What each ArduPilot SITL instance starts with: its ``--home`` and its parameter file (issue 7, part 2).

:class:`SITLHome` is one instance's ``--home LAT,LON,ALT,YAW`` and system id
(:func:`homes_from_missions` reads them from exported missions); :func:`mission_params`
are the parameters a mission's cruise speed needs, written by :func:`format_parm` as the
extra ``--defaults`` file loaded after ArduPilot's base file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Mapping

from missionplan.export.mission import VehicleMission

from sitl.launch.locate import BINARY_NAMES

HOME_YAW_MIN_M = 5.0       # homes_from_missions: ignore positions closer than this to home
_M_PER_DEG = 111_319.49    # metres per degree of latitude (for a bearing only)


@dataclass(frozen=True)
class SITLHome:
    """Where one instance starts: ``--home LAT,LON,ALT,YAW`` (ALT metres AMSL, YAW compass deg, 0 = north)."""

    sysid: int
    lat: float
    lon: float
    alt_amsl_m: float
    yaw_deg: float = 0.0

    def arg(self) -> str:
        """The ``--home`` argument (notes: ``--home LAT,LON,ALT,YAW``)."""
        return f"{self.lat:.7f},{self.lon:.7f},{self.alt_amsl_m:.2f},{self.yaw_deg % 360.0:.1f}"



def compass_yaw_deg(heading_deg: float) -> float:
    """Plan heading (0 = east, CCW; spec "Headings") to compass yaw for ``--home`` (0 = north, CW)."""
    return (90.0 - float(heading_deg)) % 360.0


def mission_params(vehicle: str, speed_m_s: float | None) -> dict[str, float]:
    """Parameters that let the vehicle fly the planned cruise speed (notes: "Running SITL", last bullet).

    Copter: WPNAV_SPEED in cm/s; ANGLE_MAX raised above the stock 30 deg when
    the speed needs it (the stock quad tops out at about 10.3 m/s at 30 deg and
    flew 15 m/s at 45 deg: ``v ~ tan(angle)**0.685`` fitted to those two
    points, with 15 % margin, clamped to 30..70 deg). Plane: AIRSPEED_CRUISE
    in m/s, with AIRSPEED_MAX / AIRSPEED_MIN widened when the speed is outside
    the stock 9..22 m/s.
    """
    if speed_m_s is None:
        return {}
    v = float(speed_m_s)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"speed_m_s must be a positive number, got {speed_m_s!r}")
    if vehicle == "copter":
        params = {"WPNAV_SPEED": round(v * 100.0)}
        need = 1.15 * v
        if need > 10.3:
            tan_a = math.tan(math.radians(30.0)) * (need / 10.3) ** (1.0 / 0.685)
            angle = min(70.0, math.degrees(math.atan(tan_a)))
            params["ANGLE_MAX"] = int(math.ceil(angle)) * 100  # centidegrees, whole degrees
        return params
    if vehicle == "plane":
        params = {"AIRSPEED_CRUISE": round(v, 2)}
        if v > 22.0:
            params["AIRSPEED_MAX"] = round(v * 1.25, 1)
        if v < 9.0:
            params["AIRSPEED_MIN"] = round(max(v * 0.8, 1.0), 1)
        return params
    raise ValueError(f"vehicle must be one of {sorted(BINARY_NAMES)}, got {vehicle!r}")


def format_parm(params: Mapping[str, float]) -> str:
    """A parameter file as ``--defaults`` reads it: ``NAME VALUE`` per line."""
    lines = ["# written by missionplan (sitl/launch/parameters.py): parameters the mission needs"]
    for name, value in params.items():
        if not name or any(c.isspace() for c in name):
            raise ValueError(f"bad parameter name {name!r}")
        fval = float(value)
        lines.append(f"{name} {int(fval) if fval.is_integer() else repr(fval)}")
    return "\n".join(lines) + "\n"


def homes_from_missions(missions: Iterable[VehicleMission]) -> list[SITLHome]:
    """One :class:`SITLHome` per mission: seq 0 (home, AMSL), yawed along the first leg flown.

    The yaw is the compass bearing from home to the first later position more
    than HOME_YAW_MIN_M away (the start cell, or the first leg when home is the start cell).
    """
    homes = []
    for vm in missions:
        h = vm.home
        yaw = 0.0
        coslat = math.cos(math.radians(h.lat))
        for it in vm.mission[1:]:
            if not it.is_nav or (it.x == 0 and it.y == 0):
                continue
            dn = (it.lat - h.lat) * _M_PER_DEG
            de = (it.lon - h.lon) * _M_PER_DEG * coslat
            if math.hypot(dn, de) > HOME_YAW_MIN_M:
                yaw = math.degrees(math.atan2(de, dn)) % 360.0
                break
        homes.append(SITLHome(int(vm.vehicle_id), h.lat, h.lon, float(h.z), yaw))
    return homes

