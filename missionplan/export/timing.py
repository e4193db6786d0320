"""Legs, speeds and the predicted timeline of a search path (issue 4, "Timing"; issue 10).

The grid step is physical time: ``step_s = cell_size / flight.speed`` (an
orthogonal move at the cruise speed; spec: Scenario, ``flight.speed_m_s``).
A path of T cells is flown as legs: collinear runs merged into one leg, every
turn kept as a waypoint. Two ways to keep the plan's clock:

- ``per-step``: leg k of n_k moves lasts n_k * step_s, so orthogonal legs fly
  at v and diagonal legs at sqrt(2) v;
- ``arrival``: one speed per vehicle so that its whole path lasts (T-1) steps.

Times are seconds after the search start (the vehicle leaving its start cell,
t = 1 of the plan); waypoint k of the per-step timeline is reached at
``(index of its cell) * step_s``.

Also here: :class:`TurnLoad` (turn radius and lateral acceleration of the
45-deg turns), :class:`CornerModel` with :data:`ARDUCOPTER_TUNED` (time lost
per leg, fitted to recorded ArduCopter SITL flights) and
:func:`compensate_corners` (corner-aware leg speeds, issue 10), and
:func:`min_separation` (closest approach of two vehicles on their timelines).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missionplan.core.plan import heading_index

GRAVITY_M_S2 = 9.80665
TIMINGS = ("per-step", "arrival")


@dataclass(frozen=True)
class Legs:
    """A path as legs. ``cells`` (n+1, 2): start cell, every turn cell, end cell.

    ``index`` (n+1,) is the position of each of those cells in the plan path
    (its step is ``index + 1``); ``moves`` (n,) the grid moves per leg;
    ``diagonal`` (n,) whether the leg runs along a diagonal heading;
    ``length_m`` (n,) the leg lengths.
    """

    cells: np.ndarray
    index: np.ndarray
    moves: np.ndarray
    diagonal: np.ndarray
    length_m: np.ndarray

    @property
    def count(self) -> int:
        """Number of legs."""
        return len(self.moves)

    @property
    def turn_deg(self) -> np.ndarray:
        """Heading change (deg, 0..180) at each interior waypoint (n-1,)."""
        d = np.diff(self.cells, axis=0).astype(float)
        ang = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        turn = np.abs((np.diff(ang) + 180.0) % 360.0 - 180.0)
        return turn


def merge_legs(cells: np.ndarray, cell_size_m: float) -> Legs:
    """Merge collinear runs of a lattice path into legs, keeping every turn (issue 4, Build 2).

    ``cells`` (T, 2) must be a chain of the 8 lattice moves (Sect. 2.2); raises
    ValueError naming the first bad step otherwise.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if len(cells) < 2:
        idx = np.zeros(1, dtype=np.int64)
        return Legs(cells[:1], idx, np.zeros(0, np.int64), np.zeros(0, bool), np.zeros(0))
    d = np.diff(cells, axis=0)
    h = heading_index(d)
    bad = np.flatnonzero(h < 0)
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"cells[{k}] -> cells[{k + 1}] ({cells[k].tolist()} -> {cells[k + 1].tolist()}) "
                         "is not one of the 8 lattice moves")
    change = np.flatnonzero(h[1:] != h[:-1]) + 1
    index = np.concatenate([[0], change, [len(cells) - 1]]).astype(np.int64)
    moves = np.diff(index)
    diagonal = (h[index[:-1]] % 2) == 1
    length = moves * cell_size_m * np.where(diagonal, math.sqrt(2.0), 1.0)
    return Legs(cells[index], index, moves, diagonal, length)


def transit_time_s(distance_m: float, speed: float, accel: float) -> float:
    """Rest-to-rest time over ``distance_m`` at ``speed`` with acceleration ``accel`` (trapezoid)."""
    if distance_m <= 0:
        return 0.0
    if distance_m >= speed * speed / accel:
        return distance_m / speed + speed / accel
    return 2.0 * math.sqrt(distance_m / accel)


def per_step_speeds(legs: Legs, step_s: float) -> np.ndarray:
    """Leg speeds (m/s) that keep the plan's step timing: length / (moves * step_s)."""
    return legs.length_m / (legs.moves * step_s)


def arrival_speed(legs: Legs, steps: int, step_s: float) -> float:
    """One speed (m/s) that flies the whole path in exactly (T-1) steps of time."""
    total = float(legs.length_m.sum())
    return total / ((steps - 1) * step_s) if steps > 1 else 0.0


