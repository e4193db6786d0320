"""``QGC WPL 110`` text files: the mission for Mission Planner, QGroundControl and MAVProxy, fence and rally.

One header line ``QGC WPL 110``, then one line of 12 TAB-separated columns per
item: seq, current, frame, command, param1-4, lat, lon, alt, autocontinue
(mavlink.io, "File Formats"). lat/lon carry 8 decimals nudged off the int32
value so that the ground stations' truncation lands on it (:mod:`._frames`),
params 8 decimals, alt 6. No blank lines: QGroundControl calls a file with one
"corrupted". What each loader does with these files: docs/ground-stations.md.

- **Mission** (``vehicle-<id>.waypoints``, :func:`wpl_text`): line 2 is home
  (seq 0, current 1, MAV_FRAME_GLOBAL), the items follow as seq 1..N. Every
  take-off (NAV_TAKEOFF, NAV_VTOL_TAKEOFF) is preceded by a copy of itself
  whose seq column starts with ``#``: QGroundControl up to 5.0.x reads the line
  after a take-off line in place of the take-off's own (its issue 13167), so
  it skips the copy and loads the real take-off; Mission Planner and MAVProxy
  skip ``#`` lines; QGroundControl master (fixed) loads both, two identical
  take-offs. No item order or encoding loads the same in all of them.
- **Fence / rally** (``vehicle-<id>-fence.waypoints``, ``-rally.waypoints``,
  :func:`items_wpl_text`): only MAV_CMD_NAV_FENCE_* or NAV_RALLY_POINT items,
  seq from 1 and no home line. MAVProxy's ``fence load`` / ``rally load``
  upload every line; Mission Planner, in its Fence or Rally plan mode, drops the
  first item it reads, which for a first seq other than "0" is the blank home
  it put in front. Both get the same items.
"""

from __future__ import annotations

import math
from pathlib import Path

from missionplan.core.errors import InputError
from missionplan.core.fileio import atomic_write_text
from sitl.mavlink.protocol import (CMD_NAV_TAKEOFF, CMD_NAV_VTOL_TAKEOFF, MISSION_TYPE_FENCE, MISSION_TYPE_MISSION,
                                   MISSION_TYPE_RALLY, MissionItem, deg_to_int)
from missionplan.export.mission import VehicleMission
from missionplan.export.formats._frames import GLOBAL_FRAMES, from_file_frame, to_file_frame, wpl_degrees

HEADER = "QGC WPL 110"
TAKEOFF_COMMANDS = frozenset({CMD_NAV_TAKEOFF, CMD_NAV_VTOL_TAKEOFF})
"""The commands QGroundControl's text loader treats as take-offs (MavCmdInfoCommon.json: isTakeoffCommand)."""
ITEM_KINDS = {"fence": MISSION_TYPE_FENCE, "rally": MISSION_TYPE_RALLY}
"""The kinds of the fence and rally files (``vehicle-<id>-<kind>.waypoints``) and their MAV_MISSION_TYPE."""
QGC_TAKEOFF_COPY = "#QGC<=5.0 take-off"
"""The seq column of the take-off copy (module doc): a ``#`` line for Mission Planner and MAVProxy."""


def _num(v: float, decimals: int) -> str:
    if not math.isfinite(v):
        raise ValueError(f"a QGC WPL file cannot hold {v}")
    return f"{v:.{decimals}f}"


def _line(seq: int | str, it: MissionItem, frame: int, current: int) -> str:
    glob = it.frame in GLOBAL_FRAMES
    x = wpl_degrees(it.x) if glob else _num(it.x, 8)
    y = wpl_degrees(it.y) if glob else _num(it.y, 8)
    return "\t".join([str(seq), str(current), str(frame), str(it.command), *(_num(p, 8) for p in it.params),
                      x, y, _num(it.z, 6), str(int(it.autocontinue))])


