"""Whole-path search for one vehicle with the others fixed (issue 9, "DP over whole paths").

The payoff (Eq. 8) of a path is not a sum of fixed cell values: a second look
at a cell is worth (1 - g) of the first (Eq. 7). The exact lattice DP of
:mod:`missionplan.planning.improve.window_dp` scores every visit at full value, so over a whole
path it circles the best cells. The *label DP* (:func:`_label_dp`) is a
path-dependent Viterbi: every (heading, cell) state keeps one label, the best
partial path reaching it, with the set of cells that path has already looked
at (a bitset over the :data:`LABEL_CELLS` most valuable cells), and a move
into a cell gains the first-look or the repeat increment accordingly. One
label per state drops the principle of optimality (a worse-scoring partial
path with fresher cells ahead is forgotten), so it is a heuristic, but each
label's score is exact for its own path. Moves obey the turn rule and the
start heading (spec start_heading_deg), X^R (Eq. 15) and ``Grid.move_ok``, the
end cell at t = T (Eq. 17), no cell another vehicle holds at that step (Eq. 14)
and the separation rule (:mod:`missionplan.world.separation`).

- :func:`label_path`: the best path of one vehicle given the others' paths;
- :class:`LabelDescent`: coordinate descent, each vehicle's whole path
  replaced in turn when the plan's payoff grows (never worse, stays valid);
- :func:`label_construct`: a plan built vehicle after vehicle.

Tried and dropped (measured on 4-8 random maps, see :mod:`missionplan.planning.methods.best`):
Lagrangian multipliers on revisited cells for the plain DP (it keeps circling,
never beat the incumbent), a receding-horizon policy with a 20-30 move DP
look-ahead (5-8 % below the GMM-RHC variants), and kick-and-repair iterated
local search over DP windows (+1.5 % at T = 100 alone, +0.05 % after the
label DP, for 0.6 s).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from missionplan.world.grid import Grid
from missionplan.planning.improve.lattice_dp import HEADING_LUT, MOVE_XY, NEG, backtrack, mark_blocked, sweep_box
from missionplan.world.separation import CLOSE

def _counts(grid: Grid, flat: list[np.ndarray]) -> np.ndarray:
    """Look counts L(m) (Eq. 4-5) of flat paths, length n + 1 (sentinel)."""
    counts = np.zeros(grid.n + 1, dtype=np.int64)
    for f in flat:
        counts += np.bincount(grid.footprints[f].ravel(), minlength=grid.n + 1)
    return counts


def _payoff(p: np.ndarray, g: np.ndarray, counts: np.ndarray) -> float:
    """P_M^T = sum p (1 - (1 - g)^L) (Eq. 8) on flat arrays with sentinel."""
    return float(np.sum(p * (1.0 - np.power(1.0 - g, counts))))


LABEL_CELLS = 1024
"""Most cells a label remembers (16 words of bits); fewer on short plans, see :func:`remembered_cells`."""

LABEL_MIN_CELLS = 256
LABEL_CELLS_PER_LOOK = 2
"""Cells remembered per look of the plan (N_u * T), between LABEL_MIN_CELLS and LABEL_CELLS: on 8
random maps 512 instead of 1024 cells lost nothing at T = 100 and 300 (0.2 % at T = 500 and 700)."""


def remembered_cells(n_vehicles: int, steps: int) -> int:
    """How many of the most valuable cells the labels remember for a plan of N_u * T looks."""
    return int(min(LABEL_CELLS, max(LABEL_MIN_CELLS, LABEL_CELLS_PER_LOOK * n_vehicles * steps)))


def _look_values(grid: Grid, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per look position (n,): the first-look gain given ``counts`` (Eq. 7 summed over the footprint,
    Eq. 3) and the gain of looking again right after (each footprint cell once more)."""
    n = grid.n
    p, g = grid.p_flat, grid.g_flat
    inc = p * g * np.power(1.0 - g, counts)
    inc[n] = 0.0
    fp = grid.footprints
    if fp.shape[1] == 1:
        return inc[:n], (inc * (1.0 - g))[:n]
    return inc[fp].sum(axis=1), (inc * (1.0 - g))[fp].sum(axis=1)