def leg_speeds(legs: Legs, timing: str, steps: int, step_s: float) -> np.ndarray:
    """Leg speeds (m/s) under ``timing`` ('per-step' or 'arrival')."""
    if timing == "per-step":
        return per_step_speeds(legs, step_s)
    if timing == "arrival":
        return np.full(legs.count, arrival_speed(legs, steps, step_s))
    raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")


def waypoint_times(legs: Legs, speeds: np.ndarray) -> np.ndarray:
    """Predicted time (s after the search start) at each leg end point (n+1,), starting at 0."""
    dur = legs.length_m / np.maximum(np.asarray(speeds, dtype=float), 1e-9)
    return np.concatenate([[0.0], np.cumsum(dur)])


@dataclass(frozen=True)
class CornerModel:
    """Predicted time lost on each leg of a waypoint mission (issue 10, conversion side).

    ``loss_k = base_s + rise_s_per_m_s[m] * max(v_k - v_(k-1), 0) + turn_s`` (turn_s
    on legs that end at a turn), where m is the leg's moves (1, 2, >= 3) and
    v_(k-1) the speed before the leg: speeding up after a corner costs time
    (the S-curve applies a new speed late in the leg), cutting a corner within
    the waypoint radius gains a little (``base_s`` < 0).
    """

    name: str
    base_s: float = 0.0
    rise_s_per_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turn_s: float = 0.0

    def leg_loss(self, legs: Legs, speeds: np.ndarray, v_before: float) -> np.ndarray:
        """Predicted loss (s) of every leg flown at ``speeds`` after cruising at ``v_before``."""
        v = np.asarray(speeds, dtype=float)
        prev = np.concatenate([[v_before], v[:-1]])
        alpha = np.asarray(self.rise_s_per_m_s, dtype=float)[np.clip(legs.moves, 1, 3) - 1]
        turn = np.r_[np.full(max(legs.count - 1, 0), self.turn_s), 0.0][:legs.count]
        return self.base_s + alpha * np.maximum(v - prev, 0.0) + turn


NO_CORNER_LOSS = CornerModel("none")

ARDUCOPTER_TUNED = CornerModel("arducopter-sitl-tuned-nav", base_s=-0.10, rise_s_per_m_s=(0.467, 0.270, 0.256))
"""Fitted to the tuned-navigation ArduCopter SITL grid flight (docs/ardupilot.md; tests/data/grid_flight_reference.json) (ArduCopter SITL,
WPNAV_RADIUS 10 m, WPNAV_ACCEL 5 m/s^2, WPNAV_JERK 5, per-step speeds 10 / 14.142 m/s):
over 208 legs, orthogonal legs after a slow-down took 0.10 s less than planned
(sd 0.15), diagonal legs after a 4.14 m/s speed-up 1.83 s more (1 move, sd 0.08),
1.02 s (2 moves) and 0.96 s (3+ moves); see tools/bench_mission_timing.py."""


def constant_turn_model(turn_s: float) -> CornerModel:
    """A model losing ``turn_s`` seconds at every turn and nothing else."""
    return CornerModel(f"constant-{turn_s:g}s", turn_s=float(turn_s)) if turn_s > 0 else NO_CORNER_LOSS


def flown_times(legs: Legs, speeds: np.ndarray, model: CornerModel, v_before: float) -> np.ndarray:
    """Predicted time (s after the search start) at each leg end point under ``model`` (n+1,)."""
    v = np.maximum(np.asarray(speeds, dtype=float), 1e-9)
    dur = legs.length_m / v + model.leg_loss(legs, v, v_before)
    return np.concatenate([[0.0], np.cumsum(dur)])


def _leg_speed_for(L: float, target: float, vp: float, base: float, alpha: float, vmin: float,
                   vmax: float) -> float:
    """Speed whose predicted leg time ``L/v + base + alpha*max(v - vp, 0)`` is ``target`` (or the closest)."""
    t = target - base
    if t > 0 and L / t <= vp:
        v = L / t
    elif alpha <= 0:
        v = L / t if t > 0 else vmax
    else:
        c = t + alpha * vp
        disc = c * c - 4.0 * alpha * L
        v = (c - math.sqrt(disc)) / (2.0 * alpha) if disc >= 0 else math.sqrt(L / alpha)  # else: fastest leg
    return float(min(max(v, vmin), vmax))


