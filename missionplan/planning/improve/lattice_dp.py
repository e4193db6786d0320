"""What the two lattice DPs share (:mod:`.window_dp`'s Viterbi over a window, :mod:`.label_dp`'s
label DP over a whole path): the states are (heading, cell) of the lattice motion model (Sect.
2.2), a move k is forbidden into the cells the other vehicles hold then (Eq. 14) and closer
than the separation rule to their moves (:mod:`missionplan.world.separation`), and the best
segment is read back from the turns stored per move.

- :data:`NEG` the score of an unreachable state; :data:`HEADING_LUT` the heading of a cell offset;
  :data:`MOVE_XY` the cell offset of each heading, as the kernels read it;
- :func:`sweep_box` the cells a DP must sweep at move k;
- :func:`mark_blocked` the states the other vehicles forbid at move k;
- :func:`backtrack` the cells of the best segment from the stored turns.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from missionplan.core.plan import MOVES

NEG = -1e300
"""Score of unreachable DP states."""

HEADING_LUT = -np.ones((3, 3), dtype=np.int64)
"""Heading index (``plan.MOVES``) of the cell offset (dx, dy) at ``[dx + 1, dy + 1]``; -1 for (0, 0)."""
HEADING_LUT[MOVES[:, 0] + 1, MOVES[:, 1] + 1] = np.arange(8)

MOVE_XY = np.ascontiguousarray(MOVES, dtype=np.int64)
"""``plan.MOVES`` as a contiguous int64 array for the kernels: (8, 2) cell offset per heading."""


@njit(cache=True)
def sweep_box(k, Lm, ax, ay, ex, ey, wx, wy, free_end):  # pragma: no cover
    """Cells a lattice DP must sweep at move k of Lm: within Chebyshev distance k + 1 of the start
    (ax, ay) and, with an end cell, Lm - k - 1 of it (ex, ey); the rest reach nothing."""
    xa, xb = max(0, ax - k - 1), min(wx - 1, ax + k + 1)
    ya, yb = max(0, ay - k - 1), min(wy - 1, ay + k + 1)
    if not free_end:
        rest = Lm - k - 1
        xa, xb = max(xa, ex - rest), min(xb, ex + rest)
        ya, yb = max(ya, ey - rest), min(yb, ey + rest)
    return xa, xb, ya, yb


@njit(cache=True)
def mark_blocked(blk, k, ox, oy, sx, sy, oh, close, value):  # pragma: no cover
    """Set ``blk[h, x, y]`` to ``value`` for the states (heading, cell) the move into which at move k is
    forbidden by the other vehicles: their cells (Eq. 14) and moves closer than the separation rule
    (``close`` = ``separation.CLOSE``). ``ox, oy`` (n_other, moves) their cells after each move,
    ``sx, sy`` before it, ``oh`` their headings, all in the DP's box coordinates."""
    no = ox.shape[0]
    _, wx, wy = blk.shape
    for o in range(no):
        cx, cy = ox[o, k], oy[o, k]
        if 0 <= cx < wx and 0 <= cy < wy:
            for h in range(8):
                blk[h, cx, cy] = value
        ho = oh[o, k]
        for h in range(8):
            dx, dy = MOVE_XY[h, 0], MOVE_XY[h, 1]
            for rx in range(-2, 3):
                for ry in range(-2, 3):
                    if close[h, ho, rx + 2, ry + 2]:
                        x, y = sx[o, k] + rx + dx, sy[o, k] + ry + dy
                        if 0 <= x < wx and 0 <= y < wy:
                            blk[h, x, y] = value


def backtrack(back, h, x, y, x0, y0, ly):
    """Flat grid cells of the DP's best segment ending in state (h, x, y) of the box whose corner is
    grid cell (x0, y0); ``back[k, h, x, y]`` is the turn (-1/0/+1) taken into each state at move k."""
    Lm = back.shape[0]
    cells = np.empty(Lm, dtype=np.int64)
    for k in range(Lm - 1, -1, -1):
        cells[k] = (x + x0) * ly + (y + y0)
        turn = int(back[k, h, x, y])
        x -= int(MOVES[h, 0])
        y -= int(MOVES[h, 1])
        h = (h + turn) % 8
    return cells
