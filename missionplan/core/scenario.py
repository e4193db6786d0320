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
import shapely

from missionplan.core.errors import ScenarioError
from missionplan.core.shapes import NOFLY_SHAPES, SHAPES, Building, NoFlyZone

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
    """The local grid: ``cells = (Lx, Ly)`` square cells of ``cell_size_m``.

    Extensions for real searches: ``mask`` (Lx, Ly) bool, False outside the search area (p = 0,
    never flown; None: every cell is in it) and ``boundary``, the area's outer rings as
    ``(lon, lat)`` tuples (WGS84, open), which the inclusion fence follows.
    """

    origin: Origin
    cell_size_m: float
    cells: tuple[int, int]
    mask: np.ndarray | None = field(default=None, repr=False, compare=False, hash=False)
    boundary: tuple[tuple[tuple[float, float], ...], ...] | None = None
    mask_path: Path | None = field(default=None, compare=False)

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
class VehicleSpec:
    """One UAV: MAVLink system id, start, optional end and start heading.

    missionplan's extension: ``launch`` and ``land``, (lat, lon) WGS84 of where the vehicle takes
    off and lands when that is not its start and end cell (e.g. a road outside the area).
    """

    id: int
    start_m: tuple[float, float]
    end_m: tuple[float, float] | None = None
    start_heading_deg: float | None = None
    launch: tuple[float, float] | None = None
    land: tuple[float, float] | None = None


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
    nofly: tuple[NoFlyZone, ...] = ()

    @property
    def step_s(self) -> float:
        """Physical duration of one grid step: an orthogonal move at the cruise speed."""
        return self.area.cell_size_m / self.flight.speed_m_s

    def tall(self, b: Building) -> bool:
        """A building at least as tall as H is a no-fly zone (X^R); lower ones are X^D."""
        return b.height_m >= self.flight.altitude_m

    def blocking_nofly(self) -> tuple[NoFlyZone, ...]:
        """The ``[[nofly]]`` zones closed at the flight altitude (their cells join X^R)."""
        return tuple(z for z in self.nofly if z.blocks(self.flight.altitude_m))

    def blocked_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether points (metres) lie inside a tall building or a blocking no-fly zone."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        bad = np.zeros(np.broadcast(x, y).shape, dtype=bool)
        for b in self.buildings:
            if self.tall(b):
                bad |= b.contains(x, y)
        for z in self.blocking_nofly():
            bad |= z.contains(x, y)
        return bad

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


def _load_map(path: Path, rd: _Reader, area: Area) -> tuple[np.ndarray, Path]:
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
    return _check_map(arr, map_path.name, rd, area), map_path


def _check_map(arr: np.ndarray, label: str, rd: _Reader, area: Area) -> np.ndarray:
    """Validate a target map array (spec: [target]) and normalise it to sum 1 (Eq. 1).

    With an ``[area] mask`` the cells outside the area get p = 0 before normalising.
    """
    cells = area.cells
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise rd.fail("map", f"{label}: must hold real numbers, got dtype {arr.dtype}")
    arr = np.asarray(arr, dtype=float)
    if arr.shape != tuple(cells):
        raise rd.fail("map", f"{label}: shape {arr.shape} does not match area.cells {list(cells)}")
    if not np.all(np.isfinite(arr)):
        raise rd.fail("map", f"{label}: {int(np.sum(~np.isfinite(arr)))} non-finite values (NaN/inf)")
    if np.any(arr < 0):
        raise rd.fail("map", f"{label}: {int(np.sum(arr < 0))} negative values")
    if area.mask is not None:
        arr = np.where(area.mask, arr, 0.0)
    total = float(arr.sum())
    if total <= 0:
        where = " inside [area] mask" if area.mask is not None else ""
        raise rd.fail("map", f"{label}: all zero{where} (no target probability)")
    target = arr / total
    target.setflags(write=False)
    return target


def _vertices(rd: _Reader, key: str) -> tuple[tuple[float, float], ...]:
    """An open ring of at least 3 ``[x, y]`` metres pairs, not self-crossing, returned counter-clockwise."""
    raw = rd.table.get(key)
    if not isinstance(raw, list) or len(raw) < 3:
        raise rd.fail(key, f"must be a list of at least 3 [x, y] pairs, got {raw!r:.60}")
    pts = [_Reader(rd.path, {f"{key}[{i}]": v}, rd.prefix).pair(f"{key}[{i}]") for i, v in enumerate(raw)]
    if pts[0] == pts[-1]:
        pts = pts[:-1]
    poly = shapely.Polygon(pts)
    if len(pts) < 3 or not poly.is_valid or poly.area <= 0:
        reason = shapely.is_valid_reason(poly) if len(pts) >= 3 else "fewer than 3 distinct vertices"
        raise rd.fail(key, f"not a simple polygon ({reason})")
    if not poly.exterior.is_ccw:
        pts = pts[::-1]
    return tuple(pts)


