"""Mission Planner / QGC ``QGC WPL 110`` waypoint files (issue 4, Build 5).

One header line ``QGC WPL 110``, then one tab-separated line of 12 columns per
item: seq, current (1 for home), frame, command, param1-4, lat, lon, alt,
autocontinue (mavlink.io, "File Formats"). lat/lon carry 8 decimals (the
int-1e7 value exactly), params 8, alt 6. Frames follow :mod:`._frames`.
"""

from __future__ import annotations

import math
from pathlib import Path

from missionplan.core.errors import InputError
from missionplan.core.fileio import atomic_write_text
from sitl.mavlink.protocol import MISSION_TYPE_MISSION, MissionItem, deg_to_int
from missionplan.export.mission import VehicleMission
from missionplan.export.formats._frames import GLOBAL_FRAMES, from_file_frame, to_file_frame

HEADER = "QGC WPL 110"


def _num(v: float, decimals: int) -> str:
    if not math.isfinite(v):
        return "nan"
    return f"{v:.{decimals}f}"


def wpl_text(items: tuple[MissionItem, ...] | VehicleMission) -> str:
    """The ``QGC WPL 110`` text of a mission (seq 0 = home)."""
    if isinstance(items, VehicleMission):
        items = items.mission
    lines = [HEADER]
    for seq, it in enumerate(items):
        frame = it.frame if seq == 0 else to_file_frame(it.frame)
        glob = it.frame in GLOBAL_FRAMES
        x = it.x / 1e7 if glob else float(it.x)
        y = it.y / 1e7 if glob else float(it.y)
        cols = [str(seq), "1" if seq == 0 else "0", str(frame), str(it.command),
                *(_num(p, 8) for p in it.params), _num(x, 8), _num(y, 8), _num(it.z, 6), str(int(it.autocontinue))]
        lines.append("\t".join(cols))
    return "\n".join(lines) + "\n"


def write_wpl(items: tuple[MissionItem, ...] | VehicleMission, path: str | Path) -> Path:
    """Write a ``.waypoints`` file atomically."""
    return atomic_write_text(path, wpl_text(items))


def read_wpl(path: str | Path) -> tuple[MissionItem, ...]:
    """Read a ``QGC WPL 110`` file into mission items (seq = index); errors name file and line."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "file not found")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        raise InputError(path, None, "not UTF-8 text") from None
    if not lines or lines[0].strip() != HEADER:
        raise InputError(path, "line 1", f"must be {HEADER!r}, got {lines[0].strip() if lines else ''!r:.40}")
    items: list[MissionItem] = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.startswith("#"):
            continue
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
        if seq != len(items):
            raise InputError(path, where, f"seq {seq} out of order (expected {len(items)})")
        if not all(math.isfinite(v) for v in (x, y, z)):
            raise InputError(path, where, "lat/lon/alt must be finite")
        glob = frame in GLOBAL_FRAMES
        if glob and not (-90 <= x <= 90 and -180 <= y <= 180):
            raise InputError(path, where, f"lat/lon {x}, {y} out of range")
        items.append(MissionItem(
            command=cmd, frame=from_file_frame(frame, seq == 0), param1=params[0], param2=params[1],
            param3=params[2], param4=params[3], x=deg_to_int(x) if glob else int(round(x)),
            y=deg_to_int(y) if glob else int(round(y)), z=z, autocontinue=auto, mission_type=MISSION_TYPE_MISSION))
    if not items:
        raise InputError(path, None, "no mission items")
    return tuple(items)
