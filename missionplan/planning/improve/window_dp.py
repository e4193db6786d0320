"""Local improvement of plans by exact lattice dynamic programming (issue 9, "local improvement").

:class:`SegmentImprover` takes valid paths and repeatedly replaces a window of
one vehicle's path, between two fixed states (heading, cell) ``L`` moves
apart, by the best admissible lattice segment of exactly ``L`` moves between
the same two states: a Viterbi sweep over (heading, cell) per move, with the
turn rule (Sect. 2.2), no X^R (Eq. 15) nor a tall building clipped between
centres (``Grid.move_ok``), no cell another vehicle holds at that step (Eq. 14)
nor a move closer than ``separation.MIN_SEPARATION_CELLS`` to another vehicle's move, and cell values the increments (Eq. 7) left by every other look
of the plan. The DP ignores repeated looks inside the window, so a candidate
is kept only when the recomputed payoff (Eq. 8) strictly grows; the plan stays
valid and its payoff never decreases. The last window of a vehicle without
an end point may end anywhere; with one, it must end in the end cell.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from missionplan.world.grid import Grid
from missionplan.planning.improve.lattice_dp import HEADING_LUT, MOVE_XY, NEG, backtrack, mark_blocked, sweep_box
from missionplan.world.separation import CLOSE

class SegmentImprover:
    """Window-by-window exact DP improvement (see module docstring).

    Parameters: ``window`` L (moves per window), ``passes`` over every
    vehicle's path, ``stride`` between window starts (default L // 2).
    Attributes after :meth:`improve`: ``gain_`` payoff gained, ``accepted_``
    number of windows replaced.
    """

    def __init__(self, window: int = 24, passes: int = 2, stride: int | None = None):
        self.window = int(window)
        self.passes = int(passes)
        self.stride = int(stride) if stride else max(1, self.window // 2)

    def improve(self, grid: Grid, paths: list[np.ndarray], vehicles=None, since=None) -> list[np.ndarray]:
        """Improved copies of ``paths`` ((T, 2) cells per vehicle, in ``vehicles`` order).

        ``since``: spans (a, b) of steps changed since these windows were last
        tried on these paths; only windows overlapping one are tried in the
        first pass (None: all). ``changed_`` lists the spans replaced here.
        """
        vehicles = grid.vehicles if vehicles is None else vehicles
        paths = [np.asarray(p, dtype=np.int64).copy() for p in paths]
        T = len(paths[0])
        self.gain_, self.accepted_, self.changed_ = 0.0, 0, []
        if T < 3:
            return paths
        fp = grid.footprints
        n = grid.n
        p = np.append(grid.prob.ravel(), 0.0)
        g = np.append(grid.detect.ravel(), 0.0)
        flat = [grid.flat(c) for c in paths]
        counts = np.zeros(n + 1, dtype=np.int64)
        for f in flat:
            counts += np.bincount(fp[f].ravel(), minlength=n + 1)
        L = self.window
        starts = list(range(1, T - 1, self.stride))
        first = set(starts) if since is None else {a for a in starts for (c0, c1) in since if a <= c1 and a + L >= c0}
        dirty = [set(first) for _ in vehicles]           # windows worth (re)trying per vehicle
        for _ in range(self.passes):
            improved = False
            changed: list[tuple[int, int]] = []
            for i, v in enumerate(vehicles):
                for a in starts:
                    if a not in dirty[i]:
                        continue
                    b = min(T - 1, a + L)
                    if b - a < 2:
                        continue
                    res = self._window(grid, flat, i, a, b, counts, p, g, v.end is not None)
                    if res is None:
                        continue
                    new_cells, delta = res
                    if delta > 1e-15:
                        old = flat[i][a + 1:b + 1]
                        counts -= np.bincount(fp[old].ravel(), minlength=n + 1)
                        counts += np.bincount(fp[new_cells].ravel(), minlength=n + 1)
                        flat[i] = np.concatenate([flat[i][:a + 1], new_cells, flat[i][b + 1:]])
                        self.gain_ += delta
                        self.accepted_ += 1
                        improved = True
                        changed.append((a, b))
                        self.changed_.append((a, b))
            if not improved:
                break
            # next pass: windows overlapping a changed span, for every vehicle (values changed there)
            for i in range(len(vehicles)):
                dirty[i] = {a for a in starts for (c0, c1) in changed if a <= c1 and a + L >= c0}
        return [grid.unflat(f) for f in flat]

    def _window(self, grid, flat, i, a, b, counts, p, g, has_end):
        """Best replacement of cells a+1..b of vehicle i: (new flat cells, payoff delta) or None."""
        fp = grid.footprints
        n = grid.n
        lx, ly = grid.shape
        path = flat[i]
        T = len(path)
        free_end = (b == T - 1) and not has_end
        seg_old = path[a + 1:b + 1]
        # cell values without this window's looks (Eq. 7), on the crop box only
        own = np.bincount(fp[seg_old].ravel(), minlength=n + 1)
        base = counts - own
        h_a = _heading(path[a - 1], path[a], ly)
        Lm = b - a
        # crop: cells within reach of both ends
        r = Lm // 2 + 1
        xs, ys = path[a:b + 1] // ly, path[a:b + 1] % ly
        x0 = max(0, int(xs.min()) - r)
        x1 = min(lx, int(xs.max()) + r + 1)
        y0 = max(0, int(ys.min()) - r)
        y1 = min(ly, int(ys.max()) + r + 1)
        wy = y1 - y0
        box = (np.arange(x0, x1)[:, None] * ly + np.arange(y0, y1)[None, :]).ravel()
        cov = fp[box]                                                          # (nbox, F)
        w = p[cov] * g[cov] * np.power(1.0 - g[cov], base[cov])
        w[cov == n] = 0.0
        sub = w.sum(axis=1).reshape(x1 - x0, wy)
        mok = np.ascontiguousarray(grid.move_ok[:, x0:x1, y0:y1])
        others = [f for j, f in enumerate(flat) if j != i]
        no = len(others)
        oth = np.array([f[a + 1:b + 1] for f in others], dtype=np.int64).reshape(no, Lm)
        osrc = np.array([f[a:b] for f in others], dtype=np.int64).reshape(no, Lm)
        ax, ay = int(path[a] // ly) - x0, int(path[a] % ly) - y0
        ex, ey = (-1, -1) if free_end else (int(path[b] // ly) - x0, int(path[b] % ly) - y0)
        oh = HEADING_LUT[oth // ly - osrc // ly + 1, oth % ly - osrc % ly + 1]   # the others' headings
        best, back = _viterbi(sub, mok, h_a, ax, ay, ex, ey, Lm, oth // ly - x0, oth % ly - y0,
                              osrc // ly - x0, osrc % ly - y0, oh, CLOSE, free_end)
        best = best.reshape(8, -1)
        if free_end:
            hb, qb = np.unravel_index(int(np.argmax(best)), best.shape)
        else:
            ex, ey = int(path[b] // ly) - x0, int(path[b] % ly) - y0
            qb = ex * wy + ey
            if has_end and b == T - 1:
                hb = int(np.argmax(best[:, qb]))
            elif b < T - 1:
                # any arrival heading within 45 deg of the next (kept) move
                h_next = _heading(path[b], path[b + 1], ly)
                allowed = np.array([(h_next - 1) % 8, h_next, (h_next + 1) % 8])
                hb = int(allowed[int(np.argmax(best[allowed, qb]))])
            else:
                hb = int(np.argmax(best[:, qb]))
        if best[hb, qb] <= NEG / 2:
            return None
        cells = backtrack(back, int(hb), int(qb) // wy, int(qb) % wy, x0, y0, ly)
        if np.array_equal(cells, seg_old):
            return None
        # exact payoff change (Eq. 8), including repeated looks: only the cells whose look count changes
        new_own = np.bincount(fp[cells].ravel(), minlength=n + 1)
        touched = np.flatnonzero(new_own[:n] != own[:n])
        q = 1.0 - g[touched]
        delta = float(np.sum(p[touched] * (np.power(q, counts[touched]) - np.power(q, base[touched] + new_own[touched]))))
        return cells, delta


def _heading(c_from: int, c_to: int, ly: int) -> int:
    """Heading index (plan.MOVES) of the lattice move between two flat cells."""
    return int(HEADING_LUT[int(c_to // ly - c_from // ly) + 1, int(c_to % ly - c_from % ly) + 1])


@njit(cache=True)
def _viterbi(gain, mok, h_a, ax, ay, ex, ey, Lm, ox, oy, sx, sy, oh, close, free_end):  # pragma: no cover
    """Viterbi sweep over (heading, cell) of the box for ``Lm`` moves (module docstring).

    ``gain`` (wx, wy) look values (Eq. 7), ``mok`` (8, wx, wy) ``Grid.move_ok``
    cropped to the box, start state (h_a, ax, ay), end cell (ex, ey) unless
    ``free_end``; only cells within Chebyshev distance k of the start after k
    moves and Lm - k of the end are swept (the others reach nothing); ``ox, oy`` (n_other, Lm)
    the other vehicles' cells after each move and ``sx, sy`` before it, in box
    coordinates, ``oh`` their headings: a cell they hold (Eq. 14) or a move that comes closer than
    MIN_SEPARATION_CELLS to theirs (``close`` = separation.CLOSE) is forbidden. Returns the scores
    (8, wx, wy) after the last move and the turn taken (-1/0/+1, ties prefer
    straight, then -1) into each state at each move.
    """
    wx, wy = gain.shape
    best = np.full((8, wx, wy), NEG)
    best[h_a, ax, ay] = 0.0
    back = np.zeros((Lm, 8, wx, wy), dtype=np.int8)
    blk = np.zeros((8, wx, wy), dtype=np.bool_)
    for k in range(Lm):
        nb = np.full((8, wx, wy), NEG)
        add = k < Lm - 1 or free_end
        xa, xb, ya, yb = sweep_box(k, Lm, ax, ay, ex, ey, wx, wy, free_end)
        mark_blocked(blk, k, ox, oy, sx, sy, oh, close, True)
        for h in range(8):
            dx, dy = MOVE_XY[h, 0], MOVE_XY[h, 1]
            hm, hp = (h + 7) % 8, (h + 1) % 8
            for x in range(xa, xb + 1):
                px = x - dx
                if px < 0 or px >= wx:
                    continue
                for y in range(ya, yb + 1):
                    py = y - dy
                    if py < 0 or py >= wy or not mok[h, px, py] or blk[h, x, y]:
                        continue
                    m = best[h, px, py]
                    j = 0
                    v = best[hm, px, py]
                    if v > m:
                        m = v
                        j = -1
                    v = best[hp, px, py]
                    if v > m:
                        m = v
                        j = 1
                    if m <= NEG / 2:
                        continue
                    nb[h, x, y] = m + gain[x, y] if add else m
                    back[k, h, x, y] = j
        mark_blocked(blk, k, ox, oy, sx, sy, oh, close, False)
        best = nb
    return best, back
