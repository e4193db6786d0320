"""The ground stations' file loaders, written from their source code (issue 18): the loader check.

Each loader reads a file as one ground station reads it and returns what that
ground station would then upload to an ArduPilot vehicle (:class:`Loaded`:
mission with home at seq 0, fence, rally, each as the MISSION_ITEM_INT items it
sends), or raises :class:`LoadError` with the ground station's own message.
Where the notes behind docs/ground-stations.md quote the code:

- **QGroundControl** 4.4 (v4.4.0), 5.0 (the 5.0 branch point) and master
  (2026-02): ``PlanMasterController::loadFromFile`` (``.waypoints``/``.txt``
  to the text loader, anything else JSON), ``JsonHelper::validateKeys`` (a
  JSON ``null`` passes for a number in 4.4/5.0, fails on master since
  2025-12-07), ``MissionController::_loadJsonMissionFileV2``,
  ``MissionItem::load`` (7 params, the first 4 number or null),
  ``SimpleMissionItem::load`` (the altitude triple; ``AMSLAltAboveTerrain``
  checked as master's builds of 2025-12-07..17 check it: a number),
  ``GeoFenceController::load`` (version 2; no version or 1: ignored),
  ``RallyPointController::load``, ``_loadTextMissionFile`` (header split on
  spaces, 12 TAB fields, a blank or ``#`` line "corrupted"; up to 5.0 a
  take-off line is replaced by the line after it, issue 13167); uploads
  truncate ``degrees * 1e7`` (``PlanManager``), fences go polygons, circles,
  breach return (``GeoFenceManager``), rally points frame 3
  (``RallyPointManager``).
- **Mission Planner** (2026-07): ``.plan`` into Newtonsoft.Json classes
  (``MissionFile.cs``: ``int`` fields need integer literals, no ``null`` for
  ``int``/``double``), mission only, a command 0 after home ends the list;
  ``WaypointFile.ReadWaypointFile`` (``#`` lines skipped, TAB/space/comma
  split, 9 fields or fewer skipped, a blank home added when the first seq is
  not "0", its Fence / Rally modes drop the first entry); uploads truncate
  ``lat * 1e7`` and send autocontinue 1.
- **MAVProxy**: its own code: pymavlink's ``MAVWPLoader`` /
  ``MissionItemProtocol_Fence`` / ``_Rally`` ``load`` (``wp|fence|rally load``)
  and MAVProxy's ``wp_to_mission_item_int`` (truncating).
"""

from __future__ import annotations

import json
import math
import os
import re
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl.mavlink.protocol import (CMD_DO_JUMP, CMD_NAV_TAKEOFF, CMD_NAV_VTOL_TAKEOFF, CMD_NAV_WAYPOINT,
                                   FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_MISSION, LOCATION_COMMANDS,
                                   MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, MissionItem)

QGC_VERSIONS = ("4.4", "5.0", "master")
GROUND_STATIONS = tuple(f"QGC {v}" for v in QGC_VERSIONS) + ("Mission Planner", "MAVProxy")
KINDS = {MISSION_TYPE_MISSION: "mission", MISSION_TYPE_FENCE: "fence", MISSION_TYPE_RALLY: "rally"}
_TAKEOFFS = frozenset({CMD_NAV_TAKEOFF, CMD_NAV_VTOL_TAKEOFF})       # MavCmdInfoCommon.json isTakeoffCommand
_ALT_MODE_FRAME = {1: FRAME_GLOBAL_RELATIVE_ALT, 2: FRAME_GLOBAL, 3: FRAME_GLOBAL, 4: 10}  # QGC AltMode -> frame
_MP_DIGICAM = frozenset({202, 203})                                   # MP sends their x/y unscaled
_NET_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")  # float.Parse, InvariantCulture
_QT_INT = re.compile(r"^[+-]?\d+$")


class LoadError(Exception):
    """The ground station refuses the file (its message) or fails on it."""


