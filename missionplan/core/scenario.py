"""Load and validate a scenario TOML (spec: scenario-and-plan.md, "Scenario").

Every error is a :class:`ScenarioError` naming the file and the field, e.g.
``paper.toml: vehicles[2].start_m: inside no-fly zone (building[6], tall)``.
The result is a tree of frozen dataclasses; the target map is a read-only
float array of shape (Lx, Ly), element [ix, iy], normalised to sum 1 (Eq. 1).
"""

from __future__ import annotations

import difflib
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from missionplan.core.errors import ScenarioError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class Origin:
    """WGS84 position of the grid's south-west corner."""

    lat: float
    lon: float
    alt_amsl_m: float


@dataclass(frozen=True)
class Area:
    """The local grid: ``cells = (Lx, Ly)`` square cells of ``cell_size_m``."""

    origin: Origin
    cell_size_m: float
    cells: tuple[int, int]

    @property
    def extent_m(self) -> tuple[float, float]:
        """Width (east) and height (north) of the grid in metres."""
        return self.cells[0] * self.cell_size_m, self.cells[1] * self.cell_size_m

    def cell_of(self, point_m: tuple[float, float] | np.ndarray) -> tuple[int, int]:
        """Cell containing a point in metres (spec: ``ix = floor(x / cell_size_m)``, clamped)."""
        ix = int(np.clip(math.floor(point_m[0] / self.cell_size_m), 0, self.cells[0] - 1))
        iy = int(np.clip(math.floor(point_m[1] / self.cell_size_m), 0, self.cells[1] - 1))
        return ix, iy

    def cell_centre_m(self, cells: np.ndarray | tuple[int, int]) -> np.ndarray:
        """Centre(s) in metres of cell(s) ``[..., 2]`` (spec: ``(ix + 0.5) * cell_size_m``)."""
        return (np.asarray(cells, dtype=float) + 0.5) * self.cell_size_m


@dataclass(frozen=True)
class Sensor:
    """g_s of Eq. (2) and the look radius R_s of Eq. (3)."""

    detection_probability: float
    fov_radius_m: float


@dataclass(frozen=True)
class Flight:
    """H, T and the cruise speed of an orthogonal move."""

    altitude_m: float
    steps: int
    speed_m_s: float


