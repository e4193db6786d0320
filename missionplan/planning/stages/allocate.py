"""Subregion prioritisation and allocation to UAVs (paper Sect. 3.3, Eq. 25-32).

Our reading of the paper's indices (cells as the unit of area, steps as the
unit of time):

- Eq. 25  R_k: target probability inside subregion k (its free cells not
  already claimed by a higher-priority subregion);
- Eq. 26  A_k: its area, the cells of the ellipse minus the X^R / X^D cells;
- Eq. 27  L_k = A_k / F: the steps one UAV needs to look at every cell once
  (F = cells per look);
- Eq. 28  EP_k = g_s R_k / L_k: expected payoff per step of covering k.
  Priorities are found iteratively: the subregion with the largest EP_k comes
  first and claims its cells, R/A/L/EP of the others are recomputed without
  them, and so on (subregions become disjoint; empty ones are dropped).
- Eq. 29-30 EA_i: the time UAV i needs for its allocated subregions, visited
  in priority order: transfer from its start (lattice shortest time), L_k per
  subregion, transfers between them, and the transfer to its end cell.
- Eq. 31-32 EA = lambda_1 max_i EA_i + lambda_2 sum_i EA_i; the allocation
  minimises EA.

Departure from the paper: the paper finds the allocation by an auction; we
search all N_u^K assignments exhaustively (vectorised; 6,561 for 3 UAVs and
8 subregions), which is exact. Above ``max_exhaustive`` assignments we fall
back to a sequential auction-like insertion (each subregion, in priority
order, goes to the UAV whose EA increase is smallest).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from missionplan.planning.stages.decompose import Subregion
from missionplan.world.grid import Grid

MAX_EXHAUSTIVE = 200_000
"""Largest number of assignments N_u^K searched exhaustively."""

@dataclass(frozen=True)
class Priority:
    """Eq. 25-28 for the kept subregions, in priority order."""

    order: tuple[int, ...]
    cells: tuple[np.ndarray, ...] = field(repr=False)     # disjoint flat masks, in priority order
    R: np.ndarray = field(repr=False)
    A: np.ndarray = field(repr=False)
    L: np.ndarray = field(repr=False)
    EP: np.ndarray = field(repr=False)


def prioritise(grid: Grid, subregions: list[Subregion], cells_per_look: float | None = None) -> Priority:
    """Iterative priorities (Eq. 25-28): highest EP_k first, each claiming its cells."""
    p = grid.prob.ravel()
    usable = ~(grid.nofly | grid.low).ravel()
    F = float(cells_per_look if cells_per_look is not None else max(1.0, _mean_cells_per_look(grid)))
    gs = grid.detection_probability
    masks = [s.cells.copy() for s in subregions]
    claimed = np.zeros(grid.n, dtype=bool)
    left = list(range(len(masks)))
    order, cells, R, A, L, EP = [], [], [], [], [], []
    while left:
        own = [masks[k] & ~claimed for k in left]
        r = np.array([p[m].sum() for m in own])
        a = np.array([np.count_nonzero(m & usable) for m in own], dtype=float)
        length = np.maximum(a / F, 1.0)
        ep = np.where(a > 0, gs * r / length, -1.0)
        j = int(np.argmax(ep))
        if ep[j] <= 0 and not own[j].any():
            break
        k = left.pop(j)
        if not own[j].any():
            continue
        order.append(k)
        cells.append(own[j])
        R.append(r[j]), A.append(a[j]), L.append(length[j]), EP.append(ep[j])
        claimed |= own[j]
    return Priority(tuple(order), tuple(cells), np.array(R), np.array(A), np.array(L), np.array(EP))


def _mean_cells_per_look(grid: Grid) -> float:
    fp = grid.footprints[grid.free.ravel()]
    return float((fp < grid.n).sum(1).mean()) if len(fp) else 1.0


@dataclass(frozen=True)
class Allocation:
    """Result of :class:`Allocator`: ``routes[i]`` is UAV i's subregions (indices into the
    priority order) in visiting order; ``EA_i`` and ``EA`` of Eq. 29-32; ``method``."""

    routes: tuple[tuple[int, ...], ...]
    EA_i: np.ndarray
    EA: float
    method: str


class Allocator:
    """Allocate prioritised subregions to UAVs minimising EA (Eq. 29-32).

    Parameters: ``weights`` (lambda_1, lambda_2), ``max_exhaustive``.
    Call :meth:`fit` with the transfer-time matrices (in steps):
    ``start_to (U, K)``, ``between (K, K)`` (row: from), ``to_end (K, U)``
    (zeros for UAVs without an end), ``start_to_end (U,)`` and the coverage
    times ``L (K,)``; the result is ``allocation_`` (on ties in EA, the first
    assignment in the exhaustive enumeration).
    """

    def __init__(self, weights: tuple[float, float] = (0.7, 0.3), max_exhaustive: int = MAX_EXHAUSTIVE):
        self.weights = (float(weights[0]), float(weights[1]))
        self.max_exhaustive = int(max_exhaustive)

    def objective(self, ea_i: np.ndarray) -> np.ndarray:
        """EA = lambda_1 max_i EA_i + lambda_2 sum_i EA_i (Eq. 31-32), over the last axis."""
        return self.weights[0] * ea_i.max(axis=-1) + self.weights[1] * ea_i.sum(axis=-1)

    def completion_times(self, assign: np.ndarray, start_to, between, to_end, start_to_end, L) -> np.ndarray:
        """EA_i (Eq. 29-30) of assignments ``assign (M, K)`` (UAV per subregion): (M, U)."""
        M, K = assign.shape
        U = start_to.shape[0]
        t = np.zeros((M, U))
        last = np.full((M, U), -1, dtype=np.int64)
        rows = np.arange(M)
        for k in range(K):                          # priority order
            u = assign[:, k]
            prev = last[rows, u]
            trans = np.where(prev < 0, start_to[u, k], between[np.maximum(prev, 0), k])
            t[rows, u] += trans + L[k]
            last[rows, u] = k
        uu = np.broadcast_to(np.arange(U), (M, U))
        fin = np.where(last < 0, start_to_end[uu], to_end[np.maximum(last, 0), uu])
        return t + fin

    def fit(self, start_to, between, to_end, start_to_end, L) -> "Allocator":
        """Find the allocation minimising EA (exhaustive, or insertion above ``max_exhaustive``)."""
        start_to, between, to_end = (np.asarray(a, dtype=float) for a in (start_to, between, to_end))
        start_to_end, L = np.asarray(start_to_end, dtype=float), np.asarray(L, dtype=float)
        U, K = start_to.shape
        if K == 0:
            ea = start_to_end.copy()
            self.allocation_ = Allocation(tuple(() for _ in range(U)), ea, float(self.objective(ea)), "none")
            return self
        if U ** K <= self.max_exhaustive:
            M = U ** K
            digits = (np.arange(M)[:, None] // (U ** np.arange(K))[None, :]) % U
            obj = np.inf
            chunk = 50_000
            for s in range(0, M, chunk):
                a = digits[s:s + chunk]
                ea_i = self.completion_times(a, start_to, between, to_end, start_to_end, L)
                objs = self.objective(ea_i)
                j = int(np.argmin(objs))
                if objs[j] < obj:                   # ties: the earlier assignment
                    obj, assign, ea = float(objs[j]), a[j].copy(), ea_i[j].copy()
            method = "exhaustive"
        else:
            assign = np.zeros(K, dtype=np.int64)
            for k in range(K):
                trial = np.repeat(assign[None, :k + 1], U, axis=0)
                trial[:, k] = np.arange(U)
                ea_i = self.completion_times(trial, start_to[:, :k + 1], between[:k + 1, :k + 1],
                                             to_end[:k + 1], start_to_end, L[:k + 1])
                assign[k] = int(np.argmin(self.objective(ea_i)))
            ea = self.completion_times(assign[None], start_to, between, to_end, start_to_end, L)[0]
            obj = float(self.objective(ea[None])[0])
            method = "insertion"
        routes = tuple(tuple(int(k) for k in np.flatnonzero(assign == u)) for u in range(U))
        self.allocation_ = Allocation(routes, ea, obj, method)
        return self


def transfer_matrices(grid: Grid, vehicles, region_tables, region_cells, end_tables) -> tuple:
    """Lattice transfer times for :meth:`Allocator.fit` from ReachTables (Sect. 3.3, 3.4).

    ``region_tables[k]`` is the (non-exact) ReachTable of subregion k,
    ``region_cells[k]`` its flat mask, ``end_tables`` maps vehicle index to
    the end cell's ReachTable. Returns (start_to, between, to_end, start_to_end).
    """
    U, K = len(vehicles), len(region_tables)
    big = 10.0 * (grid.shape[0] + grid.shape[1]) * 8
    start_flat = [grid.flat(v.start) for v in vehicles]
    start_to = np.zeros((U, K))
    between = np.zeros((K, K))
    to_end = np.zeros((K, U))
    start_to_end = np.zeros(U)
    for k, tab in enumerate(region_tables):
        d = tab.dist_.min(axis=0).astype(float)
        d[d >= 1 << 29] = big
        for u, s in enumerate(start_flat):
            start_to[u, k] = d[s]
        for j in range(K):
            between[j, k] = d[region_cells[j]].min() if j != k else 0.0
    for u, v in enumerate(vehicles):
        tab = end_tables.get(u)
        if tab is None:
            continue
        d = tab.dist_.min(axis=0).astype(float)
        d[d >= 1 << 29] = big
        start_to_end[u] = d[start_flat[u]]
        for k in range(K):
            to_end[k, u] = d[region_cells[k]].min()
    return start_to, between, to_end, start_to_end
