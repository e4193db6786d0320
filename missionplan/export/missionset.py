"""The mission set directory: what ``missionplan export`` writes and the uploader/monitor read.

Layout of ``OUTDIR`` (all files written atomically):

- ``missions.json``: the manifest (below);
- ``plan.json``: a copy of the plan (the flight report recomputes payoff from it);
- ``vehicle-<id>.plan``: QGroundControl plan (mission, geofence, rally points);
- ``vehicle-<id>.waypoints``: Mission Planner ``QGC WPL 110`` (the same mission);
- ``vehicle-<id>-fence.waypoints``, ``vehicle-<id>-rally.waypoints``: the fence and the rally
  points as ``QGC WPL 110`` for MAVProxy's ``fence load`` / ``rally load`` and Mission Planner's
  Fence / Rally plan modes (:mod:`missionplan.export.formats.wpl`; none when a vehicle has none);
- ``search.geojson``: paths, zones and subregions for GIS tools;
- ``search.kml``: tracks in 3D, fence, start and end points for Google Earth;
- ``vehicle-<id>.gpx``: each vehicle's planned track and points (CalTopo/SARTopo import GPX).

Manifest (``format`` "missionplan-mission-set", ``version`` 1)::

    {"format", "version", "scenario": {"name", "path"  (relative to OUTDIR)},
     "plan": {"file": "plan.json", "method", "payoff", "steps"},
     "step_s", "altitude_m", "altitude_frame" ("relative" | "amsl"),
     "origin": {"lat", "lon", "alt_amsl_m"}, "options": {...},
     "search_start_utc" ("HH:MM:SS" | null), "arrival_spread_s", "min_separation_m", "warnings": [...],
     "geojson": "search.geojson", "kml": "search.kml",
     "vehicles": [{"id", "plan_file", "waypoints_file", "fence_file", "rally_file" (null when empty),
                   "gpx_file", "vehicle_type", "cruise_speed_m_s",
                   "search_seq": [first, last], "timeline_s": [t | null per mission item],
                   "arrival_s", "arrival_mission_s", "items": {"mission", "fence", "rally"},
                   "nav_params": {...}, "fence_params": {...}, "meta": {...}}]}

``nav_params`` (ArduPilot names) are what the uploader sets and verifies
(issue 10); ``fence_params`` (FENCE_TYPE: altitude + polygon fences only, no
FENCE_RADIUS circle around home, which at its default of 300 m the search
would breach; FENCE_ALT_MAX above H) are to be set before FENCE_ENABLE.

Times: ``timeline_s[i]`` is the predicted completion time of mission item i in
seconds after the search start (negative before it, null where not predicted);
``arrival_s`` the search-clock time at the end cell, ``arrival_mission_s`` the
same after MISSION_START (null with ``search_start_utc``). The mission items
are those of the ``.plan`` (home at seq 0 from ``plannedHomePosition``); the
``.waypoints`` file must hold the same items, the fence and rally files the ``.plan``'s fence and
rally points, and the loader checks they do.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from missionplan.core.errors import InputError
from missionplan.core.fileio import atomic_write_json, read_json
from missionplan.core.plan import Plan
from missionplan.core.scenario import Origin, Scenario, load_scenario
from missionplan.export.build import MissionBuilder, MissionOptions
from missionplan.export.formats.geojson import mission_set_geojson, write_geojson
from missionplan.export.formats.gpx import mission_gpx, write_gpx
from missionplan.export.formats.kml import mission_set_kml, write_kml
from missionplan.export.formats.qgc_plan import read_qgc_plan, write_qgc_plan
from missionplan.export.formats.wpl import ITEM_KINDS, read_wpl, write_items_wpl, write_wpl
from missionplan.world.geodesy import LocalFrame
from missionplan.export.mission import VehicleMission

FORMAT = "missionplan-mission-set"
VERSION = 1
MANIFEST = "missions.json"
PLAN_COPY = "plan.json"
GEOJSON = "search.geojson"
KML = "search.kml"


class MissionSetError(InputError):
    """A mission set directory that is missing a file or breaks the manifest format."""


@dataclass(frozen=True)
class MissionSet:
    """A loaded mission set directory (module doc). ``vehicles`` in manifest order."""

    directory: Path
    scenario_name: str
    scenario_path: Path | None
    plan_path: Path
    plan: Plan
    step_s: float
    altitude_m: float
    altitude_frame: str
    vehicles: tuple[VehicleMission, ...]
    search_start_utc: str | None = None
    arrival_spread_s: float = 0.0
    min_separation_m: float | None = None
    origin: Origin | None = None
    options: dict[str, Any] = field(default_factory=dict, compare=False)
    warnings: tuple[str, ...] = ()
    version: int = VERSION

    def vehicle(self, vid: int) -> VehicleMission:
        """The mission of vehicle ``vid`` (its MAVLink system id)."""
        for v in self.vehicles:
            if v.vehicle_id == vid:
                return v
        raise KeyError(f"mission set has no vehicle {vid}")

    @property
    def frame(self) -> LocalFrame:
        """The local east-north frame of the grid (spec: Coordinates), from the manifest's origin."""
        if self.origin is None:
            raise MissionSetError(self.directory / MANIFEST, "origin", "not recorded")
        return LocalFrame(self.origin)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(v.vehicle_id for v in self.vehicles)

    def load_scenario(self) -> Scenario:
        """The scenario the missions were made from (for payoff recomputation)."""
        if self.scenario_path is None:
            raise MissionSetError(self.directory / MANIFEST, "scenario.path", "not recorded")
        return load_scenario(self.scenario_path)


