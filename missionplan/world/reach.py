"""The 8-heading lattice and exact shortest-time tables (paper Sect. 2.2, Eq. 11-17).

State of a vehicle: ``(h, c)``, the heading index h (0 = east, CCW; ``plan.MOVES``)
of the move that brought it into flat cell c. A move turns by -45, 0 or +45 deg
(``h' in {h-1, h, h+1} mod 8``), moves one cell along ``MOVES[h']`` (diagonals
are sqrt(2) long) and never stands still (Eq. 11-13); it must stay in the
grid and out of no-fly cells X^R (Eq. 15).

Tables (all over the 8 x n states, built once per grid by backward
breadth-first sweeps; 8 headings are packed as the bits of one uint8 per cell):

- :class:`ReachTable` for a target set (a subregion, or an end cell):
  ``dist[h, c]`` the least number of moves from state (h, c) to any target
  cell, and, with ``exact=True``, the exact-time feasibility: whether the
  target can be reached in *exactly* k moves (holes above ``dist`` are kept
  as a bit mask). Re-planning a transfer is a lookup: follow a successor whose
  ``dist`` is one less (:meth:`ReachTable.path_from`), and a vehicle with an
  end point keeps ``feasible(T - 1 - t, state)`` true at every step, which
  guarantees arrival at exactly t = T (Eq. 17).
- :class:`Viability`: ``life[h, c]`` the longest admissible continuation from
  a state (capped); a vehicle without an end point only takes moves after
  which it can still fly the remaining steps (no dead ends near walls).

Baselines reuse these: a shortest transfer to an end point is
``ReachTable.for_cells(grid, [end]).path_from(h, c, k)``.
"""

from __future__ import annotations

from functools import cached_property, lru_cache

import numpy as np
from numba import njit

from missionplan.world.grid import Grid
from missionplan.core.plan import MOVES

_MX = np.ascontiguousarray(MOVES[:, 0])
_MY = np.ascontiguousarray(MOVES[:, 1])
_BIT64 = np.left_shift(np.uint64(1), np.arange(64, dtype=np.uint64))

INF = np.int32(1 << 30)
"""Distance of states that cannot reach the target."""

HOLE_BITS = 64
"""Exact-time holes are stored for k in [dist, dist + HOLE_BITS); beyond, reachability is checked exact."""

TURNS = np.array([-1, 0, 1], dtype=np.int64)
"""Allowed turns per step, in units of 45 deg (Sect. 2.2)."""


