"""``missionplan import``: the team's files in, a contract scenario out (TOML, its map and its mask).

:func:`import_scenario` reads and checks everything in memory (area, grid, buildings, no-fly zones,
launch and landing points, the horizon, the prior) and returns an :class:`ImportResult`;
:meth:`ImportResult.write` stages the three files (``OUT.toml``, ``OUT-map.npy``,
``OUT-mask.npy``) in a folder beside the output, loads the staged scenario back with the
contract's reader (and rasterises it, as ``plan`` will), and only then moves them into place,
the TOML last: bad input leaves nothing behind, and a written scenario always loads.

The horizon: ``steps`` as given, or from ``endurance_s``: the search may last the endurance less
what the exporter's own timeline puts around it (:func:`missionplan.export.options.pre_search_s`:
climb and transit to the start cell; the synchronised start's margin; and
:func:`~missionplan.export.options.landing_s`: transit to the landing point and descent), for the
vehicle that needs most, and T steps last (T - 1) step times.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from missionplan.core.errors import InputError
from missionplan.core.fileio import atomic_write_bytes, atomic_write_text
from missionplan.core.scenario import Building, NoFlyZone, load_scenario
from missionplan.core.toml_text import to_toml
from missionplan.export.options import VEHICLE_MODELS, MissionOptions, landing_s, pre_search_s
from missionplan.geo.area import AreaGrid, area_grid, area_polygon
from missionplan.geo.launch import Point, deal, read_points, snap_cells
from missionplan.geo.obstacles import DEFAULT_BUILDING_HEIGHT_M, import_buildings, import_nofly
from missionplan.geo.prior import PriorSpec, build_prior
from missionplan.world.geometry import PolygonFootprints

KEEP_BUILDINGS_WITHIN_M = 100.0
"""Buildings farther than this from the grid and the launch/landing corridors are left out."""


@dataclass(frozen=True)
class ImportOptions:
    """What ``missionplan import`` was asked for (see ``missionplan import --help``)."""

    areas: tuple[str, ...]
    cell_size_m: float = 50.0
    altitude_m: float = 60.0
    speed_m_s: float = 10.0
    vehicles: int = 3
    steps: int | None = None
    endurance_s: float | None = None
    priors: tuple[PriorSpec, ...] = ()
    buildings: tuple[str, ...] = ()
    default_building_height_m: float = DEFAULT_BUILDING_HEIGHT_M
    nofly: tuple[str, ...] = ()
    launch: tuple[str, ...] = ()
    land: tuple[str, ...] = ()
    detection_probability: float = 0.8
    fov_radius_m: float | None = None
    ground_elevation_m: float = 0.0
    vehicle_type: str = "copter"
    seed: int = 0

    def __post_init__(self) -> None:
        def positive(name: str, flag: str) -> None:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise InputError(None, flag, f"must be a positive number, got {v!r}")

        if not self.areas:
            raise InputError(None, "--area", "at least one search area is needed")
        for name, flag in (("cell_size_m", "--cell-size"), ("altitude_m", "--altitude"), ("speed_m_s", "--speed"),
                           ("default_building_height_m", "--default-building-height")):
            positive(name, flag)
        if not 1 <= int(self.vehicles) <= 255:
            raise InputError(None, "--vehicles", f"must be 1..255 (MAVLink system ids), got {self.vehicles}")
        if (self.steps is None) == (self.endurance_s is None):
            raise InputError(None, "--endurance", "give the flight time (--endurance 25min) or the steps (--steps T)")
        if self.steps is not None and int(self.steps) < 2:
            raise InputError(None, "--steps", f"must be at least 2, got {self.steps}")
        if not 0 < self.detection_probability <= 1:
            raise InputError(None, "--detection-probability", f"must be in (0, 1], got {self.detection_probability}")
        if self.vehicle_type not in VEHICLE_MODELS:
            raise InputError(None, "--vehicle", f"must be one of {', '.join(VEHICLE_MODELS)}")


@dataclass(frozen=True)
class ImportResult:
    """An imported scenario in memory: the TOML document, its map and mask, what was done, warnings."""

    doc: dict[str, Any] = field(repr=False)
    target: np.ndarray = field(repr=False)
    mask: np.ndarray = field(repr=False)
    summary: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()

    def write(self, out: str | Path) -> Path:
        """Write ``OUT.toml``, ``OUT-map.npy`` and ``OUT-mask.npy`` (module doc); returns the TOML's path."""
        out = Path(out)
        if out.suffix != ".toml":
            raise InputError(out, None, "the scenario to write must be a .toml file")
        out.parent.mkdir(parents=True, exist_ok=True)
        doc = dict(self.doc, name=out.stem)
        doc["area"] = dict(doc["area"], mask=f"{out.stem}-mask.npy")
        doc["target"] = {"map": f"{out.stem}-map.npy"}
        stage = Path(tempfile.mkdtemp(prefix=f".{out.stem}.", suffix=".tmp", dir=out.parent))
        try:
            atomic_write_bytes(stage / doc["area"]["mask"], _npy(self.mask))
            atomic_write_bytes(stage / doc["target"]["map"], _npy(self.target))
            atomic_write_text(stage / out.name, to_toml(doc))
            from missionplan.world.grid import Grid

            Grid.from_scenario(load_scenario(stage / out.name))  # what plan will read: it must load
            for name in (doc["area"]["mask"], doc["target"]["map"], out.name):
                os.replace(stage / name, out.parent / name)
        finally:
            shutil.rmtree(stage, ignore_errors=True)
        return out