def compensate_corners(legs: Legs, speeds: np.ndarray, model: CornerModel, v_before: float, vmin: float,
                       vmax: float, timing: str) -> np.ndarray:
    """Corner-aware leg speeds (issue 10): cancel the model's predicted losses on the plan's clock.

    per-step: leg by leg (a recurrence, so a loop), the speed that brings the
    predicted time at the leg's end back to the planned time, within
    [vmin, vmax]; time a leg cannot make up (a one-move diagonal barely gains
    from a higher command) is made up on the following legs. arrival: the one
    speed (bisection) whose predicted path time is (T-1) steps.
    """
    v0 = np.asarray(speeds, dtype=float)
    if model == NO_CORNER_LOSS or legs.count == 0:
        return v0
    planned = waypoint_times(legs, v0)
    if timing == "arrival":
        total = planned[-1]
        lo, hi = vmin if vmin > 0 else 0.1, vmax
        if flown_times(legs, np.full(legs.count, hi), model, v_before)[-1] > total:
            return np.full(legs.count, hi)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if flown_times(legs, np.full(legs.count, mid), model, v_before)[-1] > total:
                lo = mid
            else:
                hi = mid
        return np.full(legs.count, hi)
    alpha = np.asarray(model.rise_s_per_m_s, dtype=float)[np.clip(legs.moves, 1, 3) - 1]
    out = np.empty(legs.count)
    t, vp = 0.0, v_before
    for k in range(legs.count):
        base = model.base_s + (model.turn_s if k < legs.count - 1 else 0.0)
        target = planned[k + 1] - t
        v = _leg_speed_for(float(legs.length_m[k]), target, vp, base, float(alpha[k]), vmin, vmax)
        t += legs.length_m[k] / v + base + alpha[k] * max(v - vp, 0.0)
        out[k] = vp = v
    return out


@dataclass(frozen=True)
class TurnLoad:
    """Turn geometry at the interior waypoints (issue 4: turn radius and lateral acceleration).

    A turn of angle theta flown as an arc tangent to both legs within half of
    the shorter adjacent leg has radius ``r = (min(L_in, L_out) / 2) / tan(theta / 2)``;
    at speed v it needs the lateral acceleration ``v^2 / r`` and a bank
    (plane) or lean (copter) angle ``atan(a / g)``.
    """

    radius_m: np.ndarray
    lateral_accel_m_s2: np.ndarray
    bank_deg: np.ndarray

    @property
    def max_lateral_accel_m_s2(self) -> float:
        return float(self.lateral_accel_m_s2.max()) if self.lateral_accel_m_s2.size else 0.0

    @property
    def max_bank_deg(self) -> float:
        return float(self.bank_deg.max()) if self.bank_deg.size else 0.0

    @property
    def min_radius_m(self) -> float:
        return float(self.radius_m.min()) if self.radius_m.size else math.inf


def turn_load(legs: Legs, speeds: np.ndarray) -> TurnLoad:
    """Radius, lateral acceleration and bank angle at every turn (see :class:`TurnLoad`)."""
    if legs.count < 2:
        e = np.zeros(0)
        return TurnLoad(e, e, e)
    theta = np.radians(legs.turn_deg)
    half = np.minimum(legs.length_m[:-1], legs.length_m[1:]) / 2.0
    with np.errstate(divide="ignore"):
        radius = np.where(theta > 1e-9, half / np.tan(theta / 2.0), np.inf)
    v = np.maximum(np.asarray(speeds[:-1], float), np.asarray(speeds[1:], float))
    acc = np.where(np.isfinite(radius), v * v / radius, 0.0)
    bank = np.degrees(np.arctan(acc / GRAVITY_M_S2))
    return TurnLoad(radius, acc, bank)


SEPARATION_SAMPLE_S = 0.5
"""Time resolution at which the fleet's predicted separation is sampled."""


def min_separation(points_m: list[np.ndarray], times_s: list[np.ndarray],
                   sample_s: float = SEPARATION_SAMPLE_S) -> tuple[float, float, tuple[int, int]]:
    """Smallest predicted distance (m) between any two vehicles flying straight legs on their timelines.

    ``points_m[i]`` (n_i, 2) waypoints and ``times_s[i]`` (n_i,) their times
    (s after the common search start); a vehicle waits at its first point
    before and at its last point after. Returns (distance, time, (i, j)).
    The plan only keeps vehicles out of one cell at a step (Eq. 14); between
    steps two crossing diagonals may meet, which this reveals.
    """
    if len(points_m) < 2:
        return math.inf, 0.0, (0, 0)
    end = max(float(t[-1]) for t in times_s)
    t = np.arange(0.0, end + sample_s, sample_s)
    pos = np.stack([np.column_stack([np.interp(t, ts, p[:, 0]), np.interp(t, ts, p[:, 1])])
                    for p, ts in zip(points_m, times_s)])  # (V, S, 2)
    i, j = np.triu_indices(len(points_m), 1)
    d = np.linalg.norm(pos[i] - pos[j], axis=-1)  # (pairs, S)
    k = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[k]), float(t[k[1]]), (int(i[k[0]]), int(j[k[0]]))