def successors(h: np.ndarray, c: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 3 successor states of states (h, c): ``(h' (..., 3), c' (..., 3), ok (..., 3))``.

    ``ok`` is False where the move leaves the grid, enters a no-fly cell, or clips a tall
    building between the two cell centres (``Grid.move_ok``).
    """
    h = np.asarray(h, dtype=np.int64)[..., None]
    c = np.asarray(c, dtype=np.int64)[..., None]
    h2 = (h + TURNS) % 8
    ly = grid.shape[1]
    x = c // ly + MOVES[h2, 0]
    y = c % ly + MOVES[h2, 1]
    ok = (x >= 0) & (x < grid.shape[0]) & (y >= 0) & (y < ly)
    c2 = np.where(ok, x * ly + y, 0)
    ok &= grid.move_ok_flat[h2, c]  # lands on a free cell, clear of tall buildings between centres
    return h2, c2, ok


def _bits_free(grid: Grid) -> np.ndarray:
    return np.where(grid.free, np.uint8(0xFF), np.uint8(0))


def _pre(E: np.ndarray, free_bits: np.ndarray, move_bits: np.ndarray) -> np.ndarray:
    """Predecessor states of the state set E (bits = arrival heading): one backward move.

    Bit h' of ``S[c]`` is set iff state (h', c + MOVES[h']) is in E and that move is
    admissible (``Grid.move_bits``); a state (h, c) precedes E iff S[c] has bit h-1, h or h+1 set.
    """
    lx, ly = E.shape
    S = np.zeros_like(E)
    for hp in range(8):
        dx, dy = MOVES[hp]
        bit = np.uint8(1 << hp)
        xs = slice(max(0, -dx), lx - max(0, dx))
        xd = slice(max(0, dx), lx - max(0, -dx))
        ys = slice(max(0, -dy), ly - max(0, dy))
        yd = slice(max(0, dy), ly - max(0, -dy))
        S[xs, ys] |= E[xd, yd] & bit
    S &= move_bits
    rot_l = (S << np.uint8(1)) | (S >> np.uint8(7))     # bit h <- bit h-1
    rot_r = (S >> np.uint8(1)) | (S << np.uint8(7))     # bit h <- bit h+1
    return (S | rot_l | rot_r) & free_bits


_BIT_TABLE = np.unpackbits(np.arange(256, dtype=np.uint8)[:, None], axis=1, bitorder="little").astype(bool)


def _unpack(bits: np.ndarray) -> np.ndarray:
    """(n,) uint8 -> (8, n) bool (bit h -> row h)."""
    return _BIT_TABLE[bits].T


@njit(cache=True)
def _pre_kernel(E, free_bits, move_bits, out):  # pragma: no cover
    """:func:`_pre` in loops (same bits): out = predecessor states of E."""
    lx, ly = E.shape
    for x in range(lx):
        for y in range(ly):
            out[x, y] = np.uint8(_cell_pre(E, free_bits, move_bits, x, y, lx, ly))


@njit(cache=True)
def _cell_pre(E, free_bits, move_bits, x, y, lx, ly):  # pragma: no cover
    """:func:`_pre` at one cell (x, y): the predecessor states of E there (packed headings)."""
    s = 0
    for hp in range(8):
        x2 = x + _MX[hp]
        y2 = y + _MY[hp]
        if 0 <= x2 < lx and 0 <= y2 < ly:
            s |= int(E[x2, y2]) & (1 << hp)
    s &= int(move_bits[x, y])
    rl = ((s << 1) | (s >> 7)) & 0xFF
    rr = ((s >> 1) | (s << 7)) & 0xFF
    return (s | rl | rr) & int(free_bits[x, y])


@njit(cache=True)
def _sweep_changes(E, free_bits, move_bits, exact, changed, nch, stamp, k, newc, newv):  # pragma: no cover
    """E_k at the cells next to the ``changed`` ones: the cells that differ from E_(k-1) into
    (newc, newv); returns their number."""
    lx, ly = E.shape
    Ef = E.ravel()
    nnew = 0
    for j in range(nch):
        cx = changed[j] // ly
        cy = changed[j] % ly
        for x in range(max(0, cx - 1), min(lx, cx + 2)):
            for y in range(max(0, cy - 1), min(ly, cy + 2)):
                c = x * ly + y
                if stamp[c] == k:
                    continue
                stamp[c] = k
                v = _cell_pre(E, free_bits, move_bits, x, y, lx, ly)
                if not exact:
                    v |= int(Ef[c])
                if v != Ef[c]:
                    newc[nnew] = c
                    newv[nnew] = np.uint8(v)
                    nnew += 1
    return nnew


@njit(cache=True)
def _apply_changes(Ef, seenf, dist, newc, newv, nnew, k, exact, changed, gone_cells, in_gone, ngone):  # pragma: no cover
    """Write E_k's changed cells, extend seen and dist, register cells with gone states; returns ngone."""
    for j in range(nnew):
        c = newc[j]
        e = int(newv[j])
        Ef[c] = newv[j]
        changed[j] = c
        sn = int(seenf[c])
        newly = e & ~sn & 0xFF
        if newly:
            for h in range(8):
                if newly & (1 << h):
                    dist[h, c] = k
        sn |= e
        seenf[c] = np.uint8(sn)
        if exact and (sn & ~e & 0xFF) and not in_gone[c]:
            in_gone[c] = True
            gone_cells[ngone] = c
            ngone += 1
    return ngone


@njit(cache=True)
def _mark_holes(Ef, seenf, dist, holes, gone_cells, in_gone, ngone, k, hole_bits):  # pragma: no cover
    """Hole bits at k of the states seen but not in E_k; returns (ngone, irregular)."""
    m = 0
    irregular = False
    for j in range(ngone):
        c = gone_cells[j]
        gone = int(seenf[c]) & ~int(Ef[c]) & 0xFF
        if gone == 0:
            in_gone[c] = False
            continue
        gone_cells[m] = c
        m += 1
        for h in range(8):
            if gone & (1 << h):
                off = k - int(dist[h, c])
                if off >= hole_bits:
                    irregular = True
                    off = hole_bits - 1
                holes[h, c] |= _BIT64[off]
    return m, irregular


@njit(cache=True)
def _copy_row(a, k, row):  # pragma: no cover
    """a[k, :] = row (an explicit loop: numba compiles slice assignments slowly)."""
    for c in range(row.shape[0]):
        a[k, c] = row[c]


@njit(cache=True)
def _grow_rows(a, rows):  # pragma: no cover
    """a copied into a zero array of ``rows`` rows."""
    out = np.zeros((rows, a.shape[1]), dtype=a.dtype)
    for k in range(a.shape[0]):
        for c in range(a.shape[1]):
            out[k, c] = a[k, c]
    return out


@njit(cache=True)
def _reach_sweep(E, free_bits, move_bits, exact, max_k, hole_bits):  # pragma: no cover
    """The backward sweep of :class:`ReachTable` (see its ``__init__``): dist, holes, k, stationary,
    irregular, the last set E and the per-k history (rows 0..k when exact).

    Same sets E_k as the whole-grid sweep, computed incrementally: E_k at a cell depends only on
    E_(k-1) at its 8 neighbours (and, without ``exact``, at itself), so after the first sweep (every
    cell) only the neighbourhoods of the cells that changed in the previous sweep are recomputed.
    The hole bits of the states seen but not in E_k are set at every k, as in the whole-grid sweep.
    """
    lx, ly = E.shape
    n = lx * ly
    E = E.copy()
    dist = np.empty((8, n), dtype=np.int32)
    for h in range(8):
        for c in range(n):
            dist[h, c] = 1 << 30
    holes = np.zeros((8, n if exact else 1), dtype=np.uint64)
    seen = E.copy()
    Ef = E.ravel()
    seenf = seen.ravel()
    for c in range(n):
        if Ef[c] != 0:
            for h in range(8):
                dist[h, c] = 0
    hist = np.zeros((min(max_k + 1, 128) if exact else 1, n), dtype=np.uint8)   # grown on demand
    if exact:
        _copy_row(hist, 0, Ef)
    changed = np.arange(n)                    # the first sweep looks at every cell
    nch = n
    newc = np.empty(n, dtype=np.int64)
    newv = np.empty(n, dtype=np.uint8)
    stamp = np.zeros(n, dtype=np.int64)     # sweep k (>= 1) that last looked at a cell
    gone_cells = np.empty(n, dtype=np.int64)
    in_gone = np.zeros(n, dtype=np.bool_)
    ngone = 0
    k = 0
    stationary = False
    irregular = False
    while k < max_k:
        k += 1
        nnew = _sweep_changes(E, free_bits, move_bits, exact, changed, nch, stamp, k, newc, newv)
        ngone = _apply_changes(Ef, seenf, dist, newc, newv, nnew, k, exact, changed, gone_cells, in_gone, ngone)
        nch = nnew
        if exact:
            if k >= hist.shape[0]:
                hist = _grow_rows(hist, min(max_k + 1, 2 * hist.shape[0]))
            _copy_row(hist, k, Ef)
            ngone, irr = _mark_holes(Ef, seenf, dist, holes, gone_cells, in_gone, ngone, k, hole_bits)
            irregular |= irr
        if nnew == 0:
            stationary = True
            break
    return dist, holes, k, stationary, irregular, E, hist


@njit(cache=True)
def _viability_sweep(free_bits, move_bits, max_k, life):  # pragma: no cover
    """The sweep of :class:`Viability` in loops: life[h, c] = k where state (h, c) drops out at k."""
    lx, ly = free_bits.shape
    A = free_bits.copy()
    An = np.zeros_like(A)
    for k in range(max_k):
        _pre_kernel(A, free_bits, move_bits, An)
        same = True
        for x in range(lx):
            for y in range(ly):
                a = int(A[x, y])
                an = int(An[x, y]) & a
                An[x, y] = np.uint8(an)
                dropped = a & ~an & 0xFF
                if dropped:
                    same = False
                    for h in range(8):
                        if dropped & (1 << h):
                            life[h, x * ly + y] = k
        if same:
            break
        A, An = An, A
    return life


class ReachTable:
    """Least moves from every state to a target set, and exact-time feasibility (Eq. 17).

    Parameters: ``grid``, ``target`` (flat bool mask of target cells, arrival
    with any heading), ``exact`` (also keep exact-time holes), ``max_k``
    (sweep at most this many moves; defaults to ``4 * (Lx + Ly) + 64``).

    Attributes: ``dist_`` (8, n) int32 (``INF`` when unreachable), ``holes_``
    (8, n) uint64 bit k - dist set when the target cannot be reached in exactly
    k moves, ``stationary_`` whether the sweep converged at ``k_`` (the exact
    sets E_k repeat from there on), ``final_`` (8, n) bool the stationary set:
    beyond ``k_`` exactly its states are feasible. ``irregular_`` flags a hole
    more than HOLE_BITS above dist: then ``history_`` keeps every E_k and answers exactly.
    """

    def __init__(self, grid: Grid, target: np.ndarray, *, exact: bool = False, max_k: int | None = None):
        self.grid = grid
        self.exact = exact
        lx, ly = grid.shape
        target = np.asarray(target, dtype=bool).reshape(lx, ly) & grid.free
        self.target = target.ravel()
        max_k = int(4 * (lx + ly) + 64 if max_k is None else max_k)
        free_bits = _bits_free(grid)
        E = np.where(target, np.uint8(0xFF), np.uint8(0))
        dist, holes, k, stationary, irregular, E, history = _reach_sweep(E, free_bits, grid.move_bits, bool(exact),
                                                                        max_k, HOLE_BITS)
        self.irregular_ = bool(irregular)
        self.stationary_ = bool(stationary)
        self.k_ = int(k)
        self.max_k = max_k
        self.dist_ = dist
        self.holes_ = holes if exact else None
        # states outside the stationary set E_inf: infeasible for every k > k_
        self.final_ = _unpack(E.ravel()) if (exact and self.stationary_) else None
        # exact sets E_k per k (packed headings), kept only when holes do not fit the bit mask
        self.history_ = history[: k + 1].copy() if (exact and self.irregular_) else None

    @classmethod
    def for_cells(cls, grid: Grid, cells, **kw) -> "ReachTable":
        """Table for a list of target cells ``[(ix, iy), ...]``."""
        mask = np.zeros(grid.shape, dtype=bool)
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        mask[cells[:, 0], cells[:, 1]] = True
        return cls(grid, mask, **kw)

    def min_dist(self, c) -> np.ndarray:
        """Least moves from cell(s) c whatever the current heading."""
        return self.dist_[:, np.asarray(c, dtype=np.int64)].min(axis=0)

    def moves(self, h: int, c: int) -> int:
        """Least moves from state (heading h, cell c); h < 0 (before the first move): any heading."""
        return int(self.dist_[h, c]) if h >= 0 else int(self.dist_[:, c].min())

    @cached_property
    def target_idx(self) -> np.ndarray:
        """Flat indices of the target cells."""
        return np.flatnonzero(self.target)

    def feasible(self, k, h, c) -> np.ndarray:
        """Whether the target can be reached in exactly k moves from states (h, c) (broadcasting).

        Without ``exact`` this is ``k >= dist`` (reach within k moves).
        """
        k = np.asarray(k, dtype=np.int64)
        if self.history_ is not None:
            kk = np.clip(k, 0, len(self.history_) - 1)
            bits = (self.history_[kk, c] >> np.asarray(h, dtype=np.uint8)) & np.uint8(1)
            ok = bits.astype(bool)
            if not self.stationary_:
                ok &= k < len(self.history_)
            return ok & (k >= 0)
        d = self.dist_[h, c].astype(np.int64)
        ok = k >= d
        if not self.exact:
            return ok
        off = np.clip(k - d, 0, HOLE_BITS - 1)
        hole = ((self.holes_[h, c] >> off.astype(np.uint64)) & np.uint64(1)).astype(bool)
        ok &= ~(hole & (k - d < HOLE_BITS))
        if self.final_ is not None:
            ok &= (k <= self.k_) | self.final_[h, c]
        return ok

    def path_from(self, h: int, c: int, k: int | None = None, first: tuple[int, ...] | None = None) -> list[tuple[int, int]]:
        """A transfer path as states [(h, c), ...] after (h, c): shortest, or of exactly k moves.

        ``first`` restricts the first move's heading (start heading rule);
        ``h`` is then ignored. Returns [] when already there (k None) or
        raises ValueError when infeasible.
        """
        out = []
        rem = None if k is None else int(k)
        for step in range(10 ** 7):
            if rem is None and self.target[c]:
                return out
            if rem == 0:
                if not self.target[c]:
                    raise ValueError("not at the target after k moves")
                return out
            if step == 0 and first is not None:
                hs = np.array(first, dtype=np.int64)
                ly = self.grid.shape[1]
                x, y = c // ly + MOVES[hs, 0], c % ly + MOVES[hs, 1]
                ok = (x >= 0) & (x < self.grid.shape[0]) & (y >= 0) & (y < ly)
                cs = np.where(ok, x * ly + y, 0)
                ok &= self.grid.move_ok_flat[hs, c]
            else:
                hs, cs, ok = successors(h, c, self.grid)
            if rem is None:
                d = np.where(ok, self.dist_[hs, cs], INF)
                j = int(np.argmin(d))
                if d[j] >= INF:
                    raise ValueError("target unreachable")
            else:
                f = ok & self.feasible(rem - 1, hs, cs)
                if not f.any():
                    raise ValueError(f"target not reachable in exactly {rem} moves")
                d = np.where(f, self.dist_[hs, cs], INF)
                j = int(np.argmin(d))
                rem -= 1
            h, c = int(hs[j]), int(cs[j])
            out.append((h, c))
        raise ValueError("path too long")  # pragma: no cover


class Viability:
    """Longest admissible continuation ``life_[h, c]`` from every state, capped at ``max_k``.

    A state with ``life_ >= k`` can fly k more moves without leaving the grid
    or entering X^R (Eq. 15); states inside the viability kernel get ``max_k``.
    """

    def __init__(self, grid: Grid, max_k: int):
        self.grid = grid
        free_bits = _bits_free(grid)
        life = np.full((8, grid.n), int(max_k), dtype=np.int32)
        life[:, ~grid.free.ravel()] = -1
        life = _viability_sweep(free_bits, grid.move_bits, int(max_k), life)
        self.life_ = life
        self.max_k = int(max_k)

    def feasible(self, k, h, c) -> np.ndarray:
        """Whether k more moves can be flown from states (h, c)."""
        return self.life_[h, c] >= np.asarray(k)


@lru_cache(maxsize=64)
def turn_sequences(n: int) -> np.ndarray:
    """All 3^n turn sequences (3^n, n) in {-1, 0, +1} (the RHC's control sequences, Eq. 33)."""
    if n <= 0:
        return np.zeros((1, 0), dtype=np.int64)
    grids = np.meshgrid(*([TURNS] * n), indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


@lru_cache(maxsize=512)
def heading_sequences(first: tuple[int, ...], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Heading sequences (S, n) whose first heading is in ``first``, then +-45 deg turns,
    and their cumulative cell offsets (S, n, 2)."""
    if n <= 0:
        return np.zeros((1, 0), dtype=np.int64), np.zeros((1, 0, 2), dtype=np.int64)
    rest = turn_sequences(n - 1)
    f = np.array(first, dtype=np.int64)
    H = np.empty((len(f) * len(rest), n), dtype=np.int64)
    H[:, 0] = np.repeat(f, len(rest))
    turns = np.tile(rest, (len(f), 1))
    if n > 1:
        H[:, 1:] = (H[:, :1] + np.cumsum(turns, axis=1)) % 8
    off = np.cumsum(MOVES[H], axis=1)
    H.setflags(write=False)
    off.setflags(write=False)
    return H, off


def next_headings(h: int) -> tuple[int, ...]:
    """Headings a move after heading h may take (turn rule, Sect. 2.2); -1 means any (start)."""
    if h < 0:
        return tuple(range(8))
    return ((h - 1) % 8, h, (h + 1) % 8)