def _building(rd: _Reader) -> Building:
    rd.check_typos({"shape", "center_m", "height_m", "radius_m", "size_m", "yaw_deg", "vertices_m"})
    shape = rd.string("shape")
    if shape not in SHAPES:
        raise rd.fail("shape", f"must be 'cylinder', 'cuboid' or 'polygon', got {shape!r}")
    height = rd.num("height_m", lo=0.0)
    if shape == "polygon":
        verts = _vertices(rd, "vertices_m")
        c = shapely.centroid(shapely.Polygon(verts))
        return Building(shape, (float(c.x), float(c.y)), height, vertices_m=verts)
    centre = rd.pair("center_m")
    if shape == "cylinder":
        return Building(shape, centre, height, radius_m=rd.num("radius_m", lo=0.0, lo_open=True))
    size = rd.pair("size_m", lo=0.0, lo_open=True)
    return Building(shape, centre, height, size_m=size, yaw_deg=rd.num("yaw_deg", 0.0))


def _nofly_zone(rd: _Reader) -> NoFlyZone:
    """One ``[[nofly]]`` table (extension): ``vertices_m`` or ``center_m`` + ``radius_m``, floor and ceiling."""
    rd.check_typos({"vertices_m", "center_m", "radius_m", "floor_m", "ceiling_m", "name"})
    floor = rd.num("floor_m", 0.0, lo=0.0)
    ceiling = rd.num("ceiling_m", None, lo=0.0)
    if ceiling is not None and ceiling <= floor:
        raise rd.fail("ceiling_m", f"must be above floor_m ({floor:g}), got {ceiling:g}")
    name = rd.string("name", "")
    if rd.has("vertices_m"):
        return NoFlyZone(NOFLY_SHAPES[0], vertices_m=_vertices(rd, "vertices_m"), floor_m=floor, ceiling_m=ceiling,
                         name=name)
    if not rd.has("center_m"):
        raise rd.fail(None, "needs vertices_m, or center_m and radius_m")
    return NoFlyZone(NOFLY_SHAPES[1], center_m=rd.pair("center_m"), radius_m=rd.num("radius_m", lo=0.0, lo_open=True),
                     floor_m=floor, ceiling_m=ceiling, name=name)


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
    root.check_typos({"name", "seed", "area", "target", "sensor", "flight", "buildings", "vehicles", "planner",
                      "nofly"})
    if root.has("terrain"):
        raise root.fail("terrain", "terrain (a DEM under the flight) is not supported by this version of missionplan")
    name = root.string("name", path.stem if path is not None else "scenario")
    seed = root.num("seed", 0, integer=True, lo=0)
    area = _area(root.sub("area"))
    t = root.sub("target")
    if target is None:
        target, map_path = _load_map(path, t, area)
    else:
        target, map_path = _check_map(np.asarray(target), "target", t, area), None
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
    nofly = _tables(data, path, "nofly", _nofly_zone)
    scen = Scenario(name, seed, area, target, sensor, flight, buildings, vehicles, planner, path, map_path, nofly)
    _check_vehicle_cells(scen, path)
    return scen


def _area(a: _Reader) -> Area:
    """The ``[area]`` table (spec: area; Eq. 1's grid)."""
    a.check_typos({"origin", "cell_size_m", "cells", "mask", "boundary"})
    o = a.sub("origin")
    origin = Origin(o.num("lat", lo=-90, hi=90), o.num("lon", lo=-180, hi=180), o.num("alt_amsl_m", 0.0))
    cell = a.num("cell_size_m", lo=0.0, lo_open=True)
    cells = a.pair("cells", lo=1, integer=True)
    if cells[0] * cells[1] > 4_000_000:
        raise a.fail("cells", f"{cells[0]}x{cells[1]} is too large (at most 4,000,000 cells)")
    mask, mask_path = _mask(a, cells)
    boundary = _boundary(a)
    if boundary is not None and mask is None:
        raise a.fail("boundary", "needs [area] mask too (the cells inside the boundary; missionplan import writes both)")
    return Area(origin, cell, cells, mask, boundary, mask_path)