@dataclass(frozen=True)
class Loaded:
    """What a ground station uploads after loading a file; ``kinds`` are the mission types it sets."""

    kinds: frozenset
    mission: tuple = ()
    fence: tuple = ()
    rally: tuple = ()

    def items(self, mission_type: int) -> tuple:
        return {MISSION_TYPE_MISSION: self.mission, MISSION_TYPE_FENCE: self.fence,
                MISSION_TYPE_RALLY: self.rally}[mission_type]


def _f32(v: float) -> float:
    return float(np.float32(v))


def _sent(command, frame, params, x, y, z, autocontinue, mission_type, scale: bool) -> MissionItem:
    """A MISSION_ITEM_INT as the C++/C#/Python senders build it: ``int()`` truncates ``deg * 1e7``."""
    to_int = (lambda v: int(v * 1e7)) if scale else int
    return MissionItem(int(command), int(frame), *(_f32(p) for p in params), x=to_int(x), y=to_int(y), z=_f32(z),
                       autocontinue=int(autocontinue), mission_type=mission_type)


# ------------------------------------------------------------ QGroundControl


def _qt_type(v) -> str:
    if v is None:
        return "Null"
    if isinstance(v, bool):
        return "Bool"
    if isinstance(v, (int, float)):
        return "Double"
    return {str: "String", list: "Array", dict: "Object"}[type(v)]


def _qt_to_int(v) -> int:
    """QJsonValue::toInt(): the value if it is a whole number in int range, else 0."""
    if _qt_type(v) == "Double" and float(v).is_integer() and -2**31 <= v < 2**31:
        return int(v)
    return 0


def _qt_to_double(v) -> float:
    """possibleNaNJsonValue(): null is NaN, other non-numbers 0."""
    return math.nan if v is None else float(v) if _qt_type(v) == "Double" else 0.0


def _validate(obj: dict, keys, version: str) -> None:
    """JsonHelper::validateKeys: required keys present, present keys of the right type."""
    missing = [k for k, _, required in keys if required and k not in obj]
    if missing:
        raise LoadError(f"The following required keys are missing: {', '.join(missing)}")
    for key, want, _ in keys:
        if key not in obj:
            continue
        got = _qt_type(obj[key])
        if version == "master":
            ok = got == want or (got == "Double" and want == "Null")
        else:
            ok = got == want or (got == "Null" and want == "Double")
        if not ok:
            raise LoadError(f"Incorrect value type - key:type:expected {key}:{got}:{want}")


def _qt_coordinate(v, with_alt: bool) -> tuple:
    """JsonHelper::loadGeoCoordinate: an array of exactly 2 or 3 numbers or nulls."""
    n = 3 if with_alt else 2
    if not isinstance(v, list):
        raise LoadError("value for coordinate is not array")
    if len(v) != n:
        raise LoadError(f"Coordinate array must contain {n} values")
    if any(_qt_type(c) not in ("Double", "Null") for c in v):
        raise LoadError("Coordinate array may only contain double values")
    return tuple(_qt_to_double(c) for c in v)


def _qt_json(text: str) -> dict:
    def refuse(name):
        raise LoadError(f"Unable to parse json file: {name} is not JSON")
    try:
        doc = json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as exc:
        raise LoadError(f"Unable to parse json file: {exc}") from None
    if not isinstance(doc, dict):
        raise LoadError("Root of json file is not an object")
    return doc


