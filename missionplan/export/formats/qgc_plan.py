"""QGroundControl ``.plan`` files (issue 4, Build 5; QGC dev guide, "Plan File Format").

Top level ``{"fileType": "Plan", "version": 1, "groundStation", "mission",
"geoFence", "rallyPoints"}``:

- ``mission`` (version 2): ``firmwareType`` 3 (ArduPilot), ``vehicleType``
  2 quad / 1 fixed wing, ``cruiseSpeed``, ``hoverSpeed``,
  ``globalPlanAltitudeMode``, ``plannedHomePosition`` [lat, lon, alt AMSL] (the
  item at seq 0, not listed in ``items``), and ``items``: ``{"type":
  "SimpleItem", "autoContinue", "command", "doJumpId" (= seq), "frame",
  "params" (7: params 1-4, lat, lon, alt; null for NaN)}``, plus ``Altitude``,
  ``AltitudeMode`` (1 relative, 2 AMSL) and ``AMSLAltAboveTerrain`` on items
  with a position;
- ``geoFence`` (version 2): ``polygons`` ``[{"inclusion", "polygon": [[lat,
  lon], ...], "version": 1}]`` and ``circles`` ``[{"inclusion", "circle":
  {"center": [lat, lon], "radius"}, "version": 1}]``;
- ``rallyPoints`` (version 2): ``points`` ``[[lat, lon, alt], ...]`` (relative).

Written so that QGroundControl 4.4, 5.0 and master and Mission Planner all
load it (docs/ground-stations.md; checked by tests/helpers/gcs_loaders.py):
Mission Planner reads the file into C# classes whose ``version``,
``firmwareType``, ``vehicleType``, ``cruiseSpeed``, ``hoverSpeed``,
``command``, ``frame`` and ``doJumpId`` are ``int`` and refuses ``10.0`` for
them, so those are JSON integers (the speeds rounded: they only feed QGC's
time estimate; the flown speed is in the DO_CHANGE_SPEED items and the
manifest). ``null`` appears only inside ``params`` (a NaN): QGroundControl
master refuses it for ``Altitude`` and (builds of December 2025)
``AMSLAltAboveTerrain``, which is written as the altitude (every QGC reads
``Altitude`` into it anyway), and Mission Planner refuses it in coordinates.
Degrees are nudged for the ground stations' truncation (:mod:`._frames`).
Mission Planner imports only the mission of a ``.plan``; it reads fence and
rally from the ``-fence`` / ``-rally`` ``.waypoints`` (:mod:`.wpl`).

Frames follow :mod:`._frames` (files hold 3/0, missions 6/5).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from missionplan.core.errors import InputError
from missionplan.core.fileio import atomic_write_json, read_json
from sitl.mavlink.protocol import CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_RALLY_POINT, CMD_NAV_WAYPOINT, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, MAV_TYPE_FIXED_WING, MAV_TYPE_QUADROTOR, MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, MissionItem, deg_to_int
from missionplan.export.mission import VehicleMission
from missionplan.export.formats._frames import GLOBAL_FRAMES, file_degrees, from_file_frame, to_file_frame

FIRMWARE_ARDUPILOT = 3
GROUND_STATION = "missionplan"
ALT_MODE_RELATIVE = 1
ALT_MODE_AMSL = 2
_VEHICLE_TYPE = {"copter": MAV_TYPE_QUADROTOR, "plane": MAV_TYPE_FIXED_WING}
_TYPE_NAME = {MAV_TYPE_QUADROTOR: "copter", MAV_TYPE_FIXED_WING: "plane"}


def _jnum(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _latlon(it: MissionItem) -> list[float]:
    return [file_degrees(it.x), file_degrees(it.y)]


def _item_doc(seq: int, it: MissionItem) -> dict[str, Any]:
    glob = it.frame in GLOBAL_FRAMES
    x = file_degrees(it.x) if glob else float(it.x)
    y = file_degrees(it.y) if glob else float(it.y)
    doc: dict[str, Any] = {
        "autoContinue": bool(it.autocontinue),
        "command": int(it.command),
        "doJumpId": seq,
        "frame": to_file_frame(it.frame),
        "params": [_jnum(p) for p in it.params] + [_jnum(x), _jnum(y), _jnum(it.z)],
        "type": "SimpleItem",
    }
    if glob and (it.x or it.y) and math.isfinite(it.z):
        doc["AMSLAltAboveTerrain"] = float(it.z)
        doc["Altitude"] = float(it.z)
        doc["AltitudeMode"] = ALT_MODE_RELATIVE if to_file_frame(it.frame) == FRAME_GLOBAL_RELATIVE_ALT else ALT_MODE_AMSL
    return doc


def _fence_doc(fence: tuple[MissionItem, ...]) -> dict[str, Any]:
    polygons, circles = [], []
    i = 0
    while i < len(fence):  # a polygon is a run of vertex items whose param1 is the vertex count
        it = fence[i]
        if it.command in (CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            n = max(int(it.param1), 1)
            run = fence[i:i + n]
            polygons.append({"inclusion": it.command == CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                             "polygon": [_latlon(v) for v in run], "version": 1})
            i += n
        elif it.command in (CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            circles.append({"circle": {"center": _latlon(it), "radius": float(it.param1)},
                            "inclusion": it.command == CMD_NAV_FENCE_CIRCLE_INCLUSION, "version": 1})
            i += 1
        else:
            i += 1  # return points etc. have no place in a v2 geoFence
    return {"circles": circles, "polygons": polygons, "version": 2}


def _speed(v: float) -> int:
    """A speed as Mission Planner's ``int`` fields take it (module doc): whole m/s, at least 1."""
    return max(1, int(round(v)))