def _npy(arr: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def _blocked(grid: AreaGrid, buildings: list[dict], nofly: list[dict], altitude_m: float) -> np.ndarray:
    """Cells a vehicle may not start or end in: outside the area, in a tall building or a blocking zone."""
    cx, cy = grid.centres_m
    blocked = ~grid.mask
    tall = [Building("polygon", (0.0, 0.0), b["height_m"], vertices_m=tuple(map(tuple, b["vertices_m"])))
            for b in buildings if b["height_m"] >= altitude_m]
    if tall:
        blocked |= PolygonFootprints(tall, grid.cell_size_m, grid.cells).occupancy(cx, cy, altitude_m)[0]
    for t in nofly:
        z = NoFlyZone("polygon" if "vertices_m" in t else "circle",
                      vertices_m=tuple(map(tuple, t["vertices_m"])) if "vertices_m" in t else None,
                      center_m=tuple(t["center_m"]) if "center_m" in t else None, radius_m=t.get("radius_m"),
                      floor_m=t.get("floor_m", 0.0), ceiling_m=t.get("ceiling_m"))
        if z.blocks(altitude_m):
            blocked |= z.contains(cx, cy)
    return blocked


def _keep_region(grid: AreaGrid, points: list[Point]):
    """Where buildings matter (local metres): the grid's box and the corridors to the points, grown."""
    w, h = grid.cells[0] * grid.cell_size_m, grid.cells[1] * grid.cell_size_m
    box = shapely.box(0.0, 0.0, w, h)
    parts = [box]
    for p in points:
        x, y = grid.frame.to_local(p.lat, p.lon)
        pt = shapely.Point(float(x), float(y))
        parts.append(shapely.shortest_line(pt, box))
    return shapely.union_all(parts).buffer(KEEP_BUILDINGS_WITHIN_M)


def _steps(opts: ImportOptions, grid: AreaGrid, starts, ends, launch: list[Point] | None,
           land: list[Point] | None) -> tuple[int, str]:
    """T as given, or from the endurance less the exporter's climb, transit, hold margin and landing (module doc)."""
    step_s = opts.cell_size_m / opts.speed_m_s
    if opts.steps is not None:
        return int(opts.steps), f"T = {opts.steps} steps of {step_s:g} s"
    model = VEHICLE_MODELS[opts.vehicle_type]
    v = min(opts.speed_m_s, model.max_speed_m_s)
    pre, post = [], []
    for k, start in enumerate(starts):
        centre = (np.asarray(start) + 0.5) * grid.cell_size_m
        to_start = _distance(grid, launch[k], centre) if launch else 0.0
        pre.append(pre_search_s(model, opts.altitude_m, to_start, v))
        end = (np.asarray(ends[k]) + 0.5) * grid.cell_size_m if ends else centre
        post.append(landing_s(model, opts.altitude_m, _distance(grid, land[k], end) if land else 0.0, v))
    sync = MissionOptions().sync_margin_s
    reserve = max(pre) + sync + max(post)
    search = opts.endurance_s - reserve
    steps = int(math.floor(search / step_s + 1e-9)) + 1
    if steps < 2:
        raise InputError(None, "--endurance", f"{opts.endurance_s / 60:g} min leave no search time: take-off, "
                                              f"transit and landing take {reserve:.0f} s")
    return steps, (f"T = {steps} steps of {step_s:g} s: {opts.endurance_s / 60:g} min endurance less {reserve:.0f} s "
                   f"(climb and transit up to {max(pre):.0f} s, start margin {sync:g} s, transit and landing up to "
                   f"{max(post):.0f} s)")


def _distance(grid: AreaGrid, p: Point, centre_m: np.ndarray) -> float:
    x, y = grid.frame.to_local(p.lat, p.lon)
    return float(math.hypot(float(x) - centre_m[0], float(y) - centre_m[1]))


def import_scenario(opts: ImportOptions) -> ImportResult:
    """Read every input, build the grid, obstacles, vehicles, horizon and prior (module doc)."""
    polygon_ll = area_polygon(list(opts.areas))
    grid = area_grid(polygon_ll, opts.cell_size_m, opts.ground_elevation_m)
    launch = read_points(list(opts.launch), "--launch", grid) if opts.launch else None
    land = read_points(list(opts.land), "--land", grid) if opts.land else launch
    warnings: list[str] = []
    region = _keep_region(grid, (launch or []) + (land or []))
    imported = import_buildings(list(opts.buildings), grid, opts.default_building_height_m, region)
    warnings.extend(imported.warnings)
    nofly, nofly_notes = import_nofly(list(opts.nofly), grid, opts.altitude_m) if opts.nofly else ([], [])
    warnings.extend(nofly_notes)
    blocked = _blocked(grid, imported.tables, nofly, opts.altitude_m)
    n = int(opts.vehicles)
    centre = polygon_ll.representative_point()
    launch_v = deal(launch, n) if launch else [Point(centre.y, centre.x, "the area's centre")] * n
    starts, notes = snap_cells(launch_v, grid, blocked, "launch")
    warnings.extend(w for w in notes if launch)
    land_v = deal(land, n) if land else None
    ends, notes = snap_cells(land_v, grid, blocked, "land") if land_v else (None, [])
    warnings.extend(notes)
    steps, horizon = _steps(opts, grid, starts, ends, launch_v if launch else None, land_v)
    target, prior_lines = build_prior(list(opts.priors), grid)
    doc = _document(opts, grid, steps, imported.tables, nofly, starts, ends, launch_v if launch else None, land_v)
    tall = sum(b["height_m"] >= opts.altitude_m for b in imported.tables)
    area_km2 = grid.polygon_m.area / 1e6
    summary = (f"area {area_km2:.2f} km^2: {grid.cells[0]}x{grid.cells[1]} cells of {opts.cell_size_m:g} m, "
               f"{int(grid.mask.sum())} inside the area",
               f"{len(imported.tables)} buildings ({tall} at or above {opts.altitude_m:g} m: no-fly), "
               f"{len(nofly)} no-fly zones, {n} vehicles",
               horizon, *prior_lines)
    return ImportResult(doc, target, grid.mask, summary, tuple(warnings))


def _document(opts: ImportOptions, grid: AreaGrid, steps: int, buildings: list[dict], nofly: list[dict], starts,
              ends, launch: list[Point] | None, land: list[Point] | None) -> dict[str, Any]:
    """The scenario as a contract document (the map and mask file names are set by :meth:`ImportResult.write`)."""
    cs = grid.cell_size_m
    vehicles = []
    for k, start in enumerate(starts):
        v: dict[str, Any] = {"id": k + 1, "start_m": [(start[0] + 0.5) * cs, (start[1] + 0.5) * cs]}
        if ends:
            v["end_m"] = [(ends[k][0] + 0.5) * cs, (ends[k][1] + 0.5) * cs]
        if launch:
            v["launch"] = {"lat": round(launch[k].lat, 9), "lon": round(launch[k].lon, 9)}
        if land:
            v["land"] = {"lat": round(land[k].lat, 9), "lon": round(land[k].lon, 9)}
        vehicles.append(v)
    o = grid.origin
    doc: dict[str, Any] = {
        "name": "imported", "seed": int(opts.seed),
        "area": {"origin": {"lat": round(o.lat, 10), "lon": round(o.lon, 10), "alt_amsl_m": o.alt_amsl_m},
                 "cell_size_m": cs, "cells": list(grid.cells), "mask": "", "boundary": grid.boundary_rings()},
        "target": {"map": ""},
        "sensor": {"detection_probability": float(opts.detection_probability),
                   "fov_radius_m": float(opts.fov_radius_m or cs)},
        "flight": {"altitude_m": float(opts.altitude_m), "steps": int(steps), "speed_m_s": float(opts.speed_m_s)},
    }
    if buildings:
        doc["buildings"] = buildings
    if nofly:
        doc["nofly"] = nofly
    doc["vehicles"] = vehicles
    return doc