def wpl_text(items: tuple[MissionItem, ...] | VehicleMission) -> str:
    """The ``QGC WPL 110`` text of a mission (seq 0 = home), take-offs preceded by their copy (module doc)."""
    if isinstance(items, VehicleMission):
        items = items.mission
    lines = [HEADER]
    for seq, it in enumerate(items):
        if seq == 0:
            lines.append(_line(0, it, it.frame, 1))
            continue
        line = _line(seq, it, to_file_frame(it.frame), 0)
        if it.command in TAKEOFF_COMMANDS:
            lines.append(QGC_TAKEOFF_COPY + line[len(str(seq)):])
        lines.append(line)
    return "\n".join(lines) + "\n"


def items_wpl_text(items: tuple[MissionItem, ...]) -> str:
    """The ``QGC WPL 110`` text of fence or rally items: seq 1..N, no home line (module doc)."""
    if not items:
        raise ValueError("a fence or rally file needs at least one item (Mission Planner drops the first)")
    return "\n".join([HEADER] + [_line(seq, it, it.frame, 0)
                                 for seq, it in enumerate(items, start=1)]) + "\n"


def write_wpl(items: tuple[MissionItem, ...] | VehicleMission, path: str | Path) -> Path:
    """Write a mission ``.waypoints`` file atomically."""
    return atomic_write_text(path, wpl_text(items))


def write_items_wpl(items: tuple[MissionItem, ...], path: str | Path) -> Path:
    """Write a fence or rally ``.waypoints`` file atomically."""
    return atomic_write_text(path, items_wpl_text(items))


def _lines(path: Path) -> list[str]:
    if not path.is_file():
        raise InputError(path, None, "file not found")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        raise InputError(path, None, "not UTF-8 text") from None
    if not lines or lines[0].strip() != HEADER:
        raise InputError(path, "line 1", f"must be {HEADER!r}, got {lines[0].strip() if lines else ''!r:.40}")
    return lines


def _parse(path: Path, n: int, line: str, mission_type: int, is_home: bool) -> tuple[int, MissionItem]:
    cols = line.split()
    where = f"line {n}"
    if len(cols) != 12:
        raise InputError(path, where, f"has {len(cols)} columns, a QGC WPL 110 item has 12")
    try:
        seq, _current, frame, cmd = (int(c) for c in cols[:4])
        params = [float(c) for c in cols[4:8]]
        x, y, z = (float(c) for c in cols[8:11])
        auto = int(cols[11])
    except ValueError as exc:
        raise InputError(path, where, f"bad number: {exc}") from None
    if not all(math.isfinite(v) for v in (x, y, z)):
        raise InputError(path, where, "lat/lon/alt must be finite")
    glob = frame in GLOBAL_FRAMES
    if glob and not (-90 <= x <= 90 and -180 <= y <= 180):
        raise InputError(path, where, f"lat/lon {x}, {y} out of range")
    if mission_type == MISSION_TYPE_MISSION:
        frame = from_file_frame(frame, is_home)
    return seq, MissionItem(
        command=cmd, frame=frame, param1=params[0], param2=params[1], param3=params[2], param4=params[3],
        x=deg_to_int(x) if glob else int(round(x)), y=deg_to_int(y) if glob else int(round(y)), z=z,
        autocontinue=auto, mission_type=mission_type)


def read_wpl(path: str | Path, mission_type: int = MISSION_TYPE_MISSION) -> tuple[MissionItem, ...]:
    """Read a ``QGC WPL 110`` file into items; errors name file and line.

    A mission (``mission_type`` MISSION) starts with home at seq 0, its frames
    map to the _INT frames (:mod:`._frames`); fence and rally files start at
    seq 1 and keep their frames, as the items are built. ``#`` lines (the
    take-off copies) are skipped, as Mission Planner and MAVProxy skip them.
    """
    path = Path(path)
    first = 0 if mission_type == MISSION_TYPE_MISSION else 1
    items: list[MissionItem] = []
    for n, line in enumerate(_lines(path)[1:], start=2):
        if not line.strip() or line.startswith("#"):
            continue
        seq, it = _parse(path, n, line, mission_type, mission_type == MISSION_TYPE_MISSION and not items)
        if seq != len(items) + first:
            raise InputError(path, f"line {n}", f"seq {seq} out of order (expected {len(items) + first})")
        items.append(it)
    if not items:
        raise InputError(path, None, "no mission items" if first == 0 else "no items")
    return tuple(items)