def plan_document(vm: VehicleMission) -> dict[str, Any]:
    """The ``.plan`` JSON document of one vehicle's mission, fence and rally points."""
    home = vm.mission[0]
    rel = any(it.frame == 6 for it in vm.mission[1:])
    return {
        "fileType": "Plan",
        "geoFence": _fence_doc(vm.fence),
        "groundStation": GROUND_STATION,
        "mission": {
            "cruiseSpeed": _speed(vm.cruise_speed_m_s),
            "firmwareType": FIRMWARE_ARDUPILOT,
            "globalPlanAltitudeMode": ALT_MODE_RELATIVE if rel else ALT_MODE_AMSL,
            "hoverSpeed": _speed(vm.cruise_speed_m_s),
            "items": [_item_doc(seq, it) for seq, it in enumerate(vm.mission) if seq > 0],
            "plannedHomePosition": [*_latlon(home), float(home.z)],
            "vehicleType": _VEHICLE_TYPE.get(vm.vehicle_type, MAV_TYPE_QUADROTOR),
            "version": 2,
        },
        "rallyPoints": {"points": [[*_latlon(r), float(r.z)] for r in vm.rally], "version": 2},
        "version": 1,
    }


def write_qgc_plan(vm: VehicleMission, path: str | Path) -> Path:
    """Write a vehicle's ``.plan`` file atomically."""
    return atomic_write_json(path, plan_document(vm))


# ------------------------------------------------------------------- reading


class _Doc:
    """Typed access to a JSON object that raises InputError naming file and field."""

    def __init__(self, path: Path, obj: Any, name: str):
        self.path, self.obj, self.name = path, obj, name
        if not isinstance(obj, dict):
            raise InputError(path, name or None, f"must be an object, got {type(obj).__name__}")

    def get(self, key: str, kind, required: bool = True, default: Any = None) -> Any:
        field = f"{self.name}.{key}" if self.name else key
        if key not in self.obj:
            if required:
                raise InputError(self.path, field, "missing")
            return default
        val = self.obj[key]
        if kind is float:
            ok = isinstance(val, (int, float)) and not isinstance(val, bool)
        elif kind is int:
            ok = isinstance(val, int) and not isinstance(val, bool)
        else:
            ok = isinstance(val, kind)
        if not ok:
            raise InputError(self.path, field, f"must be {getattr(kind, '__name__', kind)}, got {val!r:.60}")
        return val

    def sub(self, key: str, required: bool = True) -> "_Doc":
        return _Doc(self.path, self.get(key, dict, required, {}), f"{self.name}.{key}" if self.name else key)


def _coords(path: Path, field: str, val: Any, n: int) -> list[float]:
    if not isinstance(val, list) or len(val) < n or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in val[:n]):
        raise InputError(path, field, f"must be a list of {n} finite numbers, got {val!r:.60}")
    if not (-90 <= val[0] <= 90 and -180 <= val[1] <= 180):
        raise InputError(path, field, f"lat/lon {val[0]}, {val[1]} out of range")
    return [float(v) for v in val[:n]]


def _param(path: Path, field: str, v: Any) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(path, field, f"must be a number or null, got {v!r:.40}")
    return float(v)


