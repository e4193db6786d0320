"""Separation between vehicles during a step, beyond Eq. 14 (flight safety; not in the paper).

Eq. 14 only forbids two vehicles in one cell at a step. Flying straight and in step between cell
centres, two vehicles can still meet mid-step: swapping cells or crossing diagonally (0 cells
apart), or one entering from the side the cell the other is leaving (0.447 cell), or passing
0.707 cell apart. The planners forbid every pair of simultaneous moves whose closest approach is
below :data:`MIN_SEPARATION_CELLS`; :func:`missionplan.planning.validate.check_plan` reports them.
"""

from __future__ import annotations

import numpy as np

from missionplan.core.plan import MOVES

MIN_SEPARATION_CELLS = 0.8
"""Least closest approach (in cells) of two vehicles' simultaneous moves; the next value a lattice
pair can have is 0.894 cell, the ones below are 0, 0.447 and 0.707."""


def closest_approach(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Closest distance (cells) of two vehicles flying a0 -> a1 and b0 -> b1 in the same step (..., 2)."""
    r0 = np.asarray(a0, dtype=float) - np.asarray(b0, dtype=float)
    d = (np.asarray(a1, dtype=float) - a0) - (np.asarray(b1, dtype=float) - b0)
    dd = (d * d).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(dd > 0, np.clip(-(r0 * d).sum(axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0), 0.0)
    r = r0 + s[..., None] * d
    return np.sqrt((r * r).sum(axis=-1))


def _close_offsets() -> np.ndarray:
    """``CLOSE[h, ho, rx + 2, ry + 2]``: a move along h from osrc + (rx, ry) comes too close to a move
    along ho from osrc (|rx|, |ry| <= 2 covers every close pair)."""
    close = np.zeros((8, 8, 5, 5), dtype=bool)
    r = np.stack(np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij"), axis=-1)  # (5, 5, 2)
    for h in range(8):
        for ho in range(8):
            dist = closest_approach(r, r + MOVES[h], np.zeros(2), MOVES[ho])
            close[h, ho] = dist < MIN_SEPARATION_CELLS - 1e-9
    return close


CLOSE = _close_offsets()
"""Table of the too-close relative start offsets per pair of headings (see :func:`_close_offsets`)."""