def _qgc_simple_item(it, version: str) -> tuple:
    """MissionItem::load + SimpleMissionItem::load: (command, frame, params[7], autoContinue, doJumpId)."""
    if not isinstance(it, dict):
        raise LoadError("Mission item is not an object")
    if "params" not in it:
        raise LoadError("V1 mission items (param1..param4) are not written by missionplan")
    if "coordinate" in it:  # _convertJsonV2ToV3 appends it to params: 10 values
        raise LoadError("params key must contains 7 values")
    _validate(it, [("type", "String", True), ("frame", "Double", True), ("command", "Double", True),
                   ("params", "Array", True), ("autoContinue", "Bool", True), ("doJumpId", "Double", False)], version)
    if it["type"] != "SimpleItem":
        raise LoadError(f"Type found: {it['type']} must be: SimpleItem")
    params = it["params"]
    if len(params) != 7:
        raise LoadError("params key must contains 7 values")
    for i, p in enumerate(params[:4]):
        if _qt_type(p) not in ("Double", "Null"):
            raise LoadError(f"Param {i + 1} incorrect type {_qt_type(p)}, must be double or null")
    command, frame = _qt_to_int(it["command"]), _qt_to_int(it["frame"])
    values = [_qt_to_double(p) for p in params]
    alt_keys = ("AltitudeMode", "Altitude", "AMSLAltAboveTerrain")
    if command in LOCATION_COMMANDS and any(k in it for k in alt_keys):
        _validate(it, [("AltitudeMode", "Double", True), ("Altitude", "Double", True),
                       ("AMSLAltAboveTerrain", "Double", True)], version)
        values[6] = _qt_to_double(it["Altitude"])
        frame = _ALT_MODE_FRAME.get(int(_qt_to_double(it["AltitudeMode"])), frame)
    jump_id = _qt_to_int(it["doJumpId"]) if "doJumpId" in it else -1
    return command, frame, values, bool(it["autoContinue"]), jump_id


def _qgc_mission(m: dict, version: str) -> tuple:
    _validate(m, [("plannedHomePosition", "Array", True), ("items", "Array", True), ("firmwareType", "Double", True),
                  ("vehicleType", "Double", False), ("cruiseSpeed", "Double", False), ("hoverSpeed", "Double", False),
                  ("globalPlanAltitudeMode", "Double", False)], version)
    lat, lon, alt = _qt_coordinate(m["plannedHomePosition"], True)
    loaded = []
    for it in m["items"]:
        if isinstance(it, dict) and it.get("type") == "ComplexItem":
            raise LoadError("ComplexItem: missionplan writes none; not modelled")
        loaded.append(_qgc_simple_item(it, version))
    for k, (command, _, values, _, _) in enumerate(loaded):
        if command == CMD_DO_JUMP:  # param1 is the target's doJumpId, re-mapped to its seq (home is 0)
            target = next((s for s, other in enumerate(loaded, start=1) if other[4] == int(values[0])), None)
            if target is None:
                raise LoadError(f"Could not find doJumpId: {int(values[0])}")
            values[0] = float(target)
    home = _sent(CMD_NAV_WAYPOINT, FRAME_GLOBAL, (0, 0, 0, 0), lat, lon, alt, 1, MISSION_TYPE_MISSION, True)
    return (home,) + tuple(_sent(c, f, v[:4], v[4], v[5], v[6], a, MISSION_TYPE_MISSION, f != FRAME_MISSION)
                           for c, f, v, a, _ in loaded)


