"""The plan: per-vehicle grid paths and their payoff (spec: scenario-and-plan.md, "Plan").

``cells[t]`` is the vehicle's cell at step t+1 (t = 0..T-1), ``headings_deg[t]``
the heading it flies on arriving in that cell (0 = east, 90 = north, CCW);
``headings_deg[0]`` is the heading of the first move (or the given start
heading). Fields beyond the contract live in ``extra`` and are written to the
JSON beside the contract's fields (documented in the README).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from missionplan.core.errors import PlanError
from missionplan.core.fileio import atomic_write_json, read_json


@dataclass(frozen=True)
class VehiclePath:
    """One vehicle's path: ``cells`` (T, 2) int and ``headings_deg`` (T,)."""

    id: int
    cells: np.ndarray = field(repr=False)
    headings_deg: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        cells = np.asarray(self.cells, dtype=np.int64).reshape(-1, 2)
        heads = np.asarray(self.headings_deg, dtype=float).reshape(-1)
        cells.setflags(write=False)
        heads.setflags(write=False)
        object.__setattr__(self, "cells", cells)
        object.__setattr__(self, "headings_deg", heads)

    @property
    def steps(self) -> int:
        return len(self.cells)


@dataclass(frozen=True)
class Plan:
    """A plan under the contract. ``flyable`` is False for the ideal paths (jumps)."""

    scenario: str
    method: str
    steps: int
    vehicles: tuple[VehiclePath, ...]
    payoff: float
    ideal_payoff: float
    efficiency: float
    runtime_s: float
    flyable: bool = True
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def vehicle(self, vid: int) -> VehiclePath:
        """The path of vehicle ``vid`` (its MAVLink system id)."""
        for v in self.vehicles:
            if v.id == vid:
                return v
        raise KeyError(f"plan has no vehicle {vid}")

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of the contract (plus ``flyable`` and the extras)."""
        doc: dict[str, Any] = {
            "scenario": self.scenario,
            "method": self.method,
            "steps": int(self.steps),
            "vehicles": [
                {
                    "id": int(v.id),
                    "cells": v.cells.tolist(),
                    "headings_deg": [round(float(h), 6) for h in v.headings_deg],
                }
                for v in self.vehicles
            ],
            "payoff": float(self.payoff),
            "ideal_payoff": float(self.ideal_payoff),
            "efficiency": float(self.efficiency),
            "runtime_s": float(self.runtime_s),
            "flyable": bool(self.flyable),
        }
        for k, v in self.extra.items():
            doc.setdefault(k, _jsonable(v))
        return doc

    def save(self, path: str | Path) -> Path:
        """Write the plan JSON atomically."""
        return atomic_write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, doc: Any, path: str | Path | None = None) -> "Plan":
        """Validate a parsed plan JSON (shape and types; see :func:`check_plan` for the motion rules)."""
        if not isinstance(doc, dict):
            raise PlanError(path, None, f"must be a JSON object, got {type(doc).__name__}")

        def need(key: str, kind: type | tuple[type, ...]) -> Any:
            if key not in doc:
                raise PlanError(path, key, "missing")
            val = doc[key]
            if isinstance(val, bool) and kind is not bool or not isinstance(val, kind):
                raise PlanError(path, key, f"must be {getattr(kind, '__name__', kind)}, got {val!r:.60}")
            return val

        steps = need("steps", int)
        if steps < 1:
            raise PlanError(path, "steps", f"must be >= 1, got {steps}")
        raw_v = need("vehicles", list)
        if not raw_v:
            raise PlanError(path, "vehicles", "empty")
        vehicles = []
        for i, v in enumerate(raw_v):
            if not isinstance(v, dict):
                raise PlanError(path, f"vehicles[{i}]", "must be an object")
            if not isinstance(v.get("id"), int) or isinstance(v.get("id"), bool):
                raise PlanError(path, f"vehicles[{i}].id", f"must be an integer, got {v.get('id')!r}")
            try:
                cells = np.asarray(v.get("cells"), dtype=float)
            except (TypeError, ValueError):
                raise PlanError(path, f"vehicles[{i}].cells", "must be a list of [ix, iy] pairs") from None
            if cells.ndim != 2 or cells.shape[1:] != (2,) or not np.all(np.isfinite(cells)) or \
                    np.any(cells != np.round(cells)):
                raise PlanError(path, f"vehicles[{i}].cells", "must be a list of integer [ix, iy] pairs")
            if len(cells) != steps:
                raise PlanError(path, f"vehicles[{i}].cells", f"holds {len(cells)} cells, steps is {steps}")
            heads = v.get("headings_deg")
            if heads is None:
                heads = headings_from_cells(cells.astype(int))
            try:
                heads = np.asarray(heads, dtype=float)
            except (TypeError, ValueError):
                raise PlanError(path, f"vehicles[{i}].headings_deg", "must be a list of numbers") from None
            if heads.shape != (steps,) or not np.all(np.isfinite(heads)):
                raise PlanError(path, f"vehicles[{i}].headings_deg", f"must be {steps} finite numbers")
            vehicles.append(VehiclePath(int(v["id"]), cells.astype(np.int64), heads))
        ids = [v.id for v in vehicles]
        if len(set(ids)) != len(ids):
            raise PlanError(path, "vehicles", f"duplicate vehicle ids {ids}")
        nums = {}
        for key in ("payoff", "ideal_payoff", "efficiency", "runtime_s"):
            val = need(key, (int, float))
            if not math.isfinite(val):
                raise PlanError(path, key, f"must be finite, got {val!r}")
            nums[key] = float(val)
        known = {"scenario", "method", "steps", "vehicles", "payoff", "ideal_payoff", "efficiency",
                 "runtime_s", "flyable"}
        flyable = doc.get("flyable", True)
        if not isinstance(flyable, bool):
            raise PlanError(path, "flyable", f"must be true or false, got {flyable!r}")
        return cls(
            scenario=str(doc.get("scenario", "")),
            method=str(doc.get("method", "")),
            steps=steps,
            vehicles=tuple(vehicles),
            flyable=flyable,
            extra={k: v for k, v in doc.items() if k not in known},
            **nums,
        )

    @classmethod
    def load(cls, path: str | Path) -> "Plan":
        """Read a plan JSON file; errors name the file and the field."""
        path = Path(path)
        return cls.from_dict(read_json(path, PlanError), path)


HEADINGS_DEG = np.arange(8) * 45.0
"""The 8 lattice headings of Sect. 2.2: 0 = east, 45 = north-east, ..., CCW (Eq. 11)."""

MOVES = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]], dtype=np.int64)
"""Cell offset of one move along heading index h (HEADINGS_DEG[h])."""


def heading_index(delta: np.ndarray) -> np.ndarray:
    """Heading index 0..7 of moves ``delta`` (..., 2); -1 where the move is not one lattice step."""
    delta = np.asarray(delta, dtype=np.int64)
    lut = -np.ones((3, 3), dtype=np.int64)
    lut[MOVES[:, 0] + 1, MOVES[:, 1] + 1] = np.arange(8)
    ok = (np.abs(delta) <= 1).all(axis=-1)
    idx = np.where(ok, lut[np.clip(delta[..., 0] + 1, 0, 2), np.clip(delta[..., 1] + 1, 0, 2)], -1)
    return idx


def headings_from_cells(cells: np.ndarray, start_heading_deg: float | None = None) -> np.ndarray:
    """Headings (deg) on arrival in each cell; the first is the first move's (or the given one)."""
    cells = np.asarray(cells, dtype=np.int64)
    if len(cells) < 2:
        return np.array([0.0 if start_heading_deg is None else start_heading_deg] * len(cells))
    idx = heading_index(np.diff(cells, axis=0))
    heads = np.where(idx >= 0, HEADINGS_DEG[np.clip(idx, 0, 7)], np.nan)
    first = heads[0] if start_heading_deg is None else float(start_heading_deg) % 360.0
    return np.concatenate([[first], heads])


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v