@njit(cache=True)
def _label_dp(val, rep, bit_of, W, mok, init, ax, ay, ex, ey, Lm, ox, oy, sx, sy, oh, close):  # pragma: no cover
    """Path-dependent Viterbi: one label (best partial path) per (heading, cell) state.

    Like :func:`missionplan.planning.improve.window_dp._viterbi` over the whole grid from (ax, ay) (``init[h]``: the
    first move may take heading h, spec start_heading_deg; end cell (ex, ey) or -1 for a free end),
    but each label carries the
    set of remembered cells (``bit_of[c]`` >= 0, a bitset of ``W`` words) its partial path has looked
    at, and a look at a cell already in the set gains ``rep[c]`` instead of ``val[c]`` (Eq. 7: the
    second look is worth (1 - g) of the first). Others' cells and too-close moves are forbidden
    (:func:`missionplan.planning.improve.lattice_dp.mark_blocked`). Returns the scores (8, lx, ly) after the last move and the turn
    (-1/0/+1) taken into each state at each move.
    """
    wx, wy = val.shape
    best = np.full((8, wx, wy), NEG)
    bits = np.zeros((8, wx, wy, W), dtype=np.uint64)
    b0 = bit_of[ax, ay]
    for h in range(8):
        best[h, ax, ay] = 0.0
        if b0 >= 0:
            bits[h, ax, ay, b0 >> 6] |= np.uint64(1) << np.uint64(b0 & 63)
    back = np.zeros((Lm, 8, wx, wy), dtype=np.int8)
    free_end = ex < 0
    nb = np.full((8, wx, wy), NEG)
    nbits = np.zeros((8, wx, wy, W), dtype=np.uint64)
    blk = np.zeros((8, wx, wy), dtype=np.bool_)
    one = np.uint64(1)
    for k in range(Lm):
        xa, xb, ya, yb = sweep_box(k, Lm, ax, ay, ex, ey, wx, wy, free_end)
        mark_blocked(blk, k, ox, oy, sx, sy, oh, close, True)
        nb[:] = NEG
        for h in range(8):
            if k == 0 and not init[h]:
                continue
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
                    bc = bit_of[x, y]
                    v1, v2 = val[x, y], rep[x, y]
                    m = NEG
                    j = 0
                    hh = h
                    for jj in range(3):
                        if jj == 0:
                            hq, tq = h, 0
                        elif jj == 1:
                            hq, tq = hm, -1
                        else:
                            hq, tq = hp, 1
                        s0 = best[hq, px, py]
                        if s0 <= NEG / 2:
                            continue
                        if bc >= 0 and (bits[hq, px, py, bc >> 6] >> np.uint64(bc & 63)) & one:
                            s0 += v2
                        else:
                            s0 += v1
                        if s0 > m:
                            m = s0
                            j = tq
                            hh = hq
                    if m <= NEG / 2:
                        continue
                    nb[h, x, y] = m
                    back[k, h, x, y] = j
                    for w in range(W):
                        nbits[h, x, y, w] = bits[hh, px, py, w]
                    if bc >= 0:
                        nbits[h, x, y, bc >> 6] |= one << np.uint64(bc & 63)
        mark_blocked(blk, k, ox, oy, sx, sy, oh, close, False)
        best, nb = nb, best
        bits, nbits = nbits, bits
    return best, back