def _qgc_fence(g: dict, version: str) -> tuple:
    if "version" not in g or _qt_to_int(g["version"]) == 1:
        return ()  # "We just ignore old version 1 or prior data": the load succeeds with no fence
    _validate(g, [("version", "Double", True), ("circles", "Array", True), ("polygons", "Array", True),
                  ("breachReturn", "Array", False)], version)
    if _qt_to_int(g["version"]) != 2:
        raise LoadError("GeoFence supports version 2")
    items = []
    circles = []
    for obj in g["polygons"]:
        if not isinstance(obj, dict):
            raise LoadError("Polygon fence is not an object")
        _validate(obj, [("version", "Double", True), ("inclusion", "Bool", True), ("polygon", "Array", True)], version)
        if _qt_to_int(obj["version"]) != 1:
            raise LoadError("GeoFence Polygon only supports version 1")
        verts = [_qt_coordinate(v, False) for v in obj["polygon"]]
        command = 5001 if obj["inclusion"] else 5002
        items += [_sent(command, FRAME_GLOBAL, (len(verts), 0, 0, 0), a, o, 0, 0, MISSION_TYPE_FENCE, True)
                  for a, o in verts]
    for obj in g["circles"]:
        if not isinstance(obj, dict):
            raise LoadError("Circle fence is not an object")
        _validate(obj, [("version", "Double", True), ("inclusion", "Bool", True), ("circle", "Object", True)], version)
        if _qt_to_int(obj["version"]) != 1:
            raise LoadError("GeoFence Circle only supports version 1")
        _validate(obj["circle"], [("center", "Array", True), ("radius", "Double", True)], version)
        a, o = _qt_coordinate(obj["circle"]["center"], False)
        circles.append(_sent(5003 if obj["inclusion"] else 5004, FRAME_GLOBAL,
                             (_qt_to_double(obj["circle"]["radius"]), 0, 0, 0), a, o, 0, 0, MISSION_TYPE_FENCE, True))
    items += circles
    if "breachReturn" in g:
        a, o, alt = _qt_coordinate(g["breachReturn"], True)
        items.append(_sent(5000, FRAME_GLOBAL_RELATIVE_ALT, (0, 0, 0, 0), a, o, alt, 0, MISSION_TYPE_FENCE, True))
    return tuple(items)


def _qgc_rally(r: dict, version: str) -> tuple:
    if "version" in r and _qt_to_int(r["version"]) == 1:
        return ()
    _validate(r, [("version", "Double", True), ("points", "Array", True)], version)
    if _qt_to_int(r["version"]) != 2:
        raise LoadError("Rally Points supports version 2")
    return tuple(_sent(5100, FRAME_GLOBAL_RELATIVE_ALT, (0, 0, 0, 0), *_qt_coordinate(p, True), 0,
                       MISSION_TYPE_RALLY, True) for p in r["points"])


def qgc_plan(text: str, version: str) -> Loaded:
    """PlanMasterController::loadFromFile of a ``.plan`` (JSON) in QGroundControl ``version``."""
    doc = _qt_json(text)
    _validate(doc, [("groundStation", "String", True)], version)
    _validate(doc, [("fileType", "String", True), ("version", "Double", True)], version)
    if doc["fileType"] != "Plan":
        raise LoadError(f"Incorrect file type key expected:Plan actual:{doc['fileType']}")
    v = _qt_to_int(doc["version"])
    if v < 1:
        raise LoadError(f"File version {v} is no longer supported")
    if v > 1:
        raise LoadError(f"File version {v} is newer than current supported version 1")
    _validate(doc, [("mission", "Object", True), ("geoFence", "Object", True), ("rallyPoints", "Object", True)],
              version)
    return Loaded(frozenset({"mission", "fence", "rally"}), _qgc_mission(doc["mission"], version),
                  _qgc_fence(doc["geoFence"], version), _qgc_rally(doc["rallyPoints"], version))


def _qt_lines(text: str) -> list[str]:
    """QTextStream::readLine over the whole file (``\\n`` or ``\\r\\n``; a final newline ends the stream)."""
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return [ln[:-1] if ln.endswith("\r") else ln for ln in lines]


def _qt_text_item(line: str | None):
    """MissionItem::load(QTextStream&): 12 TAB fields or failure (None)."""
    f = (line or "").split("\t")
    if len(f) != 12:
        return None

    def to_int(s):
        s = s.strip()
        return int(s) if _QT_INT.match(s) else 0

    def to_double(s):
        try:
            return float(s.strip())
        except ValueError:
            return 0.0
    return (to_int(f[3]), to_int(f[2]), [to_double(s) for s in f[4:11]], to_int(f[11]) == 1)