def vehicle_files(vid: int) -> tuple[str, str]:
    """File names of a vehicle's ``.plan`` and ``.waypoints``."""
    return f"vehicle-{vid}.plan", f"vehicle-{vid}.waypoints"


def item_file(vid: int, kind: str) -> str:
    """File name of a vehicle's fence or rally ``.waypoints`` (``kind``: a key of ``ITEM_KINDS``)."""
    return f"vehicle-{vid}-{kind}.waypoints"


def _rel(path: Path | None, base: Path) -> str | None:
    if path is None:
        return None
    try:
        return os.path.relpath(Path(path).resolve(), base.resolve())
    except ValueError:  # other drive on Windows
        return str(Path(path).resolve())


def _set_file(name: str) -> bool:
    """Whether ``name`` is a file a mission set writes (manifest, plan copy, vehicle files, GeoJSON)."""
    return name in (MANIFEST, PLAN_COPY, GEOJSON, KML) or (
        name.startswith("vehicle-") and name.endswith((".plan", ".waypoints", ".gpx")))


def write_mission_set(outdir: str | Path, plan: Plan, scenario: Scenario, builder: MissionBuilder) -> Path:
    """Write the directory of a built :class:`MissionBuilder` (module doc); returns the manifest path.

    The set is written whole into a staging folder beside ``outdir`` and then swapped in, so an
    interrupted export leaves the old set or the new one, never a mix, and no stale vehicle files.
    A folder holding anything but mission-set files is refused rather than replaced.
    """
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise MissionSetError(out, None, "exists and is not a directory")
    if out.is_dir():
        foreign = sorted(p.name for p in out.iterdir() if not _set_file(p.name))
        if foreign:
            raise MissionSetError(out, None, f"holds files that are not part of a mission set ({', '.join(foreign[:5])}"
                                             f"{', ...' if len(foreign) > 5 else ''}); export into an empty folder "
                                             "or an earlier mission set")
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    old: Path | None = None
    try:
        manifest = _write_set(stage, out, plan, scenario, builder)
        if out.is_dir():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.replace(out, old / out.name)
        os.replace(stage, out)
    except BaseException:
        if old is not None and (old / out.name).is_dir() and not out.exists():
            os.replace(old / out.name, out)  # interrupted between the renames: put the old set back
        shutil.rmtree(stage, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return out / manifest.name


def _write_set(stage: Path, out: Path, plan: Plan, scenario: Scenario, builder: MissionBuilder) -> Path:
    """Write every file of the set into ``stage`` (relative paths as seen from ``out``)."""
    os.chmod(stage, 0o755)
    plan.save(stage / PLAN_COPY)
    vehicles = []
    for vm in builder.missions_:
        pf, wf = vehicle_files(vm.vehicle_id)
        write_qgc_plan(vm, stage / pf)
        write_wpl(vm, stage / wf)
        files = {}
        for kind, mission_type in ITEM_KINDS.items():  # manifest keys fence_file, rally_file
            files[f"{kind}_file"] = item_file(vm.vehicle_id, kind) if vm.items(mission_type) else None
            if files[f"{kind}_file"]:
                write_items_wpl(vm.items(mission_type), stage / files[f"{kind}_file"])
        gf = f"vehicle-{vm.vehicle_id}.gpx"
        write_gpx(mission_gpx(vm, scenario.name), stage / gf)
        meta = dict(vm.meta)
        vehicles.append({
            "id": vm.vehicle_id, "plan_file": pf, "waypoints_file": wf, **files, "gpx_file": gf,
            "vehicle_type": vm.vehicle_type,
            "cruise_speed_m_s": vm.cruise_speed_m_s, "search_seq": list(vm.search_seq),
            "timeline_s": [None if t is None else round(t, 3) for t in vm.timeline_s],
            "arrival_s": meta.get("arrival_s"), "arrival_mission_s": meta.get("arrival_mission_s"),
            "items": {"mission": len(vm.mission), "fence": len(vm.fence), "rally": len(vm.rally)},
            "nav_params": meta.pop("nav_params", {}), "fence_params": meta.pop("fence_params", {}), "meta": meta,
        })
    write_geojson(mission_set_geojson(plan, scenario, builder.missions_, builder.zones_, builder.frame_), stage / GEOJSON)
    write_kml(mission_set_kml(scenario, builder.missions_, builder.zones_, builder.frame_,
                              f"{scenario.name}: {plan.method}, T = {plan.steps}"), stage / KML)
    o = scenario.area.origin
    manifest = {
        "format": FORMAT, "version": VERSION,
        "scenario": {"name": scenario.name, "path": _rel(scenario.path, out)},
        "plan": {"file": PLAN_COPY, "method": plan.method, "payoff": plan.payoff, "steps": plan.steps},
        "step_s": scenario.step_s, "altitude_m": scenario.flight.altitude_m,
        "altitude_frame": builder.altitude_frame_,
        "origin": {"lat": o.lat, "lon": o.lon, "alt_amsl_m": o.alt_amsl_m},
        "options": builder.options.to_dict(),
        "search_start_utc": builder.search_start_utc_, "arrival_spread_s": round(builder.arrival_spread_s_, 3),
        "min_separation_m": None if not math.isfinite(builder.min_separation_m_) else round(builder.min_separation_m_, 2),
        "warnings": list(builder.warnings_), "geojson": GEOJSON, "kml": KML, "vehicles": vehicles,
    }
    return atomic_write_json(stage / MANIFEST, manifest)


def export_mission_set(plan: Plan, scenario: Scenario, outdir: str | Path, options: MissionOptions | None = None,
                       plan_path: str | Path | None = None) -> MissionSet:
    """Build the missions of ``plan`` and write them as a mission set into ``outdir`` (issue 4)."""
    builder = MissionBuilder(options).build(plan, scenario, plan_path)
    write_mission_set(outdir, plan, scenario, builder)
    return load_mission_set(outdir)


# ------------------------------------------------------------------- loading


def _need(path: Path, doc: dict, key: str, kind, prefix: str = "") -> Any:
    name = f"{prefix}{key}"
    if key not in doc:
        raise MissionSetError(path, name, "missing")
    val = doc[key]
    ok = (isinstance(val, (int, float)) and not isinstance(val, bool)) if kind is float else \
        (isinstance(val, int) and not isinstance(val, bool)) if kind is int else isinstance(val, kind)
    if not ok:
        raise MissionSetError(path, name, f"must be {getattr(kind, '__name__', kind)}, got {val!r:.60}")
    return val


def load_mission_set(directory: str | Path) -> MissionSet:
    """Read a mission set directory; bad or missing files raise InputError naming file and field."""
    d = Path(directory)
    mpath = d / MANIFEST
    if not d.is_dir():
        raise MissionSetError(d, None, "not a directory")
    doc = read_json(mpath, MissionSetError, missing="file not found (not a mission set directory?)")
    if not isinstance(doc, dict):
        raise MissionSetError(mpath, None, "must be a JSON object")
    if doc.get("format") != FORMAT:
        raise MissionSetError(mpath, "format", f"must be {FORMAT!r}, got {doc.get('format')!r}")
    version = _need(mpath, doc, "version", int)
    if version != VERSION:
        raise MissionSetError(mpath, "version", f"only version {VERSION} is supported, got {version}")
    sc = _need(mpath, doc, "scenario", dict)
    sc_name = str(sc.get("name", ""))
    sc_path = sc.get("path")
    scenario_path = None if sc_path is None else (d / sc_path).resolve() if not os.path.isabs(sc_path) else Path(sc_path)
    pl = _need(mpath, doc, "plan", dict)
    plan_path = d / str(_need(mpath, pl, "file", str, "plan."))
    plan = Plan.load(plan_path)
    step_s = float(_need(mpath, doc, "step_s", float))
    altitude = float(_need(mpath, doc, "altitude_m", float))
    alt_frame = _need(mpath, doc, "altitude_frame", str)
    raw_v = _need(mpath, doc, "vehicles", list)
    if not raw_v:
        raise MissionSetError(mpath, "vehicles", "empty")
    vehicles = []
    for i, v in enumerate(raw_v):
        pre = f"vehicles[{i}]."
        if not isinstance(v, dict):
            raise MissionSetError(mpath, f"vehicles[{i}]", "must be an object")
        vid = _need(mpath, v, "id", int, pre)
        pfile = d / _need(mpath, v, "plan_file", str, pre)
        vm = read_qgc_plan(pfile, vehicle_id=vid)
        wname = v.get("waypoints_file")
        if wname:
            _check_copy(d / wname, read_wpl(d / wname), vm.mission, pfile.name, 0)
        for kind, mission_type in ITEM_KINDS.items():
            if v.get(f"{kind}_file"):
                name = v[f"{kind}_file"]
                _check_copy(d / name, read_wpl(d / name, mission_type), vm.items(mission_type), pfile.name, 1)
        timeline = _need(mpath, v, "timeline_s", list, pre)
        if len(timeline) != len(vm.mission):
            raise MissionSetError(mpath, f"{pre}timeline_s", f"holds {len(timeline)} times, the mission "
                                                             f"{len(vm.mission)} items")
        if not all(t is None or (isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t))
                   for t in timeline):
            raise MissionSetError(mpath, f"{pre}timeline_s", "must hold numbers or null")
        seq = _need(mpath, v, "search_seq", list, pre)
        if len(seq) != 2 or not all(isinstance(s, int) for s in seq) or not 0 < seq[0] <= seq[1] < len(vm.mission):
            raise MissionSetError(mpath, f"{pre}search_seq", f"must be [first, last] within 1..{len(vm.mission) - 1}, "
                                                             f"got {seq!r}")
        meta = dict(v.get("meta") or {})
        meta["nav_params"] = dict(v.get("nav_params") or {})
        meta["fence_params"] = dict(v.get("fence_params") or {})
        meta["arrival_s"] = v.get("arrival_s")
        meta["arrival_mission_s"] = v.get("arrival_mission_s")
        vehicles.append(VehicleMission(
            vehicle_id=vid, mission=vm.mission, fence=vm.fence, rally=vm.rally,
            vehicle_type=str(v.get("vehicle_type", vm.vehicle_type)),
            cruise_speed_m_s=float(v.get("cruise_speed_m_s", vm.cruise_speed_m_s)),
            timeline_s=tuple(None if t is None else float(t) for t in timeline), search_seq=(seq[0], seq[1]),
            meta=meta))
    return MissionSet(directory=d, scenario_name=sc_name, scenario_path=scenario_path, plan_path=plan_path, plan=plan,
                      step_s=step_s, altitude_m=altitude, altitude_frame=alt_frame, vehicles=tuple(vehicles),
                      search_start_utc=doc.get("search_start_utc"),
                      arrival_spread_s=float(doc.get("arrival_spread_s") or 0.0),
                      min_separation_m=doc.get("min_separation_m"),
                      origin=_origin(mpath, doc.get("origin")),
                      options=dict(doc.get("options") or {}), warnings=tuple(doc.get("warnings") or ()),
                      version=version)