def label_path(grid: Grid, val: np.ndarray, rep: np.ndarray, vehicle, steps: int, others: list[np.ndarray],
               cells_kept: int = LABEL_CELLS) -> np.ndarray | None:
    """Flat cells (T,) of vehicle ``vehicle``'s path by the label DP (:func:`_label_dp`) on per-cell first
    and repeated look values ``val``/``rep`` (n,), with ``others`` fixed (Eq. 14, separation); None when
    no admissible path exists. The ``cells_kept`` most valuable cells are remembered per label."""
    lx, ly = grid.shape
    T = int(steps)
    s = grid.flat(vehicle.start)
    if T == 1:
        return np.array([s], dtype=np.int64)
    n = grid.n
    kept = np.argsort(-val, kind="stable")[:min(cells_kept, n)]
    kept = kept[val[kept] > 0]
    bit_of = np.full(n, -1, dtype=np.int64)
    bit_of[kept] = np.arange(len(kept))
    W = max(1, (len(kept) + 63) // 64)
    no = len(others)
    oth = np.array([f[1:T] for f in others], dtype=np.int64).reshape(no, T - 1)
    osrc = np.array([f[0:T - 1] for f in others], dtype=np.int64).reshape(no, T - 1)
    oh = HEADING_LUT[oth // ly - osrc // ly + 1, oth % ly - osrc % ly + 1]
    init = np.zeros(8, dtype=np.bool_)
    init[list(vehicle.first_headings)] = True
    has_end = vehicle.end is not None
    ex, ey = (int(vehicle.end[0]), int(vehicle.end[1])) if has_end else (-1, -1)
    best, back = _label_dp(np.ascontiguousarray(val.reshape(lx, ly)), np.ascontiguousarray(rep.reshape(lx, ly)),
                           bit_of.reshape(lx, ly), W, np.ascontiguousarray(grid.move_ok), init,
                           int(vehicle.start[0]), int(vehicle.start[1]), ex, ey, T - 1,
                           oth // ly, oth % ly, osrc // ly, osrc % ly, oh, CLOSE)
    if has_end:
        hb = int(np.argmax(best[:, ex, ey]))
        if best[hb, ex, ey] <= NEG / 2:
            return None
        xb, yb = ex, ey
    else:
        hb, xb, yb = np.unravel_index(int(np.argmax(best)), best.shape)
        if best[hb, xb, yb] <= NEG / 2:
            return None
    cells = backtrack(back, int(hb), int(xb), int(yb), 0, 0, ly)
    return np.concatenate([[s], cells]).astype(np.int64)


class LabelDescent:
    """Coordinate descent over vehicles with the label DP over whole paths (module docstring).

    Parameters: ``rounds``, ``cells_kept``. Attributes after :meth:`improve`: ``gain_``, ``accepted_``.
    """

    def __init__(self, rounds: int = 1, cells_kept: int | None = None):
        self.rounds = int(rounds)
        self.cells_kept = cells_kept

    def improve(self, grid: Grid, paths: list[np.ndarray], vehicles=None) -> list[np.ndarray]:
        """Improved copies of ``paths`` ((T, 2) cells per vehicle, in ``vehicles`` order)."""
        vehicles = grid.vehicles if vehicles is None else vehicles
        flat = [grid.flat(np.asarray(c, dtype=np.int64)) for c in paths]
        fp = grid.footprints
        n = grid.n
        p, g = grid.p_flat, grid.g_flat
        counts = _counts(grid, flat)
        pay = _payoff(p, g, counts)
        start = pay
        self.accepted_ = 0
        T = len(flat[0])
        kept = remembered_cells(len(vehicles), T) if self.cells_kept is None else int(self.cells_kept)
        for _ in range(self.rounds):
            improved = False
            for i, v in enumerate(vehicles):
                own = np.bincount(fp[flat[i]].ravel(), minlength=n + 1)
                rest = counts - own
                base = rest.copy()
                base[fp[flat[i][0], 0]] += 1                         # the start look is fixed
                val, rep = _look_values(grid, base)
                others = [f for j, f in enumerate(flat) if j != i]
                new = label_path(grid, val, rep, v, T, others, kept)
                if new is None:
                    continue
                nc = rest + np.bincount(fp[new].ravel(), minlength=n + 1)
                npay = _payoff(p, g, nc)
                if npay > pay + 1e-15:
                    flat[i], counts, pay = new, nc, npay
                    self.accepted_ += 1
                    improved = True
            if not improved:
                break
        self.gain_ = pay - start
        return [grid.unflat(f) for f in flat]


def label_construct(grid: Grid, vehicles, steps: int, order=None, cells_kept: int | None = None) -> list[np.ndarray] | None:
    """Sequential whole-horizon label DP (issue 9, "constructive variant"): vehicle after vehicle (in
    ``order``), the best path on the increments (Eq. 7) the earlier ones left, avoiding their cells and
    moves (Eq. 14, separation). (T, 2) paths in ``vehicles`` order, or None when a vehicle finds no
    admissible path among the earlier ones."""
    n = grid.n
    fp = grid.footprints
    order = range(len(vehicles)) if order is None else order
    kept = remembered_cells(len(vehicles), steps) if cells_kept is None else int(cells_kept)
    counts = np.zeros(n + 1, dtype=np.int64)
    for v in vehicles:
        counts[fp[grid.flat(v.start)]] += 1                 # every start look is fixed
    counts[n] = 0
    done: dict[int, np.ndarray] = {}
    for i in order:
        v = vehicles[i]
        val, rep = _look_values(grid, counts)
        cells = label_path(grid, val, rep, v, steps, list(done.values()), kept)
        if cells is None:
            return None
        done[i] = cells
        counts += np.bincount(fp[cells[1:]].ravel(), minlength=n + 1)
        counts[n] = 0
    return [grid.unflat(done[i]) for i in range(len(vehicles))]
