"""Looks, increments and payoff (paper Sect. 2.1, Eq. 4-10).

- :func:`look_counts`     L^T(m): how many looks covered cell m (Eq. 4-5);
- :func:`increments`      dP(m) = (1 - g(m))^L(m) g(m) p(m), the gain of the next look (Eq. 7);
- :func:`payoff_from_counts`  P_M^T = sum_m p(m) (1 - (1 - g(m))^L(m)) (Eq. 6, 8);
- :func:`payoff_of_paths` the payoff of grid paths (one (T, 2) array per vehicle),
  recomputed from the cells alone (the flight report reuses it on flown cells);
- :func:`payoff_curves`   payoff versus time per vehicle and for the group;
- :func:`ideal_looks`, :func:`ideal_payoff`  the paper's ideal paths (Eq. 9-10):
  at every step every UAV jumps to the look with the largest increment,
  ignoring motion. With one-cell looks this is the sum of the N_u*T largest
  increments, an upper bound of every plan's payoff; with wider looks it is
  the greedy jump sequence (as in the paper), not a certified bound.

All functions take a :class:`missionplan.world.grid.Grid`; cells may be given as
``[..., 2]`` cell arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from missionplan.world.grid import Grid


def _flat_cells(grid: Grid, cells: np.ndarray) -> np.ndarray:
    cells = np.asarray(cells, dtype=np.int64)
    return grid.flat(cells) if cells.shape[-1:] == (2,) and cells.ndim >= 2 else cells


def look_counts(grid: Grid, cells_per_vehicle) -> np.ndarray:
    """L^T(m) (Eq. 4-5): number of looks covering each cell, flat length n.

    ``cells_per_vehicle`` is a sequence of (T, 2) cell arrays (or flat index arrays).
    """
    n = grid.n
    total = np.zeros(n + 1, dtype=np.int64)
    for cells in cells_per_vehicle:
        flat = _flat_cells(grid, np.asarray(cells).reshape(-1, 2)) if np.asarray(cells).ndim == 2 \
            else np.asarray(cells, dtype=np.int64)
        total += np.bincount(grid.footprints[flat].ravel(), minlength=n + 1)
    return total[:n]


def increments(grid: Grid, counts: np.ndarray) -> np.ndarray:
    """dP(m) = (1 - g)^L g p (Eq. 7): the gain of one more look at each cell, flat."""
    g = grid.detect.ravel()
    return np.power(1.0 - g, counts) * g * grid.prob.ravel()


def payoff_from_counts(grid: Grid, counts: np.ndarray) -> float:
    """P_M^T = sum_m p(m) (1 - (1 - g(m))^L(m)) (Eq. 6, 8)."""
    g = grid.detect.ravel()
    return float(np.sum(grid.prob.ravel() * (1.0 - np.power(1.0 - g, counts))))


def payoff_of_paths(grid: Grid, cells_per_vehicle) -> float:
    """Payoff P_M^T (Eq. 8) of grid paths, recomputed from the cells (all looks t = 1..T)."""
    return payoff_from_counts(grid, look_counts(grid, cells_per_vehicle))


def payoff_curves(grid: Grid, cells_per_vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Payoff versus time (Eq. 7-8 accumulated): ``(group (T,), per_vehicle (N_u, T))``.

    Looks are credited in time order, vehicles in index order within a step;
    ``per_vehicle.sum(0) == group`` and ``group[-1]`` equals :func:`payoff_of_paths`.
    Paths may differ in length (the shorter ones simply stop looking).
    """
    paths = [np.asarray(c, dtype=np.int64).reshape(-1, 2) for c in cells_per_vehicle]
    nv = len(paths)
    T = max(len(c) for c in paths)
    F = grid.footprints.shape[1]
    t_idx, v_idx, m_idx = [], [], []
    for v, c in enumerate(paths):
        cov = grid.footprints[grid.flat(c)]                       # (T_v, F)
        t_idx.append(np.repeat(np.arange(len(c)), F))
        v_idx.append(np.full(len(c) * F, v))
        m_idx.append(cov.ravel())
    t_idx, v_idx, m_idx = (np.concatenate(a) for a in (t_idx, v_idx, m_idx))
    keep = m_idx < grid.n
    t_idx, v_idx, m_idx = t_idx[keep], v_idx[keep], m_idx[keep]
    order = np.lexsort((v_idx, t_idx))                            # time, then vehicle
    t_idx, v_idx, m_idx = t_idx[order], v_idx[order], m_idx[order]
    # occurrence number j of each look at cell m (0 for the first look)
    by_cell = np.argsort(m_idx, kind="stable")
    ms = m_idx[by_cell]
    start = np.r_[0, np.flatnonzero(np.diff(ms)) + 1]
    run_start = np.zeros(len(ms), dtype=np.int64)
    run_start[start] = start
    run_start = np.maximum.accumulate(run_start)
    occ = np.empty(len(ms), dtype=np.int64)
    occ[by_cell] = np.arange(len(ms)) - run_start
    g = grid.detect.ravel()[m_idx]
    inc = grid.prob.ravel()[m_idx] * g * np.power(1.0 - g, occ)
    per = np.zeros((nv, T))
    np.add.at(per, (v_idx, t_idx), inc)
    per = np.cumsum(per, axis=1)
    return per.sum(0), per


