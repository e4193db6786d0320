"""Random scenarios like the paper's test cases (Sect. 4; issue 3, "Scenario generator").

The target map p(m) is a sum of ``bumps`` (10 in the paper) rotated Gaussian
("exponential") bumps with random centres, spreads and weights; the world holds
random cylinder and cuboid buildings, tall (>= altitude, no-fly X^R) and low
(X^D); starts (and ends) are distinct cells kept clear of buildings. The
``like="paper-2"`` preset mimics paper-scenario-2: the UAVs start along the
bottom edge, one corner, and a heavy, tight cluster lies far from them, with
a broad, lighter mass elsewhere.

The result is a plain TOML document (a dict following the contract of
scenario-and-plan.md) plus the map array; :func:`generate_scenario` turns it
into a validated :class:`~missionplan.core.scenario.Scenario` in memory, and
:func:`write_scenario` writes the TOML and its ``.npy`` map atomically.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from missionplan.core.errors import InputError
from missionplan.core.fileio import atomic_write_bytes, atomic_write_text
from missionplan.core.scenario import Building, Scenario, parse_scenario
from missionplan.core.toml_text import to_toml

PRESETS = ("paper-2",)
"""Values accepted for ``like``."""

ORIGIN = {"lat": -35.363261, "lon": 149.165230, "alt_amsl_m": 584.0}
"""Same origin as the example scenarios (ArduPilot's SITL home, Canberra)."""

CELL_SIZE_M = 50.0
ALTITUDE_M = 100.0
SPEED_M_S = 10.0
CLEARANCE_CELLS = 2
"""Chebyshev radius around every start/end cell that no building may cover,
so a turn-limited vehicle always has room for its first and last moves
(1 on grids smaller than 16 cells)."""
ENDPOINT_SPACING_CELLS = 3
"""Chebyshev distance in cells kept between two start cells (and between two end cells) when they
are drawn, shrunk to 2 and 1 when they do not fit; not the separation rule between moving
vehicles (``world.separation.MIN_SEPARATION_CELLS``, 0.8 cell)."""
MAX_TRIES = 400
FEASIBLE_TRIES = 50
"""Redraws of ends, buildings and headings until every vehicle can fly exactly T steps."""


@dataclass(frozen=True)
class ScenarioGenerator:
    """Parameters of a random scenario family (Sect. 4); :meth:`document` draws one.

    ``cells``: side of the square grid; ``vehicles``: N_u; ``steps``: T;
    ``ends``: give every vehicle an end point; ``like``: None or a preset of
    :data:`PRESETS`; ``bumps``: number of Gaussian bumps in p(m); ``headings``: give every
    vehicle a start heading (towards the grid's centre, +-45 deg, so the first moves have room).
    """

    cells: int = 50
    vehicles: int = 3
    steps: int = 300
    ends: bool = False
    like: str | None = None
    bumps: int = 10
    headings: bool = False

    def __post_init__(self) -> None:
        if self.like is not None and self.like not in PRESETS:
            raise InputError(None, "like", f"unknown preset {self.like!r} (known: {', '.join(PRESETS)})")
        if self.cells < 6:
            raise InputError(None, "cells", f"must be >= 6, got {self.cells}")
        if not 1 <= self.vehicles <= 255:
            raise InputError(None, "vehicles", f"must be 1..255 (MAVLink system ids), got {self.vehicles}")
        if self.steps < 1:
            raise InputError(None, "steps", f"must be >= 1, got {self.steps}")
        if self.bumps < 1:
            raise InputError(None, "bumps", f"must be >= 1, got {self.bumps}")

    @property
    def clearance(self) -> int:
        """Building-free Chebyshev radius around starts and ends (see CLEARANCE_CELLS)."""
        return CLEARANCE_CELLS if self.cells >= 16 else 1

    # ------------------------------------------------------------ drawing

    def document(self, seed: int) -> tuple[dict[str, Any], np.ndarray]:
        """The TOML document (contract fields) and the map array (Lx, Ly) for ``seed``."""
        rng = np.random.default_rng([int(seed), 0x5CE2])
        n = self.cells
        centres = (np.indices((n, n)).transpose(1, 2, 0) + 0.5) * CELL_SIZE_M  # (Lx, Ly, 2)
        starts = self._starts(rng)
        if self.like == "paper-2":
            target = self._paper2_map(rng, centres, starts)
        else:
            target = bump_map(centres, *self._random_bumps(rng, self.bumps))
        name = f"gen-{'paper2-' if self.like == 'paper-2' else ''}{int(seed)}"  # apart from missions/random-N
        for _ in range(FEASIBLE_TRIES):
            doc = self._draw_world(rng, name, int(seed), centres, starts)
            if _flyable(doc, target):
                return doc, target
        raise InputError(None, "steps", f"no flyable placement of ends/headings found for T = {self.steps} "
                                        f"on a {n}x{n} grid (seed {seed})")

    def _draw_world(self, rng: np.random.Generator, name: str, seed: int, centres: np.ndarray,
                    starts: np.ndarray) -> dict[str, Any]:
        """Ends, buildings and start headings around fixed starts: the rest of the document."""
        n = self.cells
        keep = np.zeros((n, n), dtype=bool)  # cells no building may cover
        _mark_clear(keep, starts, self.clearance)
        ends = self._ends(rng, starts) if self.ends else None
        if ends is not None:
            _mark_clear(keep, ends, self.clearance)
        buildings = self._buildings(rng, centres, keep)
        doc: dict[str, Any] = {
            "name": name,
            "seed": seed,
            "area": {"origin": dict(ORIGIN), "cell_size_m": CELL_SIZE_M, "cells": [n, n]},
            "target": {"map": f"{name}-map.npy"},
            "sensor": {"detection_probability": 0.95, "fov_radius_m": 50.0},
            "flight": {"altitude_m": ALTITUDE_M, "steps": int(self.steps), "speed_m_s": SPEED_M_S},
            "buildings": buildings,
            "vehicles": [],
        }
        centre = np.array([n / 2.0, n / 2.0])
        for i, s in enumerate(starts):
            v: dict[str, Any] = {"id": i + 1, "start_m": _centre_m(s)}
            if self.headings:
                to_c = centre - (s + 0.5)
                base = 45.0 * round(math.degrees(math.atan2(to_c[1], to_c[0])) / 45.0)
                v["start_heading_deg"] = float((base + 45.0 * rng.integers(-1, 2)) % 360.0)
            if ends is not None:
                v["end_m"] = _centre_m(ends[i])
            doc["vehicles"].append(v)
        return doc

    def scenario(self, seed: int) -> Scenario:
        """A validated :class:`Scenario` for ``seed``, built in memory (nothing is written)."""
        doc, target = self.document(seed)
        return parse_scenario(doc, path=Path(f"<generated {doc['name']}>"), target=target)

    # ------------------------------------------------------------ parts

    def _random_bumps(self, rng: np.random.Generator, k: int, lo: float = 0.0, hi: float = 1.0,
                      spread: tuple[float, float] = (0.04, 0.16)) -> tuple[np.ndarray, ...]:
        """k bumps: centres uniform in [lo, hi]^2 of the area, spreads as fractions of its side."""
        side = self.cells * CELL_SIZE_M
        mu = rng.uniform(lo, hi, size=(k, 2)) * side
        sig = rng.uniform(*spread, size=(k, 2)) * side
        rot = rng.uniform(0.0, math.pi, size=k)
        w = rng.uniform(0.3, 1.0, size=k)
        return mu, sig, rot, w

    def _paper2_map(self, rng: np.random.Generator, centres: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """A far heavy cluster (40 % of the mass in 4 tight bumps) plus 6 broad, lighter bumps."""
        side = self.cells * CELL_SIZE_M
        home = (starts.mean(axis=0) + 0.5) * CELL_SIZE_M
        far = None
        for _ in range(MAX_TRIES):
            c = rng.uniform(0.65, 0.9, size=2) * side
            c[1] = rng.uniform(0.1, 0.9) * side  # anywhere north-south, but in the far east half
            if np.hypot(*(c - home)) >= 0.65 * side:
                far = c
                break
        far = np.array([0.8, 0.2]) * side if far is None else far
        n_heavy = min(4, self.bumps)
        mu_h = far + rng.normal(0.0, 0.04 * side, size=(n_heavy, 2))
        sig_h = rng.uniform(0.025, 0.06, size=(n_heavy, 2)) * side
        rot_h = rng.uniform(0.0, math.pi, size=n_heavy)
        w_h = rng.uniform(0.5, 1.0, size=n_heavy)
        heavy = bump_map(centres, mu_h, sig_h, rot_h, w_h)
        n_broad = self.bumps - n_heavy
        if n_broad == 0:
            return heavy
        # the broad mass sits in a blob on the side opposite the cluster, away from the starts
        blob = np.array([side - far[0], rng.uniform(0.45, 0.8) * side])
        mu_b = blob + rng.normal(0.0, 0.12 * side, size=(n_broad, 2))
        sig_b = rng.uniform(0.08, 0.16, size=(n_broad, 2)) * side
        rot_b = rng.uniform(0.0, math.pi, size=n_broad)
        w_b = rng.uniform(0.5, 1.0, size=n_broad)
        broad = bump_map(centres, mu_b, sig_b, rot_b, w_b)
        return 0.4 * heavy / heavy.sum() + 0.6 * broad / broad.sum()

    def _starts(self, rng: np.random.Generator) -> np.ndarray:
        """Start cells (N_u, 2): along the bottom edge (paper-2: the south-west corner, 4 cells apart)."""
        n, nv = self.cells, self.vehicles
        if self.like == "paper-2":
            gap = max(ENDPOINT_SPACING_CELLS, min(4, (n - 4) // max(nv, 1)))
            xs = 2 + gap * np.arange(nv)
            if xs[-1] <= n - 3:
                return np.column_stack([xs, np.full(nv, 2)])
        c = self.clearance
        band = (c, max(c + 1, n // 10 + c))
        return _spread_cells(rng, nv, (c, n - c), band, (c, n - c))

    def _ends(self, rng: np.random.Generator, starts: np.ndarray) -> np.ndarray:
        """End cells (N_u, 2): anywhere, distinct and apart, each reachable from its start in T steps
        (Chebyshev distance at most 0.8 (T - 8), so the exact arrival at t = T has slack)."""
        n = self.cells
        reach = max(1, int(0.8 * (self.steps - 8)))
        lo, hi = self.clearance, n - self.clearance
        for sep in (ENDPOINT_SPACING_CELLS, 2, 1):
            chosen: list[np.ndarray] = []
            for start in starts:
                box_lo = np.maximum(lo, start - reach)
                box_hi = np.minimum(hi, start + reach + 1)
                for _ in range(MAX_TRIES):
                    c = np.array([rng.integers(box_lo[0], box_hi[0]), rng.integers(box_lo[1], box_hi[1])])
                    if all(np.max(np.abs(c - o)) >= sep for o in chosen):
                        chosen.append(c)
                        break
                else:
                    break
            if len(chosen) == len(starts):
                return np.array(chosen, dtype=np.int64)
        raise InputError(None, "ends", f"cannot place {len(starts)} end cells within {reach} cells of the starts")

    def _buildings(self, rng: np.random.Generator, centres: np.ndarray, keep: np.ndarray) -> list[dict]:
        """Random cylinders and cuboids, about 40 % tall; each kept only if it leaves the starts and
        ends clear and the free (not tall) cells one 4-connected region."""
        n = self.cells
        count = int(round(rng.integers(6, 14) * (n / 50.0) ** 2))
        tall_mask = np.zeros((n, n), dtype=bool)
        out: list[dict] = []
        x, y = centres[..., 0], centres[..., 1]
        side = n * CELL_SIZE_M
        for _ in range(count):
            cx, cy = (float(v) for v in np.round(rng.uniform(0.05, 0.95, size=2) * side, 1))
            tall = bool(rng.random() < 0.4)
            height = float(np.round(rng.uniform(ALTITUDE_M, 2.0 * ALTITUDE_M) if tall
                                    else rng.uniform(15.0, ALTITUDE_M - 5.0), 1))
            if rng.random() < 0.5:
                b = {"shape": "cylinder", "center_m": [cx, cy],
                     "radius_m": float(np.round(rng.uniform(50.0, 100.0), 1)), "height_m": height}
                obj = Building("cylinder", (cx, cy), height, radius_m=b["radius_m"])
            else:
                size = [float(v) for v in np.round(rng.uniform(60.0, 250.0, size=2), 1)]
                yaw = float(np.round(rng.uniform(0.0, 90.0), 1))
                b = {"shape": "cuboid", "center_m": [cx, cy], "size_m": size, "yaw_deg": yaw, "height_m": height}
                obj = Building("cuboid", (cx, cy), height, size_m=tuple(size), yaw_deg=yaw)
            foot = obj.contains(x, y)
            if np.any(foot & keep):
                continue
            if tall:
                trial = tall_mask | foot
                if not _one_region(~trial):
                    continue
                tall_mask = trial
            out.append(b)
        return out


def bump_map(centres: np.ndarray, mu: np.ndarray, sig: np.ndarray, rot: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Sum of rotated Gaussian bumps (Sect. 4: "exponential functions") at cell centres (Lx, Ly, 2).

    Bump k: ``w_k exp(-(u^2/(2 s1^2) + v^2/(2 s2^2)))`` with (u, v) the offset from
    ``mu_k`` rotated by ``-rot_k``; returns the (Lx, Ly) sum (not normalised).
    """
    d = centres[None, ...] - mu[:, None, None, :]  # (k, Lx, Ly, 2)
    c, s = np.cos(rot)[:, None, None], np.sin(rot)[:, None, None]
    u = d[..., 0] * c + d[..., 1] * s
    v = -d[..., 0] * s + d[..., 1] * c
    e = (u / sig[:, 0, None, None]) ** 2 + (v / sig[:, 1, None, None]) ** 2
    return np.einsum("k,kxy->xy", w, np.exp(-0.5 * e)) + 1e-12


def _spread_cells(rng: np.random.Generator, k: int, xr: tuple[int, int], yr: tuple[int, int],
                  wide: tuple[int, int]) -> np.ndarray:
    """k distinct cells in [xr) x [yr), pairwise Chebyshev distance >= ENDPOINT_SPACING_CELLS
    (when they do not fit, the y range widens to ``wide`` and the separation shrinks)."""
    for sep in (ENDPOINT_SPACING_CELLS, 2, 1):
        chosen: list[np.ndarray] = []
        for _ in range(MAX_TRIES):
            c = np.array([rng.integers(*xr), rng.integers(*yr)])
            if all(np.max(np.abs(c - o)) >= sep for o in chosen):
                chosen.append(c)
                if len(chosen) == k:
                    return np.array(chosen, dtype=np.int64)
        yr = wide  # widen and retry
    raise InputError(None, "vehicles", f"cannot place {k} distinct start cells on the grid")


def _mark_clear(keep: np.ndarray, cells: np.ndarray, r: int) -> None:
    n = keep.shape[0]
    for ix, iy in cells:
        keep[max(0, ix - r):min(n, ix + r + 1), max(0, iy - r):min(n, iy + r + 1)] = True


def _flyable(doc: dict[str, Any], target: np.ndarray) -> bool:
    """Whether every vehicle has an admissible path of exactly T steps (turn rule, start heading,
    exact arrival at its end; checked by the planners' engine, :class:`missionplan.planning.engine.fleet.Fleet`)."""
    from missionplan.world.grid import Grid
    from missionplan.planning.engine.fleet import Fleet

    scen = parse_scenario(doc, path=Path(f"<generated {doc['name']}>"), target=target)
    grid = Grid.from_scenario(scen)
    try:
        Fleet(grid, grid.vehicles, scen.flight.steps)
    except InputError:
        return False
    return True


def _one_region(free: np.ndarray) -> bool:
    _, count = ndimage.label(free)  # default structure: 4-connectivity
    return count == 1


def _centre_m(cell: np.ndarray) -> list[float]:
    return [float((cell[0] + 0.5) * CELL_SIZE_M), float((cell[1] + 0.5) * CELL_SIZE_M)]


# ---------------------------------------------------------------- public API


def generate_document(seed: int, cells: int = 50, vehicles: int = 3, steps: int = 300, ends: bool = False,
                      like: str | None = None, headings: bool = False) -> tuple[dict[str, Any], np.ndarray]:
    """The scenario TOML document (contract: Scenario) and its map array; writes nothing."""
    return ScenarioGenerator(cells, vehicles, steps, ends, like, headings=headings).document(seed)


def generate_scenario(seed: int, cells: int = 50, vehicles: int = 3, steps: int = 300, ends: bool = False,
                      like: str | None = None, headings: bool = False) -> Scenario:
    """A random validated :class:`Scenario` (Sect. 4 test cases), in memory; writes nothing."""
    return ScenarioGenerator(cells, vehicles, steps, ends, like, headings=headings).scenario(seed)


def write_scenario(path: str | Path, doc: dict[str, Any], target: np.ndarray) -> Path:
    """Write the TOML at ``path`` and its map as ``<stem>-map.npy`` beside it, both atomically.

    The scenario is named after the file (``name = <stem>``)."""
    path = Path(path)
    doc = dict(doc)
    doc["name"] = path.stem
    map_name = f"{path.stem}-map.npy"
    doc["target"] = {"map": map_name}
    buf = io.BytesIO()
    np.save(buf, np.asarray(target, dtype=float), allow_pickle=False)
    atomic_write_bytes(path.parent / map_name, buf.getvalue())
    return atomic_write_text(path, to_toml(doc))