def qgc_waypoints(text: str, version: str) -> Loaded:
    """MissionController::_loadTextMissionFile of a ``QGC WPL 110`` file in QGroundControl ``version``."""
    lines = _qt_lines(text)
    header = lines[0].split(" ") if lines else []
    if len(header) != 3 or header[:2] != ["QGC", "WPL"] or header[2] not in ("110", "120"):
        raise LoadError("The mission file is not compatible with this version of QGroundControl.")
    if header[2] != "110":
        raise LoadError("QGC WPL 120 is not written by missionplan; not modelled")
    rest = iter(lines[1:])
    home, items = None, []
    for line in rest:
        item = _qt_text_item(line)
        if item is None:
            raise LoadError("The mission file is corrupted.")
        if home is None:
            home = item[2][4:7]
            continue
        if item[0] in _TAKEOFFS and version != "master":
            # issue 13167: the TakeoffMissionItem loads the NEXT line; its result is not checked
            item = _qt_text_item(next(rest, None)) or (CMD_NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT, [0.0] * 7, True)
        items.append(item)
    if home is None:
        return Loaded(frozenset({"mission"}))
    sent = [_sent(CMD_NAV_WAYPOINT, FRAME_GLOBAL, (0, 0, 0, 0), *home, 1, MISSION_TYPE_MISSION, True)]
    sent += [_sent(c, f, v[:4], v[4], v[5], v[6], a, MISSION_TYPE_MISSION, f != FRAME_MISSION) for c, f, v, a in items]
    return Loaded(frozenset({"mission"}), tuple(sent))


# ------------------------------------------------------------ Mission Planner

#: MissionFile.cs: the C# types Newtonsoft.Json fills (unknown keys are ignored)
_MP_CLASSES = {
    "RootObject": {"fileType": "string", "geoFence": "GeoFence", "groundStation": "string", "mission": "Mission",
                   "rallyPoints": "RallyPoints", "version": "int"},
    "Mission": {"cruiseSpeed": "int", "firmwareType": "int", "hoverSpeed": "int", "items": "List<Item>",
                "plannedHomePosition": "List<double>", "vehicleType": "int", "version": "int"},
    "Item": {"autoContinue": "bool", "command": "int", "doJumpId": "int", "frame": "int", "params": "List<double?>",
             "type": "string", "angle": "int?", "complexItemType": "string", "entryLocation": "int?",
             "flyAlternateTransects": "bool?", "polygon": "List<List<double?>>", "splitConcavePolygons": "bool?",
             "version": "int?"},
    "GeoFence": {"circles": "List<Circle>", "polygons": "List<Polygon>", "version": "int"},
    "Circle": {"circle": "Circle2", "inclusion": "bool", "version": "int"},
    "Circle2": {"center": "List<double>", "radius": "double"},
    "Polygon": {"inclusion": "bool", "polygon": "List<List<double>>", "version": "int"},
    "RallyPoints": {"points": "List<List<double>>", "version": "int"},
}


def _newtonsoft(value, cs_type: str, path: str) -> None:
    """JsonConvert.DeserializeObject<RootObject>: raise where Newtonsoft.Json throws."""
    nullable = cs_type.endswith("?")
    base = cs_type.rstrip("?")
    if value is None:
        if base in ("int", "double", "bool") and not nullable:
            raise LoadError(f"Error converting value {{null}} to type 'System.{base.title()}'. Path '{path}'")
        return
    if base == "int":
        # JsonTextReader.ReadAsInt32 parses the number's text: "10.0" and "1e1" are not integers
        if isinstance(value, bool) or not isinstance(value, int):
            raise LoadError(f"Input string '{json.dumps(value)}' is not a valid integer. Path '{path}'")
        if not -2**31 <= value < 2**31:
            raise LoadError(f"JSON integer {value} is too large or small for an Int32. Path '{path}'")
    elif base == "double":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise LoadError(f"Could not convert to double: {json.dumps(value)}. Path '{path}'")
    elif base == "bool":
        if not isinstance(value, bool):
            raise LoadError(f"Could not convert to boolean: {json.dumps(value)}. Path '{path}'")
    elif base == "string":
        if isinstance(value, (list, dict)):
            raise LoadError(f"Unexpected character while parsing a string. Path '{path}'")
    elif base.startswith("List<"):
        if not isinstance(value, list):
            raise LoadError(f"Cannot deserialize the current JSON object into type '{base}'. Path '{path}'")
        for i, v in enumerate(value):
            _newtonsoft(v, base[5:-1], f"{path}[{i}]")
    else:
        if not isinstance(value, dict):
            raise LoadError(f"Cannot deserialize into type '{base}'. Path '{path}'")
        for key, sub in _MP_CLASSES[base].items():
            if key in value:
                _newtonsoft(value[key], sub, f"{path}.{key}" if path else key)