def _mask(a: _Reader, cells: tuple[int, int]) -> tuple[np.ndarray | None, Path | None]:
    """``[area] mask`` (extension): a .npy bool array (Lx, Ly), False outside the search area."""
    if not a.has("mask"):
        return None, None
    rel = a.string("mask")
    mask_path = (a.path.parent / rel) if a.path is not None else Path(rel)
    if not mask_path.is_file():
        raise a.fail("mask", f"file not found: {mask_path}")
    try:
        arr = np.load(mask_path, allow_pickle=False)
    except Exception as exc:  # numpy raises many kinds on corrupt files
        raise a.fail("mask", f"cannot read {mask_path.name}: {exc}") from None
    if arr.dtype != bool:
        raise a.fail("mask", f"{mask_path.name}: must be a bool array, got dtype {arr.dtype}")
    if arr.shape != tuple(cells):
        raise a.fail("mask", f"{mask_path.name}: shape {arr.shape} does not match area.cells {list(cells)}")
    if not arr.any():
        raise a.fail("mask", f"{mask_path.name}: no cell is inside the area")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr, mask_path


def _boundary(a: _Reader) -> tuple[tuple[tuple[float, float], ...], ...] | None:
    """``[area] boundary`` (extension): outer rings of ``[lon, lat]`` pairs, each a simple polygon."""
    raw = a.table.get("boundary")
    if raw is None:
        return None
    if not isinstance(raw, list) or not raw:
        raise a.fail("boundary", "must be a list of rings, each a list of [lon, lat] pairs")
    rings = []
    for k, ring in enumerate(raw):
        key = f"boundary[{k}]"
        if not isinstance(ring, list) or len(ring) < 3:
            raise a.fail(key, "must be a list of at least 3 [lon, lat] pairs")
        pts = []
        for i, v in enumerate(ring):
            lon, lat = _Reader(a.path, {f"{key}[{i}]": v}, a.prefix).pair(f"{key}[{i}]")
            if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
                raise a.fail(f"{key}[{i}]", f"[{lon:g}, {lat:g}] is not a [lon, lat] pair in degrees")
            pts.append((lon, lat))
        poly = shapely.Polygon(pts)
        if not poly.is_valid or poly.area <= 0:
            raise a.fail(key, f"not a simple polygon ({shapely.is_valid_reason(poly)})")
        rings.append(tuple(pts))
    return tuple(rings)


def _tables(data: dict, path: Path | None, key: str, read) -> tuple:
    """An optional array of tables ``[[key]]``, each read by ``read(_Reader)``."""
    raw = data.get(key, [])
    if not isinstance(raw, list):
        raise ScenarioError(path, key, f"must be an array of tables ([[{key}]])")
    out = []
    for i, b in enumerate(raw):
        if not isinstance(b, dict):
            raise ScenarioError(path, f"{key}[{i}]", "must be a table")
        out.append(read(_Reader(path, b, f"{key}[{i}]")))
    return tuple(out)


def _buildings(data: dict, path: Path | None) -> tuple[Building, ...]:
    """The ``[[buildings]]`` tables (none: an open field)."""
    return _tables(data, path, "buildings", _building)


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
        vr.check_typos({"id", "start_m", "end_m", "start_heading_deg", "launch", "land"})
        vid = vr.num("id", lo=1, hi=255, integer=True)
        if vid in seen:
            raise vr.fail("id", f"duplicate id {vid} (also vehicles[{seen[vid]}])")
        seen[vid] = i
        start = vr.pair("start_m")
        _in_area(vr, "start_m", start, area)
        end = vr.pair("end_m", None)
        if end is not None:
            _in_area(vr, "end_m", end, area)
        out.append(VehicleSpec(vid, start, end, vr.num("start_heading_deg", None), _lat_lon(vr, "launch"),
                               _lat_lon(vr, "land")))
    return tuple(out)


def _lat_lon(rd: _Reader, key: str) -> tuple[float, float] | None:
    """An optional ``{lat, lon}`` table (WGS84 degrees)."""
    if not rd.has(key):
        return None
    t = rd.sub(key)
    t.check_typos({"lat", "lon"})
    return t.num("lat", lo=-90, hi=90), t.num("lon", lo=-180, hi=180)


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
            for j, z in enumerate(scen.nofly):
                if z.blocks(scen.flight.altitude_m) and bool(z.contains(cx, cy)):
                    raise ScenarioError(path, f"vehicles[{i}].{key}", f"inside no-fly zone nofly[{j}]"
                                        + (f" ({z.name})" if z.name else "") + f", cell {list(cell)}")
            if area.mask is not None and not area.mask[cell]:
                raise ScenarioError(path, f"vehicles[{i}].{key}", f"cell {list(cell)} is outside the search area "
                                                                  "([area] mask)")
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
