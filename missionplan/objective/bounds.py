"""A certified upper bound on the payoff of every valid plan (issue 9, "Certified bound").

Every plan's payoff (Eq. 8) is a sum of look increments (Eq. 7): the j-th look
at cell m, whenever it happens, adds ``p(m) g(m) (1 - g(m))^j``. So a plan
is a matching of its N_u * T time slots (vehicle i, step t) to increments
(m, j), where slot (i, t) can only take cells that vehicle i can reach by
step t (lattice distance from its start state, with the start heading rule,
at most t - 1 moves, :class:`missionplan.world.reach.ReachTable` semantics) and,
with an end point, from which it can still reach its end cell in the T - t
moves left. Relaxing which vehicle holds which slot (any vehicle's slot at
step t may take a cell reachable by *some* vehicle then) and dropping Eq. 14
gives a scheduling problem with N_u slots per step (N_u * F for looks of F
cells) whose optimum is an upper bound of every valid plan:

- ``release`` bound: cell m only from step ``1 + min_i dist_i(start -> m)``;
  unit jobs with release times and a common deadline T: greedy by weight,
  each accepted job in the earliest free slot at or after its release (exact
  for this matroid, union-find);
- ``deadline`` bound: with end points, cell m only until step
  ``T - min_i dist(m -> end_i)`` (vehicles without an end: T), the mirror image.

The certified bound is the smaller of the two and of the ideal payoff (for
one-cell looks the ideal is itself a bound). It is at most the ideal and at
least every plan's payoff (property-tested).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from missionplan.world.grid import Grid
from missionplan.objective.payoff_model import _top_increments_single, ideal_payoff
from missionplan.world.reach import INF, ReachTable
from missionplan.core.plan import MOVES

CANDIDATE_FACTOR = 3
"""Increments considered per slot (the rest is bounded by the smallest considered)."""


def _post(S: np.ndarray, free_bits: np.ndarray, move_bits: np.ndarray | None = None) -> np.ndarray:
    """Successor states of the state set S (bits = arrival heading): one forward move.

    With ``move_bits`` (``Grid.move_bits``) only admissible moves are taken (no
    tall building clipped between centres, the rule every planner obeys), which
    keeps the bound valid and makes it tighter.
    """
    lx, ly = S.shape
    rot_l = (S << np.uint8(1)) | (S >> np.uint8(7))
    rot_r = (S >> np.uint8(1)) | (S << np.uint8(7))
    allowed = S | rot_l | rot_r            # bit h' set: some state at c may move along h'
    if move_bits is not None:
        allowed &= move_bits
    out = np.zeros_like(S)
    for hp in range(8):
        dx, dy = MOVES[hp]
        bit = np.uint8(1 << hp)
        src_x = slice(max(0, -dx), lx - max(0, dx))
        dst_x = slice(max(0, dx), lx - max(0, -dx))
        src_y = slice(max(0, -dy), ly - max(0, dy))
        dst_y = slice(max(0, dy), ly - max(0, -dy))
        out[dst_x, dst_y] |= allowed[src_x, src_y] & bit
    return out & free_bits


def forward_distance(grid: Grid, starts, max_k: int) -> np.ndarray:
    """Least moves to every cell from the nearest of ``starts`` [(cell, first_headings), ...], flat (n,).

    One multi-source sweep (the minimum over the vehicles is all the bound needs).
    """
    lx, ly = grid.shape
    free_bits = np.where(grid.free, np.uint8(0xFF), np.uint8(0))
    dist = np.full(grid.n, INF, dtype=np.int64)
    S = np.zeros((lx, ly), dtype=np.uint8)
    seen = np.zeros(grid.n, dtype=bool)
    for start, first_headings in starts:
        dist[grid.flat(start)] = 0
        seen[grid.flat(start)] = True
        for h in first_headings:
            x, y = start[0] + MOVES[h, 0], start[1] + MOVES[h, 1]
            if 0 <= x < lx and 0 <= y < ly and grid.free[x, y] and grid.move_ok[h, start[0], start[1]]:
                S[x, y] |= np.uint8(1 << h)
    W = S.copy()
    for k in range(1, max_k + 1):
        cells = W.ravel() != 0
        new = cells & ~seen
        dist[new] = k
        seen |= cells
        Wn = _post(W, free_bits, grid.move_bits) | W
        if np.array_equal(Wn, W):
            break
        W = Wn
        # W holds states reachable in <= k moves; next round gives <= k + 1
    return dist


def _schedule(weights: np.ndarray, times: np.ndarray, T: int, cap: int, release: bool) -> tuple[float, int]:
    """Greedy max-weight unit-job scheduling on T steps of ``cap`` slots; jobs sorted by weight.

    ``release``: job needs a step >= times[j]; else a step <= times[j]. Returns (weight, accepted).
    """
    total, taken = _schedule_kernel(np.ascontiguousarray(weights, dtype=np.float64),
                                    np.ascontiguousarray(times, dtype=np.int64), int(T), int(cap), bool(release))
    return float(total), int(taken)


@njit(cache=True)
def _schedule_kernel(weights, times, T, cap, release):  # pragma: no cover
    """:func:`_schedule` with a union-find over the slots (earliest free slot at or after a step;
    mirrored for deadlines); the accepted weights are added in job order."""
    nslots = T * cap
    parent = np.arange(nslots + 2)        # slot s = (step - 1) * cap + r (mirrored for deadlines); nslots: none left
    total = 0.0
    taken = 0
    for j in range(weights.shape[0]):
        t = times[j]
        if release:
            if t > T:
                continue
            s = max(0, (t - 1) * cap)
        else:
            if t < 1:
                continue
            s = max(0, (T - min(t, T)) * cap)
        root = s
        while parent[root] != root:
            root = parent[root]
        while parent[s] != root:
            nxt = parent[s]
            parent[s] = root
            s = nxt
        s = root
        if s >= nslots:
            continue
        parent[s] = s + 1
        total += weights[j]
        taken += 1
        if taken == nslots:
            break
    return total, taken


def certified_bound(grid: Grid, steps: int, vehicles=None) -> dict:
    """Certified upper bound on the payoff of any valid plan (see module docstring).

    Returns ``{"upper_bound", "release_bound", "deadline_bound", "ideal_payoff"}``.
    """
    vehicles = grid.vehicles if vehicles is None else tuple(vehicles)
    T = int(steps)
    nv = len(vehicles)
    F = int(grid.footprints.shape[1])
    cap = nv * F
    ideal = ideal_payoff(grid, T, nv)
    max_k = 4 * (grid.shape[0] + grid.shape[1]) + 64
    # earliest step each cell can be *covered*: min over vehicles and over cells whose look covers it
    r = forward_distance(grid, [(v.start, v.first_headings) for v in vehicles], min(max_k, T))
    e = np.full(grid.n, -1, dtype=np.int64)          # -1: some vehicle has no end (no deadline)
    any_free_end = any(v.end is None for v in vehicles)
    if not any_free_end:
        tab = ReachTable.for_cells(grid, [v.end for v in vehicles], max_k=max_k)   # nearest end cell
        e = tab.dist_.min(axis=0).astype(np.int64)
    if F > 1:
        fp = grid.footprints
        cover_r = np.full(grid.n + 1, INF, dtype=np.int64)
        np.minimum.at(cover_r, fp.ravel(), np.repeat(r, F))
        r = cover_r[: grid.n]
        if not any_free_end:
            cover_e = np.full(grid.n + 1, INF, dtype=np.int64)
            np.minimum.at(cover_e, fp.ravel(), np.repeat(e, F))
            e = cover_e[: grid.n]
    k = CANDIDATE_FACTOR * T * cap
    cells, vals = _top_increments_single(grid, k)
    w_last = float(vals[-1]) if len(vals) else 0.0
    rel_t = np.where(r[cells] >= INF, T + 1, r[cells] + 1)
    W1, n1 = _schedule(vals, rel_t, T, cap, release=True)
    release = W1 + (T * cap - n1) * w_last if len(vals) == k else W1
    deadline = float("inf")
    if not any_free_end:
        dl_t = np.where(e[cells] >= INF, 0, T - e[cells])
        W2, n2 = _schedule(vals, dl_t, T, cap, release=False)
        deadline = W2 + (T * cap - n2) * w_last if len(vals) == k else W2
    ub = min(release, deadline)
    if F == 1:
        ub = min(ub, ideal)
    return {"upper_bound": float(ub), "release_bound": float(release),
            "deadline_bound": None if deadline == float("inf") else float(deadline), "ideal_payoff": float(ideal)}