def _mp_upload(rows, mission_type: int) -> tuple:
    """MAVLinkInterface.setWP: frame and params as loaded, x/y truncated, autocontinue 1."""
    return tuple(_sent(r["id"], r["frame"], r["p"], r["lat"], r["lng"], r["alt"], 1, mission_type,
                       r["id"] not in _MP_DIGICAM) for r in rows)


def _mp_mission_rows(rows: list) -> list:
    """FlightPlanner.processToScreen: row 0 is home; a command 0 after it ends the list."""
    end = next((i for i, r in enumerate(rows) if i > 0 and r["id"] == 0), len(rows))
    rows = rows[:end]
    if rows:
        rows[0] = dict(rows[0], id=CMD_NAV_WAYPOINT, frame=FRAME_GLOBAL, p=(0, 0, 0, 0))
    return rows


def mission_planner_plan(text: str) -> Loaded:
    """FlightPlanner "Load WP File" of a ``.plan``: MissionFile.ReadFile + ConvertToLocationwps (mission only)."""
    if not text.lstrip("\ufeff").startswith("{"):
        raise LoadError("first line does not start with '{': read as a waypoint file")
    try:
        doc = json.loads(text.lstrip("\ufeff"))
    except json.JSONDecodeError as exc:
        raise LoadError(f"JsonReaderException: {exc}") from None
    _newtonsoft(doc, "RootObject", "")
    m = doc.get("mission") or {}
    home = m.get("plannedHomePosition")
    if home is None or len(home) < 3:
        raise LoadError("ArgumentOutOfRangeException: plannedHomePosition needs 3 values")
    rows = [{"id": 0, "frame": 0, "p": (0, 0, 0, 0), "lat": home[0], "lng": home[1], "alt": home[2]}]
    for it in m.get("items") or []:
        if it.get("type") != "SimpleItem":
            if it.get("type") == "ComplexItem":
                raise LoadError("ComplexItem: missionplan writes none; not modelled")
            continue
        p = it.get("params") or []
        if len(p) < 7:
            raise LoadError("ArgumentOutOfRangeException: params needs 7 values")
        p = [0.0 if v is None else float(v) for v in p]
        rows.append({"id": int(it.get("command", 0)) & 0xFFFF, "frame": int(it.get("frame", 0)) & 0xFF,
                     "p": tuple(p[:4]), "lat": p[4], "lng": p[5], "alt": p[6]})
    return Loaded(frozenset({"mission"}), _mp_upload(_mp_mission_rows(rows), MISSION_TYPE_MISSION))


