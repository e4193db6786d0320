"""What each ground station loads from each file of a mission set, measured with tests/helpers/gcs_loaders.py.

:func:`outcome` loads one vehicle file in one ground station and compares what
that ground station would upload with the mission set's own items, as ArduPilot
stores them (:func:`sitl.mavlink.ardupilot_profile.stored_item`). :func:`loader_table`
runs that over mission sets and gives the README's table (tools/gcs_table.py
writes it between the ``<!-- gcs-loaders -->`` markers; tests/export/test_gcs_loaders.py
checks it is current).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from helpers import gcs_loaders as gl
from missionplan.export.missionset import item_file, load_mission_set, vehicle_files as set_files
from missionplan.export.formats.wpl import ITEM_KINDS, TAKEOFF_COMMANDS
from sitl.mavlink.ardupilot_profile import stored_item
from sitl.mavlink.protocol import MISSION_TYPE_MISSION

FILE_KINDS = ("plan", "waypoints", "fence", "rally")
FILE_NAMES = {"plan": "`vehicle-<id>.plan`", "waypoints": "`vehicle-<id>.waypoints`",
              "fence": "`vehicle-<id>-fence.waypoints`", "rally": "`vehicle-<id>-rally.waypoints`"}
_MP_MODE = {"waypoints": "Mission", "fence": "Fence", "rally": "Rally"}
TAKEOFF_TWICE = "mission with the take-off twice"


@dataclass(frozen=True)
class Outcome:
    """One file in one ground station: the kinds it loads equal to the set, or what went otherwise."""

    same: tuple[str, ...] = ()       # kinds loaded exactly as the mission set holds them
    differ: tuple[str, ...] = ()     # "kind: how"
    not_read: tuple[str, ...] = ()   # kinds the file holds that this ground station does not take from it
    error: str | None = None         # the ground station refuses the file
    no_loader: bool = False          # the ground station has no way to open this file as this kind

    @property
    def ok(self) -> bool:
        return self.error is None and not self.differ and not self.no_loader

    def text(self) -> str:
        """The table cell."""
        if self.no_loader:
            return "-"
        if self.error is not None:
            return f"refused ({self.error.splitlines()[0]})"
        parts = [", ".join(self.same)] if self.same else []
        parts += list(self.differ)
        text = "; ".join(parts) or "nothing"
        return f"{text} ({', '.join(self.not_read)} not read)" if self.not_read else text


def _key(it, vehicle_type: str, mission_type: int) -> tuple:
    s = stored_item(replace(it, mission_type=mission_type), vehicle_type)
    auto = s.autocontinue if mission_type == MISSION_TYPE_MISSION else 0  # fence/rally storage drops it
    return (s.command, s.frame, s.params, s.x, s.y, s.z, auto)


def same_items(got: tuple, want: tuple, vehicle_type: str, mission_type: int) -> bool:
    """Whether two item lists leave an ArduPilot vehicle holding the same items."""
    return len(got) == len(want) and all(_key(a, vehicle_type, mission_type) == _key(b, vehicle_type, mission_type)
                                         for a, b in zip(got, want))


def _takeoff_twice(items: tuple) -> tuple:
    out = []
    for seq, it in enumerate(items):
        out += [it, it] if seq > 0 and it.command in TAKEOFF_COMMANDS else [it]
    return tuple(out)


def load(ground_station: str, path: Path, file_kind: str):
    """``path`` loaded in ``ground_station`` the way its users open that kind of file; None: no way to."""
    text = path.read_text(encoding="utf-8")
    if ground_station.startswith("QGC"):
        version = ground_station.split()[1]
        return {"plan": lambda: gl.qgc_plan(text, version),
                "waypoints": lambda: gl.qgc_waypoints(text, version)}.get(file_kind, lambda: None)()
    mission_type = ITEM_KINDS.get(file_kind, MISSION_TYPE_MISSION)
    if ground_station == "Mission Planner":
        return gl.mission_planner_plan(text) if file_kind == "plan" else gl.mission_planner_waypoints(text,
                                                                                                   mission_type)
    return gl.mavproxy(path, mission_type)


def outcome(ground_station: str, path: Path, file_kind: str, vm) -> Outcome:
    """Load one file of vehicle mission ``vm`` and compare what would be uploaded with ``vm``."""
    try:
        loaded = load(ground_station, path, file_kind)
    except gl.LoadError as exc:
        return Outcome(error=str(exc))
    if loaded is None:
        return Outcome(no_loader=True)
    holds = ("mission", "fence", "rally") if file_kind == "plan" else (
        "mission",) if file_kind == "waypoints" else (file_kind,)
    same, differ = [], []
    for kind in holds:
        if kind not in loaded.kinds:
            continue
        mission_type = {"mission": MISSION_TYPE_MISSION, **ITEM_KINDS}[kind]
        got, want = loaded.items(mission_type), vm.items(mission_type)
        if same_items(got, want, vm.vehicle_type, mission_type):
            same.append(kind)
        elif kind == "mission" and same_items(got, _takeoff_twice(want), vm.vehicle_type, mission_type):
            differ.append(TAKEOFF_TWICE)
        else:
            differ.append(f"{kind} differs ({len(got)} items, the set has {len(want)})")
    return Outcome(tuple(same), tuple(differ), tuple(k for k in holds if k not in loaded.kinds))


def vehicle_files(directory: Path, vm) -> dict[str, Path]:
    """The files of one vehicle of a mission set, by file kind (fence/rally only where written)."""
    d = Path(directory)
    plan, waypoints = set_files(vm.vehicle_id)
    files = {"plan": d / plan, "waypoints": d / waypoints}
    files.update({kind: d / item_file(vm.vehicle_id, kind) for kind, t in ITEM_KINDS.items() if vm.items(t)})
    return files


def outcomes(directories) -> dict[tuple[str, str], list[tuple[Path, Outcome]]]:
    """Every vehicle file of every mission set in every ground station: {(file kind, GCS): [(file, outcome)]}."""
    table: dict[tuple[str, str], list] = {}
    for d in directories:
        ms = load_mission_set(d)
        for vm in ms.vehicles:
            for kind, path in vehicle_files(d, vm).items():
                for gcs in gl.GROUND_STATIONS:
                    table.setdefault((kind, gcs), []).append((path, outcome(gcs, path, kind, vm)))
    return table


def _cell(results: list[tuple[Path, Outcome]]) -> str:
    texts = [o.text() for _, o in results]
    first = texts[0]
    odd = [p for (p, _), t in zip(results, texts) if t != first]
    return first if not odd else f"{first}, but not in {len(odd)} of {len(texts)} files (e.g. {odd[0].name})"


def loader_table(directories, label: str) -> str:
    """The README table: file x ground station, what loads as the mission set holds it."""
    results = outcomes(directories)
    head = "| file (" + label + ") | " + " | ".join(gl.GROUND_STATIONS) + " |"
    lines = [head, "|---|" + "---|" * len(gl.GROUND_STATIONS)]
    for kind in FILE_KINDS:
        cells = [_cell(results[(kind, gcs)]) for gcs in gl.GROUND_STATIONS]
        mode = f" (Plan: {_MP_MODE[kind]})" if kind in _MP_MODE else ""
        cells[3] = cells[3] + mode if cells[3] != "-" else cells[3]
        lines.append(f"| {FILE_NAMES[kind]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