# ------------------------------------------------------------------ ideal paths

def _top_increments_single(grid: Grid, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k largest one-cell increments: (flat cells, values) sorted by decreasing value (Eq. 9)."""
    v = (grid.prob * grid.detect).ravel()
    q = 1.0 - grid.detect.ravel()
    pos = np.flatnonzero(v > 0)
    v, q = v[pos], q[pos]
    if k <= 0 or pos.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    logq = np.where(q > 0, np.log(np.where(q > 0, q, 1.0)), -np.inf)
    logv = np.log(v)

    def count(log_tau: float) -> np.ndarray:
        """Number of increments v q^j >= tau per cell."""
        ok = logv >= log_tau
        with np.errstate(divide="ignore", invalid="ignore"):
            j = np.where(q > 0, np.floor((log_tau - logv) / np.where(q > 0, logq, -1.0) + 1e-9) + 1, 1)
        return np.where(ok, np.minimum(j, k), 0).astype(np.int64)

    hi = float(logv.max()) + 1.0            # count(hi) = 0 < k
    lo = float(logv.min()) + (k + 1) * float(np.min(np.where(np.isfinite(logq), logq, 0.0))) - 1.0
    if count(lo).sum() < k:                 # fewer positive increments than looks (g = 1 everywhere)
        lo_n = count(lo)
    else:
        lo = _bisect_tau(logv, logq, q > 0, int(k), lo, hi)
        lo_n = count(lo)
    cells = np.repeat(pos, lo_n)
    j = np.arange(len(cells)) - np.repeat(np.cumsum(lo_n) - lo_n, lo_n)
    vals = np.repeat(v, lo_n) * np.power(np.repeat(q, lo_n), j)
    order = np.lexsort((cells, -vals))[:k]
    return cells[order], vals[order]


@njit(cache=True)
def _bisect_tau(logv, logq, qpos, k, lo, hi):  # pragma: no cover
    """The bisection of :func:`_top_increments_single` on log tau (its ``count`` per element, same
    arithmetic): the largest tested log tau with at least k increments >= tau."""
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        total = 0
        for i in range(logv.shape[0]):
            if logv[i] >= mid:
                if qpos[i]:
                    j = np.floor((mid - logv[i]) / logq[i] + 1e-9) + 1
                else:
                    j = 1.0
                total += int(min(j, float(k)))
        if total >= k:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    return lo


def _greedy_looks(grid: Grid, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Greedy jumping looks for footprints wider than a cell (paper's ideal paths, Eq. 9-10)."""
    n = grid.n
    fp = grid.footprints
    value = np.append((grid.prob * grid.detect).ravel(), 0.0)
    q = np.append(1.0 - grid.detect.ravel(), 1.0)
    free = grid.free.ravel()
    gains = np.where(free, value[fp].sum(1), -1.0)
    # cells whose footprint may share a cell with the footprint of c: offsets a - b
    off = grid.footprint_offsets
    diff = np.unique((off[:, None, :] - off[None, :, :]).reshape(-1, 2), axis=0)
    lx, ly = grid.shape
    cells, vals = np.empty(k, dtype=np.int64), np.empty(k)
    for i in range(k):
        c = int(np.argmax(gains))
        cells[i], vals[i] = c, gains[c]
        cov = fp[c]
        value[cov] *= q[cov]
        value[n] = 0.0
        nb = np.array([c // ly, c % ly]) + diff
        nb = nb[(nb[:, 0] >= 0) & (nb[:, 0] < lx) & (nb[:, 1] >= 0) & (nb[:, 1] < ly)]
        nbf = nb[:, 0] * ly + nb[:, 1]
        gains[nbf] = np.where(free[nbf], value[fp[nbf]].sum(1), -1.0)
    return cells, vals


def ideal_looks(grid: Grid, steps: int, n_vehicles: int | None = None) -> np.ndarray:
    """The paper's ideal paths (Sect. 2.1, Eq. 9): flat look cells (T, N_u), best looks first.

    Step t's N_u looks are the (t*N_u ... (t+1)*N_u - 1)-th largest increments;
    the paths jump (not flyable). Cells beyond the positive increments repeat
    the last one.
    """
    nv = len(grid.vehicles) if n_vehicles is None else int(n_vehicles)
    k = int(steps) * nv
    cells, _ = _top_increments_single(grid, k) if grid.single_cell_looks else _greedy_looks(grid, k)
    if len(cells) < k:
        fill = cells[-1] if len(cells) else int(np.flatnonzero(grid.free.ravel())[0])
        cells = np.concatenate([cells, np.full(k - len(cells), fill, dtype=np.int64)])
    return cells.reshape(int(steps), nv)


def ideal_payoff(grid: Grid, steps: int, n_vehicles: int | None = None) -> float:
    """Ideal payoff P_ideal (Eq. 10): the payoff of the ideal paths (N_u*T best looks)."""
    nv = len(grid.vehicles) if n_vehicles is None else int(n_vehicles)
    k = int(steps) * nv
    if grid.single_cell_looks:
        _, vals = _top_increments_single(grid, k)
        return float(math.fsum(vals))
    _, vals = _greedy_looks(grid, k)
    return float(math.fsum(vals))