@dataclass(frozen=True)
class Building:
    """A cylinder (``radius_m``) or a cuboid (``size_m``, ``yaw_deg``) footprint with a height."""

    shape: str
    center_m: tuple[float, float]
    height_m: float
    radius_m: float | None = None
    size_m: tuple[float, float] | None = None
    yaw_deg: float = 0.0

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether points (metres, any shape) lie inside the footprint (boundary counts)."""
        dx = np.asarray(x, dtype=float) - self.center_m[0]
        dy = np.asarray(y, dtype=float) - self.center_m[1]
        if self.shape == "cylinder":
            return dx * dx + dy * dy <= self.radius_m * self.radius_m
        yaw = math.radians(self.yaw_deg)
        u = dx * math.cos(yaw) + dy * math.sin(yaw)
        v = -dx * math.sin(yaw) + dy * math.cos(yaw)
        return (np.abs(u) <= self.size_m[0] / 2) & (np.abs(v) <= self.size_m[1] / 2)

    def segment_hits(self, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
        """Whether the straight segments (x0, y0)-(x1, y1) (metres, broadcast) meet the footprint (exact)."""
        ax = np.asarray(x0, dtype=float) - self.center_m[0]
        ay = np.asarray(y0, dtype=float) - self.center_m[1]
        dx = np.asarray(x1, dtype=float) - self.center_m[0] - ax
        dy = np.asarray(y1, dtype=float) - self.center_m[1] - ay
        if self.shape == "cylinder":
            # closest point of the segment to the centre
            len2 = dx * dx + dy * dy
            with np.errstate(invalid="ignore", divide="ignore"):
                s = np.clip(np.where(len2 > 0, -(ax * dx + ay * dy) / len2, 0.0), 0.0, 1.0)
            px, py = ax + s * dx, ay + s * dy
            return px * px + py * py <= self.radius_m * self.radius_m
        yaw = math.radians(self.yaw_deg)
        cos, sin = math.cos(yaw), math.sin(yaw)
        lo, hi = np.zeros(np.broadcast(ax, dx).shape), np.ones(np.broadcast(ax, dx).shape)
        hit = np.ones(lo.shape, dtype=bool)
        for p0, d, half in ((ax * cos + ay * sin, dx * cos + dy * sin, self.size_m[0] / 2),
                            (-ax * sin + ay * cos, -dx * sin + dy * cos, self.size_m[1] / 2)):
            # slab test (Liang-Barsky): parameters where the segment is inside |coord| <= half
            flat = np.abs(d) < 1e-12
            with np.errstate(invalid="ignore", divide="ignore"):
                t1 = np.where(flat, -np.inf, (-half - p0) / np.where(flat, 1.0, d))
                t2 = np.where(flat, np.inf, (half - p0) / np.where(flat, 1.0, d))
            hit &= ~(flat & (np.abs(p0) > half))
            lo = np.maximum(lo, np.minimum(t1, t2))
            hi = np.minimum(hi, np.maximum(t1, t2))
        return hit & (lo <= hi)

    def polygon_m(self, segments: int = 36) -> np.ndarray:
        """Footprint outline in metres, ``(n, 2)``, counter-clockwise, not closed."""
        cx, cy = self.center_m
        if self.shape == "cylinder":
            ang = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
            return np.column_stack([cx + self.radius_m * np.cos(ang), cy + self.radius_m * np.sin(ang)])
        hx, hy = self.size_m[0] / 2, self.size_m[1] / 2
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        yaw = math.radians(self.yaw_deg)
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        return local @ rot.T + np.array([cx, cy])


@dataclass(frozen=True)
class VehicleSpec:
    """One UAV: MAVLink system id, start, optional end and start heading."""

    id: int
    start_m: tuple[float, float]
    end_m: tuple[float, float] | None = None
    start_heading_deg: float | None = None


@dataclass(frozen=True)
class PlannerConfig:
    """The ``[planner]`` table; defaults are the paper's (Sect. 4)."""

    method: str = "gmm-rhc"
    horizon: int = 4
    max_components: int = 8
    samples: int = 10000
    weights: tuple[float, float] = (0.7, 0.3)
    dilation: tuple[float, float] = (1.0, 1.0)
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    method_given: bool = field(default=False, compare=False)  # the scenario names [planner].method


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``target`` is p(m), shape (Lx, Ly), sums to 1 (Eq. 1)."""

    name: str
    seed: int
    area: Area
    target: np.ndarray = field(repr=False, compare=False, hash=False)
    sensor: Sensor = None  # type: ignore[assignment]
    flight: Flight = None  # type: ignore[assignment]
    buildings: tuple[Building, ...] = ()
    vehicles: tuple[VehicleSpec, ...] = ()
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    path: Path | None = field(default=None, compare=False)
    map_path: Path | None = field(default=None, compare=False)

    @property
    def step_s(self) -> float:
        """Physical duration of one grid step: an orthogonal move at the cruise speed."""
        return self.area.cell_size_m / self.flight.speed_m_s

    def tall(self, b: Building) -> bool:
        """A building at least as tall as H is a no-fly zone (X^R); lower ones are X^D."""
        return b.height_m >= self.flight.altitude_m

    def with_steps(self, steps: int) -> "Scenario":
        """The same scenario with another horizon T."""
        return replace(self, flight=replace(self.flight, steps=int(steps)))

    def with_sensor(self, detection_probability: float | None = None, fov_radius_m: float | None = None) -> "Scenario":
        """The same scenario with another sensor (for the Sect. 4.2 sweeps)."""
        s = self.sensor
        return replace(
            self,
            sensor=Sensor(
                s.detection_probability if detection_probability is None else float(detection_probability),
                s.fov_radius_m if fov_radius_m is None else float(fov_radius_m),
            ),
        )


# ---------------------------------------------------------------- validation


class _Reader:
    """Typed access to a TOML table that raises ScenarioError naming file and field."""

    def __init__(self, path: Path | None, table: dict, prefix: str = ""):
        self.path, self.table, self.prefix = path, table, prefix

    def _name(self, key: str) -> str:
        return f"{self.prefix}{key}" if not self.prefix else f"{self.prefix}.{key}"

    def fail(self, key: str | None, msg: str) -> ScenarioError:
        return ScenarioError(self.path, self._name(key) if key else (self.prefix or None), msg)

    def check_typos(self, known: set[str]) -> None:
        """Reject a key that is not one of ``known`` but looks like a misspelling of one.

        Keys far from every known name are left alone: the contract lets tools add fields of their own.
        """
        for key in self.table:
            if key in known:
                continue
            close = difflib.get_close_matches(key, sorted(known), n=1, cutoff=0.75)
            if close:
                raise self.fail(key, f"unknown key; did you mean {close[0]!r}?")

    def has(self, key: str) -> bool:
        return key in self.table

    def sub(self, key: str, required: bool = True) -> "_Reader":
        val = self.table.get(key)
        if val is None:
            if required:
                raise self.fail(key, "missing table")
            val = {}
        if not isinstance(val, dict):
            raise self.fail(key, f"must be a table, got {type(val).__name__}")
        return _Reader(self.path, val, self._name(key))

    def num(self, key: str, default: Any = ..., *, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False, integer: bool = False) -> Any:
        if key not in self.table:
            if default is ...:
                raise self.fail(key, "missing")
            return default
        val = self.table[key]
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise self.fail(key, f"must be a number, got {type(val).__name__} {val!r}")
        if integer and (not isinstance(val, int)):
            if isinstance(val, float) and val.is_integer():
                val = int(val)
            else:
                raise self.fail(key, f"must be an integer, got {val!r}")
        if not math.isfinite(val):
            raise self.fail(key, f"must be finite, got {val!r}")
        if lo is not None and (val <= lo if lo_open else val < lo):
            raise self.fail(key, f"must be {'>' if lo_open else '>='} {lo}, got {val!r}")
        if hi is not None and val > hi:
            raise self.fail(key, f"must be <= {hi}, got {val!r}")
        return int(val) if integer else float(val)

    def string(self, key: str, default: Any = ...) -> str:
        if key not in self.table:
            if default is ...:
                raise self.fail(key, "missing")
            return default
        val = self.table[key]
        if not isinstance(val, str) or not val:
            raise self.fail(key, f"must be a non-empty string, got {val!r}")
        return val

    def pair(self, key: str, default: Any = ..., *, lo: float | None = None, lo_open: bool = False,
             integer: bool = False) -> Any:
        if key not in self.table:
            if default is ...:
                raise self.fail(key, "missing")
            return default
        val = self.table[key]
        if not isinstance(val, (list, tuple)) or len(val) != 2:
            raise self.fail(key, f"must be a list of 2 numbers, got {val!r}")
        out = []
        for i, v in enumerate(val):
            sub = _Reader(self.path, {f"{key}[{i}]": v}, self.prefix)
            out.append(sub.num(f"{key}[{i}]", lo=lo, lo_open=lo_open, integer=integer))
        return tuple(out)


def _load_map(path: Path, rd: _Reader, cells: tuple[int, int]) -> tuple[np.ndarray, Path]:
    rel = rd.string("map")
    map_path = (path.parent / rel) if path is not None else Path(rel)
    if not map_path.is_file():
        raise rd.fail("map", f"file not found: {map_path}")
    try:
        if map_path.suffix == ".npy":
            arr = np.load(map_path, allow_pickle=False)
        else:
            arr = np.loadtxt(map_path, delimiter="," if map_path.suffix == ".csv" else None)
    except Exception as exc:  # numpy raises many kinds on corrupt files
        raise rd.fail("map", f"cannot read {map_path.name}: {exc}") from None
    return _check_map(arr, map_path.name, rd, cells), map_path


def _check_map(arr: np.ndarray, label: str, rd: _Reader, cells: tuple[int, int]) -> np.ndarray:
    """Validate a target map array (spec: [target]) and normalise it to sum 1 (Eq. 1)."""
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise rd.fail("map", f"{label}: must hold real numbers, got dtype {arr.dtype}")
    arr = np.asarray(arr, dtype=float)
    if arr.shape != tuple(cells):
        raise rd.fail("map", f"{label}: shape {arr.shape} does not match area.cells {list(cells)}")
    if not np.all(np.isfinite(arr)):
        raise rd.fail("map", f"{label}: {int(np.sum(~np.isfinite(arr)))} non-finite values (NaN/inf)")
    if np.any(arr < 0):
        raise rd.fail("map", f"{label}: {int(np.sum(arr < 0))} negative values")
    total = float(arr.sum())
    if total <= 0:
        raise rd.fail("map", f"{label}: all zero (no target probability)")
    target = arr / total
    target.setflags(write=False)
    return target


def _building(rd: _Reader) -> Building:
    rd.check_typos({"shape", "center_m", "height_m", "radius_m", "size_m", "yaw_deg"})
    shape = rd.string("shape")
    centre = rd.pair("center_m")
    height = rd.num("height_m", lo=0.0)
    if shape == "cylinder":
        return Building(shape, centre, height, radius_m=rd.num("radius_m", lo=0.0, lo_open=True))
    if shape == "cuboid":
        size = rd.pair("size_m", lo=0.0, lo_open=True)
        return Building(shape, centre, height, size_m=size, yaw_deg=rd.num("yaw_deg", 0.0))
    raise rd.fail("shape", f"must be 'cylinder' or 'cuboid', got {shape!r}")


def _in_area(rd: _Reader, key: str, point: tuple[float, float], area: Area) -> None:
    w, h = area.extent_m
    if not (0.0 <= point[0] <= w and 0.0 <= point[1] <= h):
        raise rd.fail(key, f"{list(point)} lies outside the area [0, {w:g}] x [0, {h:g}] m")


def parse_scenario(data: dict, path: str | Path | None = None, base_dir: str | Path | None = None,
                   target: np.ndarray | None = None) -> Scenario:
    """Validate a parsed TOML document (spec: Scenario) into a :class:`Scenario`.

    ``target``: optionally the map array itself (in memory, e.g. from the
    scenario generator); it is validated like a map file and ``target.map``
    is then not read.
    """
    path = Path(path) if path is not None else None
    if base_dir is not None and path is None:
        path = Path(base_dir) / "<scenario>"
    root = _Reader(path, data)
    root.check_typos({"name", "seed", "area", "target", "sensor", "flight", "buildings", "vehicles", "planner"})
    name = root.string("name", path.stem if path is not None else "scenario")
    seed = root.num("seed", 0, integer=True, lo=0)
    area = _area(root.sub("area"))
    t = root.sub("target")
    if target is None:
        target, map_path = _load_map(path, t, area.cells)
    else:
        target, map_path = _check_map(np.asarray(target), "target", t, area.cells), None
    s = root.sub("sensor")
    s.check_typos({"detection_probability", "fov_radius_m"})
    sensor = Sensor(s.num("detection_probability", lo=0.0, hi=1.0, lo_open=True), s.num("fov_radius_m", lo=0.0, lo_open=True))
    f = root.sub("flight")
    f.check_typos({"altitude_m", "steps", "speed_m_s"})
    flight = Flight(f.num("altitude_m", lo=0.0, lo_open=True), f.num("steps", lo=1, integer=True),
                    f.num("speed_m_s", lo=0.0, lo_open=True))
    buildings = _buildings(data, path)
    vehicles = _vehicles(data, path, area)
    planner = _planner(root.sub("planner", required=False))
    scen = Scenario(name, seed, area, target, sensor, flight, buildings, vehicles, planner, path, map_path)
    _check_vehicle_cells(scen, path)
    return scen


def _area(a: _Reader) -> Area:
    """The ``[area]`` table (spec: area; Eq. 1's grid)."""
    a.check_typos({"origin", "cell_size_m", "cells"})
    o = a.sub("origin")
    origin = Origin(o.num("lat", lo=-90, hi=90), o.num("lon", lo=-180, hi=180), o.num("alt_amsl_m", 0.0))
    cell = a.num("cell_size_m", lo=0.0, lo_open=True)
    cells = a.pair("cells", lo=1, integer=True)
    if cells[0] * cells[1] > 4_000_000:
        raise a.fail("cells", f"{cells[0]}x{cells[1]} is too large (at most 4,000,000 cells)")
    return Area(origin, cell, cells)


def _buildings(data: dict, path: Path | None) -> tuple[Building, ...]:
    """The ``[[buildings]]`` tables (none: an open field)."""
    raw = data.get("buildings", [])
    if not isinstance(raw, list):
        raise ScenarioError(path, "buildings", "must be an array of tables ([[buildings]])")
    out = []
    for i, b in enumerate(raw):
        if not isinstance(b, dict):
            raise ScenarioError(path, f"buildings[{i}]", "must be a table")
        out.append(_building(_Reader(path, b, f"buildings[{i}]")))
    return tuple(out)


def _vehicles(data: dict, path: Path | None, area: Area) -> tuple[VehicleSpec, ...]:
    """The ``[[vehicles]]`` tables: at least one, distinct ids, start and end inside the area."""
    raw = data.get("vehicles")
    if not isinstance(raw, list) or not raw:
        raise ScenarioError(path, "vehicles", "at least one [[vehicles]] table is required")
    out = []
    seen: dict[int, int] = {}
    for i, v in enumerate(raw):
        if not isinstance(v, dict):
            raise ScenarioError(path, f"vehicles[{i}]", "must be a table")
        vr = _Reader(path, v, f"vehicles[{i}]")
        vr.check_typos({"id", "start_m", "end_m", "start_heading_deg"})
        vid = vr.num("id", lo=1, hi=255, integer=True)
        if vid in seen:
            raise vr.fail("id", f"duplicate id {vid} (also vehicles[{seen[vid]}])")
        seen[vid] = i
        start = vr.pair("start_m")
        _in_area(vr, "start_m", start, area)
        end = vr.pair("end_m", None)
        if end is not None:
            _in_area(vr, "end_m", end, area)
        out.append(VehicleSpec(vid, start, end, vr.num("start_heading_deg", None)))
    return tuple(out)


def _planner(p: _Reader) -> PlannerConfig:
    """The optional ``[planner]`` table; keys beyond the known ones go to ``PlannerConfig.extra``."""
    known = {"method", "horizon", "max_components", "samples", "weights", "dilation"}
    return PlannerConfig(
        method=p.string("method", "gmm-rhc"),
        horizon=p.num("horizon", 4, lo=1, hi=12, integer=True),
        max_components=p.num("max_components", 8, lo=1, hi=64, integer=True),
        samples=p.num("samples", 10000, lo=10, integer=True),
        weights=p.pair("weights", (0.7, 0.3), lo=0.0),
        dilation=p.pair("dilation", (1.0, 1.0), lo=0.0, lo_open=True),
        extra={k: v for k, v in p.table.items() if k not in known},
        method_given=p.has("method"),
    )


def _check_vehicle_cells(scen: Scenario, path: Path | None) -> None:
    """Starts and ends must not lie in a no-fly cell (Eq. 15) nor share a start cell (Eq. 14)."""
    area = scen.area
    starts: dict[tuple[int, int], int] = {}
    for i, v in enumerate(scen.vehicles):
        for key, point in (("start_m", v.start_m), ("end_m", v.end_m)):
            if point is None:
                continue
            cell = area.cell_of(point)
            cx, cy = area.cell_centre_m(cell)
            for j, b in enumerate(scen.buildings):
                if scen.tall(b) and bool(b.contains(cx, cy)):
                    raise ScenarioError(path, f"vehicles[{i}].{key}",
                                        f"inside no-fly zone (buildings[{j}], {b.height_m:g} m >= altitude "
                                        f"{scen.flight.altitude_m:g} m), cell {list(cell)}")
        cell = area.cell_of(v.start_m)
        if cell in starts:
            raise ScenarioError(path, f"vehicles[{i}].start_m",
                                f"same start cell {list(cell)} as vehicles[{starts[cell]}] (Eq. 14)")
        starts[cell] = i


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (spec: Scenario)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(path, None, "file not found")
    try:
        raw = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, None, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = tomllib.loads(raw)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, None, f"not valid TOML: {exc}") from None
    return parse_scenario(data, path)