def _mp_read_waypoint_file(text: str) -> list:
    """WaypointFile.ReadWaypointFile."""
    lines = text.lstrip("\ufeff").splitlines()
    if not lines or "QGC WPL" not in lines[0]:
        raise LoadError("Invalid Waypoint file")
    rows = []
    for line in lines[1:]:
        if line.startswith("#"):
            continue
        f = [s for s in re.split(r"[\t ,]", line) if s]
        if len(f) <= 9:
            continue
        if len(f) == 10:  # items[10] (the altitude) is out of range
            raise LoadError(f"Line invalid\n{line}")
        if not rows and f[0] != "0":
            rows.append({"id": 0, "frame": 0, "p": (0, 0, 0, 0), "lat": 0.0, "lng": 0.0, "alt": 0.0})
        if not f[3].isdigit():
            raise LoadError(f"command {f[3]!r}: missionplan writes numbers; names are not modelled")
        if not f[2].isdigit() or not all(_NET_NUMBER.match(s) for s in f[4:11]):
            raise LoadError(f"Line invalid\n{line}")
        cmd = int(f[3])
        rows.append({"id": 0 if cmd == 99 else cmd, "frame": int(f[2]), "p": tuple(float(s) for s in f[4:8]),
                     "lat": float(f[8]), "lng": float(f[9]), "alt": float(f[10])})
    return rows


def mission_planner_waypoints(text: str, mission_type: int = MISSION_TYPE_MISSION) -> Loaded:
    """FlightPlanner "Load WP File" of a WPL file with the plan screen in Mission, Fence or Rally mode."""
    rows = _mp_read_waypoint_file(text)
    if mission_type == MISSION_TYPE_MISSION:
        return Loaded(frozenset({"mission"}), _mp_upload(_mp_mission_rows(rows), mission_type))
    if not rows:
        raise LoadError("ArgumentOutOfRangeException: RemoveAt(0) of an empty list")
    kind = KINDS[mission_type]
    return Loaded(frozenset({kind}), **{kind: _mp_upload(rows[1:], mission_type)})


# ------------------------------------------------------------ MAVProxy


@contextmanager
def _mavlink2():
    """pymavlink's loaders need MAVLink 2 (MAVProxy sets MAVLINK20); restore the dialect afterwards."""
    from pymavlink import mavutil
    old, prev = os.environ.get("MAVLINK20"), mavutil.current_dialect
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("ardupilotmega")
    try:
        yield mavutil
    finally:
        if old is None:
            os.environ.pop("MAVLINK20", None)
        else:
            os.environ["MAVLINK20"] = old
        mavutil.set_dialect(prev)


def mavproxy(path: str | Path, mission_type: int = MISSION_TYPE_MISSION) -> Loaded:
    """MAVProxy's ``wp load`` / ``fence load`` / ``rally load`` of ``path``: its loader and its converter."""
    from pymavlink import mavwp
    from MAVProxy.modules.lib.mission_item_protocol import MissionItemProtocolModule

    loader = {MISSION_TYPE_MISSION: mavwp.MAVWPLoader, MISSION_TYPE_FENCE: mavwp.MissionItemProtocol_Fence,
              MISSION_TYPE_RALLY: mavwp.MissionItemProtocol_Rally}[mission_type]()

    class Module:  # the two methods of MissionItemProtocolModule the conversion uses, unbound
        has_location = MissionItemProtocolModule.has_location
        wp_to_mission_item_int = MissionItemProtocolModule.wp_to_mission_item_int

    with _mavlink2():
        try:
            loader.load(str(path))
        except Exception as exc:  # MAVProxy prints "Unable to load %s - %s" and sends nothing
            command = {MISSION_TYPE_MISSION: "wp"}.get(mission_type, KINDS[mission_type])
            raise LoadError(f"{command} load: {exc}") from None
        sent = [Module().wp_to_mission_item_int(w) for w in loader.wpoints]
    items = tuple(MissionItem(w.command, w.frame, *(_f32(p) for p in (w.param1, w.param2, w.param3, w.param4)),
                              x=int(w.x), y=int(w.y), z=_f32(w.z), autocontinue=int(w.autocontinue),
                              mission_type=mission_type) for w in sent)
    kind = KINDS[mission_type]
    return Loaded(frozenset({kind}), **{kind: items})