def _origin(path: Path, doc: Any) -> Origin | None:
    if doc is None:
        return None
    if not isinstance(doc, dict):
        raise MissionSetError(path, "origin", "must be an object")
    return Origin(float(_need(path, doc, "lat", float, "origin.")), float(_need(path, doc, "lon", float, "origin.")),
                  float(_need(path, doc, "alt_amsl_m", float, "origin.")))


def _check_copy(path: Path, got: tuple, want: tuple, plan_name: str, first_seq: int) -> None:
    """A ``.waypoints`` file must hold the items of the ``.plan`` (``first_seq``: the file's first seq)."""
    if len(got) != len(want):
        raise MissionSetError(path, None, f"holds {len(got)} items, {plan_name} holds {len(want)}")
    bad = next((k for k, (a, b) in enumerate(zip(got, want)) if not _same(a, b)), None)
    if bad is not None:
        raise MissionSetError(path, f"seq {bad + first_seq}", f"differs from {plan_name}: {got[bad]} vs {want[bad]}")


def _same(a, b) -> bool:
    """Items equal up to the 1e-6 the text formats keep of float params."""
    if (a.command, a.frame, a.x, a.y, a.autocontinue) != (b.command, b.frame, b.x, b.y, b.autocontinue):
        return False
    return all(abs(p - q) <= 1e-6 or (math.isnan(p) and math.isnan(q)) for p, q in
               zip((*a.params, a.z), (*b.params, b.z)))