def read_qgc_plan(path: str | Path, vehicle_id: int = 0) -> VehicleMission:
    """Read a ``.plan`` file back into a :class:`VehicleMission` (home from ``plannedHomePosition``)."""
    path = Path(path)
    raw = read_json(path, InputError)
    top = _Doc(path, raw, "")
    if top.get("fileType", str) != "Plan":
        raise InputError(path, "fileType", f"must be 'Plan', got {raw.get('fileType')!r}")
    mis = top.sub("mission")
    home = _coords(path, "mission.plannedHomePosition", mis.get("plannedHomePosition", list), 3)
    items = [MissionItem(CMD_NAV_WAYPOINT, FRAME_GLOBAL, x=deg_to_int(home[0]), y=deg_to_int(home[1]), z=home[2])]
    for i, it in enumerate(mis.get("items", list)):
        d = _Doc(path, it, f"mission.items[{i}]")
        kind = d.get("type", str)
        if kind != "SimpleItem":
            raise InputError(path, f"mission.items[{i}].type", f"only SimpleItem is supported, got {kind!r}")
        params = d.get("params", list)
        if len(params) != 7:
            raise InputError(path, f"mission.items[{i}].params", f"must hold 7 values, got {len(params)}")
        p = [_param(path, f"mission.items[{i}].params[{k}]", v) for k, v in enumerate(params)]
        frame = d.get("frame", int)
        glob = frame in GLOBAL_FRAMES
        x = 0.0 if math.isnan(p[4]) else p[4]
        y = 0.0 if math.isnan(p[5]) else p[5]
        items.append(MissionItem(
            command=d.get("command", int), frame=from_file_frame(frame), param1=p[0], param2=p[1], param3=p[2],
            param4=p[3], x=deg_to_int(x) if glob else int(round(x)), y=deg_to_int(y) if glob else int(round(y)),
            z=0.0 if math.isnan(p[6]) else p[6], autocontinue=int(bool(d.get("autoContinue", bool, False, True))),
            mission_type=MISSION_TYPE_MISSION))
    fence: list[MissionItem] = []
    geo = top.sub("geoFence", required=False)
    if geo.obj:
        ver = geo.get("version", int)
        if ver != 2:
            raise InputError(path, "geoFence.version", f"only version 2 is supported, got {ver}")
        for i, poly in enumerate(geo.get("polygons", list, False, [])):
            d = _Doc(path, poly, f"geoFence.polygons[{i}]")
            inc = d.get("inclusion", bool)
            verts = d.get("polygon", list)
            if len(verts) < 3:
                raise InputError(path, f"geoFence.polygons[{i}].polygon", f"needs >= 3 vertices, got {len(verts)}")
            cmd = CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inc else CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
            for k, v in enumerate(verts):
                lat, lon = _coords(path, f"geoFence.polygons[{i}].polygon[{k}]", v, 2)
                fence.append(MissionItem(cmd, FRAME_GLOBAL, param1=float(len(verts)), x=deg_to_int(lat),
                                         y=deg_to_int(lon), autocontinue=0, mission_type=MISSION_TYPE_FENCE))
        for i, circ in enumerate(geo.get("circles", list, False, [])):
            d = _Doc(path, circ, f"geoFence.circles[{i}]")
            inc = d.get("inclusion", bool)
            c = d.sub("circle")
            lat, lon = _coords(path, f"geoFence.circles[{i}].circle.center", c.get("center", list), 2)
            radius = c.get("radius", float)
            if not (radius > 0 and math.isfinite(radius)):
                raise InputError(path, f"geoFence.circles[{i}].circle.radius", f"must be > 0, got {radius!r}")
            cmd = CMD_NAV_FENCE_CIRCLE_INCLUSION if inc else CMD_NAV_FENCE_CIRCLE_EXCLUSION
            fence.append(MissionItem(cmd, FRAME_GLOBAL, param1=float(radius), x=deg_to_int(lat), y=deg_to_int(lon),
                                     autocontinue=0, mission_type=MISSION_TYPE_FENCE))
    rally: list[MissionItem] = []
    rp = top.sub("rallyPoints", required=False)
    if rp.obj:
        ver = rp.get("version", int)
        if ver != 2:
            raise InputError(path, "rallyPoints.version", f"only version 2 is supported, got {ver}")
        for i, pt in enumerate(rp.get("points", list, False, [])):
            lat, lon, alt = _coords(path, f"rallyPoints.points[{i}]", pt, 3)
            rally.append(MissionItem(CMD_NAV_RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, x=deg_to_int(lat),
                                     y=deg_to_int(lon), z=alt, autocontinue=0, mission_type=MISSION_TYPE_RALLY))
    vtype = mis.get("vehicleType", int, False, MAV_TYPE_QUADROTOR)
    cruise = mis.get("hoverSpeed" if vtype == MAV_TYPE_QUADROTOR else "cruiseSpeed", float, False, 0.0)
    return VehicleMission(vehicle_id=vehicle_id, mission=tuple(items), fence=tuple(fence), rally=tuple(rally),
                          vehicle_type=_TYPE_NAME.get(vtype, "copter"), cruise_speed_m_s=float(cruise))
