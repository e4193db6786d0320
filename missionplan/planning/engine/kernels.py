"""Numba kernels of the planner's hot loops (issue 9, "Speed at scale").

One decision of the concurrent RHC (:class:`missionplan.planning.engine.fleet.Fleet`, paper
Sect. 3.4, Eq. 14-17, 33-34) touches a handful of cells, so numpy's per-call
overhead, not arithmetic, dominated it. These kernels do the same arithmetic
on the same arrays in loops, in the same order, so every plan stays identical
to the numpy formulation (``tools/plan_fingerprint.py`` checks it):

- :func:`feasible` the exact-time test of :meth:`missionplan.world.reach.ReachTable.feasible`
  and :meth:`missionplan.world.reach.Viability.feasible` for one state (Eq. 17);
- :func:`candidates` the admissible headings of one vehicle: turn rule, grid,
  ``Grid.move_ok``, Eq. 17, Eq. 14 and the separation rule
  (``separation.CLOSE``);
- :func:`first_scores_single` / :func:`first_scores_geo` the best N-step
  sequence score per first heading (Eq. 33), sums taken with numpy's own
  pairwise summation (:func:`pairwise_sum`) so they are bit-identical;
- :func:`guide_pick`, :func:`region_value`, :func:`region_excess`, :func:`region_worth`, :func:`masked_max`,
  :func:`look` the small helpers of the policies (transfer step, subregion "done"
  tests, Eq. 4-7 look update).

Feasibility of one vehicle is passed as the tuple built by
:func:`feasibility_args` (kind, dist, holes, final, has_final, k_, history,
stationary).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from missionplan.core.plan import MOVES
from missionplan.world.separation import CLOSE

FEAS_VIABILITY = 0
"""Kind code: :class:`Viability` (``dist`` holds ``life_``; feasible iff life >= k)."""
FEAS_WITHIN = 1
"""Kind code: non-exact :class:`ReachTable` (feasible iff k >= dist)."""
FEAS_EXACT = 2
"""Kind code: exact :class:`ReachTable` with hole bits (and the stationary set ``final_``)."""
FEAS_HISTORY = 3
"""Kind code: exact :class:`ReachTable` answering from its per-k history (irregular holes)."""

_MX = np.ascontiguousarray(MOVES[:, 0])
_MY = np.ascontiguousarray(MOVES[:, 1])
_CLOSE = np.ascontiguousarray(CLOSE)
_D64 = np.zeros((1, 1), dtype=np.uint64)
_DB = np.zeros((1, 1), dtype=bool)
_DU8 = np.zeros((1, 1), dtype=np.uint8)


def feasibility_args(table) -> tuple:
    """The kernel argument tuple for a ReachTable or a Viability (module docstring)."""
    if hasattr(table, "life_"):
        return (FEAS_VIABILITY, table.life_, _D64, _DB, False, 0, _DU8, True)
    if getattr(table, "history_", None) is not None:
        return (FEAS_HISTORY, table.dist_, _D64, _DB, False, int(table.k_), table.history_, bool(table.stationary_))
    if not table.exact:
        return (FEAS_WITHIN, table.dist_, _D64, _DB, False, int(table.k_), _DU8, bool(table.stationary_))
    final = table.final_
    return (FEAS_EXACT, table.dist_, table.holes_, _DB if final is None else final, final is not None,
            int(table.k_), _DU8, bool(table.stationary_))


@njit(cache=True)
def _block_sum(a, s, n):  # pragma: no cover
    """numpy's pairwise summation leaf (n <= 128): 8 running sums, or a plain loop below 8."""
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[s + i]
        return res
    r0, r1, r2, r3 = a[s], a[s + 1], a[s + 2], a[s + 3]
    r4, r5, r6, r7 = a[s + 4], a[s + 5], a[s + 6], a[s + 7]
    i = 8
    m = n - (n % 8)
    while i < m:
        r0 += a[s + i]
        r1 += a[s + i + 1]
        r2 += a[s + i + 2]
        r3 += a[s + i + 3]
        r4 += a[s + i + 4]
        r5 += a[s + i + 5]
        r6 += a[s + i + 6]
        r7 += a[s + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[s + i]
        i += 1
    return res


@njit(cache=True)
def pairwise_sum(a, s, n):  # pragma: no cover
    """numpy's pairwise summation of a[s:s+n] (``DOUBLE_pairwise_sum``): bit-identical to ``a[s:s+n].sum()``.

    Above 128 terms numpy splits n at n/2 rounded down to a multiple of 8 and adds the two halves'
    sums; the split tree is walked with an explicit stack (numba's on-disk cache mishandles recursion).
    """
    if n <= 128:
        return _block_sum(a, s, n)
    ss = np.empty(64, dtype=np.int64)
    ns = np.empty(64, dtype=np.int64)
    st = np.zeros(64, dtype=np.int64)
    acc = np.zeros(64)
    top = 0
    ss[0] = s
    ns[0] = n
    st[0] = 0
    while True:
        cn = ns[top]
        if cn <= 128:
            v = _block_sum(a, ss[top], cn)
            top -= 1
            while True:
                if top < 0:
                    return v
                if st[top] == 0:                  # left half done: keep it, do the right half
                    acc[top] = v
                    st[top] = 1
                    n2 = ns[top] // 2
                    n2 -= n2 % 8
                    top += 1
                    ss[top] = ss[top - 1] + n2
                    ns[top] = ns[top - 1] - n2
                    st[top] = 0
                    break
                v = acc[top] + v                  # both halves done
                top -= 1
        else:
            n2 = cn // 2
            n2 -= n2 % 8
            top += 1
            ss[top] = ss[top - 1]
            ns[top] = n2
            st[top] = 0


@njit(cache=True)
def feasible(kind, dist, holes, final, has_final, k_, hist, stationary, k, h, c):  # pragma: no cover
    """Eq. 17 for one state: can the vehicle finish from (h, c) with k moves left (ReachTable.feasible)."""
    if kind == 0:
        return dist[h, c] >= k
    if kind == 3:
        if k < 0:
            return False
        L = hist.shape[0]
        kk = k if k < L else L - 1
        if (hist[kk, c] >> np.uint8(h)) & np.uint8(1) == 0:
            return False
        if not stationary and k >= L:
            return False
        return True
    d = np.int64(dist[h, c])
    if k < d:
        return False
    if kind == 1:
        return True
    off = k - d
    if off < 64 and (holes[h, c] >> np.uint64(off)) & np.uint64(1) != 0:
        return False
    if has_final and k > k_ and not final[h, c]:
        return False
    return True


@njit(cache=True)
def candidates(hs, c, moves_left, lx, ly, move_ok, kind, dist, holes, final, has_final, k_, hist, stationary,
               taken, n_taken, mv_from, mv_head, n_mv):  # pragma: no cover
    """Admissible headings of one vehicle at cell c (Fleet.candidates, Eq. 14-17 + separation):
    ``(ok (m,), next cells (m,))``. ``taken[:n_taken]`` cells already taken at this step,
    ``(mv_from, mv_head)[:n_mv]`` the moves already chosen at this step."""
    m = hs.shape[0]
    ok = np.zeros(m, dtype=np.bool_)
    c2 = np.zeros(m, dtype=np.int64)
    cx = c // ly
    cy = c % ly
    for j in range(m):
        h = hs[j]
        x = cx + _MX[h]
        y = cy + _MY[h]
        if x < 0 or x >= lx or y < 0 or y >= ly:
            continue
        if not move_ok[h, c]:
            continue
        cc = x * ly + y
        if not feasible(kind, dist, holes, final, has_final, k_, hist, stationary, moves_left - 1, h, cc):
            continue
        bad = False
        for t in range(n_taken):
            if taken[t] == cc:
                bad = True
                break
        if bad:
            continue
        for t in range(n_mv):
            b = mv_from[t]
            rx = cx - b // ly
            ry = cy - b % ly
            if -2 <= rx <= 2 and -2 <= ry <= 2 and _CLOSE[h, mv_head[t], rx + 2, ry + 2]:
                bad = True
                break
        if bad:
            continue
        ok[j] = True
        c2[j] = cc
    return ok, c2


@njit(cache=True)
def candidates_compact(hs, c, moves_left, lx, ly, move_ok, kind, dist, holes, final, has_final, k_, hist,
                       stationary, taken, n_taken, mv_from, mv_head, n_mv):  # pragma: no cover
    """:func:`candidates` returning only the admissible ones: ``(headings, next cells)``."""
    ok, c2 = candidates(hs, c, moves_left, lx, ly, move_ok, kind, dist, holes, final, has_final, k_, hist,
                        stationary, taken, n_taken, mv_from, mv_head, n_mv)
    m = 0
    for j in range(ok.shape[0]):
        if ok[j]:
            m += 1
    ho = np.empty(m, dtype=np.int64)
    co = np.empty(m, dtype=np.int64)
    m = 0
    for j in range(ok.shape[0]):
        if ok[j]:
            ho[m] = hs[j]
            co[m] = c2[j]
            m += 1
    return ho, co


@njit(cache=True)
def first_scores_single(first, N, qpow, c0, lx, ly, move_ok, value, weight, use_weight, remaining,
                        kind, dist, holes, final, has_final, k_, hist, stationary):  # pragma: no cover
    """Best score per first heading of the N-step sequences (Eq. 33) for one-cell looks and one g.

    The sequences are those of ``world.reach.heading_sequences(first, N)`` (first heading, then turns
    -1/0/+1, the last varying fastest), ``qpow (S, N)`` their repeat factors
    (``fleet._repeat_pattern``); each is scored over its admissible prefix (grid, ``move_ok``,
    Eq. 17), -inf where the first move is not admissible. The turn
    tree is walked depth first, so a shared prefix is evaluated once and a dead prefix ends its
    subtree (all its sequences score the prefix). Below 8 steps the running prefix sum plus the
    zeros of the dead tail is exactly numpy's row sum (sequential from -0.0); from 8 steps on,
    :func:`pairwise_sum` of the row is used.

    One function on purpose (the hot loop of every RHC decision): moving the leaf score or the
    set-up into helper kernels, even with ``inline="always"``, made it 20-30 % slower (measured
    at N = 4 / 6 / 9 on a 50x50 map, issue 15).
    """
    nfirst = first.shape[0]
    per = 1
    for _ in range(N - 1):
        per *= 3
    out = np.full(nfirst, -np.inf)
    buf = np.zeros(N)
    pre = np.zeros(N + 1)                 # pre[j]: running sum of buf[:j]
    cellj = np.zeros(N + 1, dtype=np.int64)
    xj = np.zeros(N + 1, dtype=np.int64)
    yj = np.zeros(N + 1, dtype=np.int64)
    hj = np.zeros(N + 1, dtype=np.int64)
    base = np.zeros(N + 1, dtype=np.int64)  # first sequence (row) of the subtree at depth j
    pw = np.zeros(N, dtype=np.int64)        # rows per choice at depth j
    idx = np.zeros(N, dtype=np.int64)
    for j in range(N):
        p3 = 1
        for _ in range(N - 1 - j):
            p3 *= 3
        pw[j] = p3
    pre[0] = -0.0
    cellj[0] = c0
    xj[0] = c0 // ly
    yj[0] = c0 % ly
    j = 0
    idx[0] = 0
    while True:
        if j == 0:
            h = first[idx[0]]
            base[1] = idx[0] * per
        else:
            h = (hj[j] + idx[j] - 1) % 8
            base[j + 1] = base[j] + idx[j] * pw[j]
        x = xj[j] + _MX[h]
        y = yj[j] + _MY[h]
        ok = True
        cell = 0
        if x < 0 or x >= lx or y < 0 or y >= ly:
            ok = False
        else:
            cell = x * ly + y
            if not move_ok[h, cellj[j]]:
                ok = False
            elif not feasible(kind, dist, holes, final, has_final, k_, hist, stationary, remaining - 1 - j, h, cell):
                ok = False
        if ok:
            v = value[cell] * weight[cell] if use_weight else value[cell]
            buf[j] = v * qpow[base[j + 1], j]
        else:
            buf[j] = 0.0
        pre[j + 1] = pre[j] + buf[j]
        if ok and j < N - 1:                  # descend
            cellj[j + 1] = cell
            xj[j + 1] = x
            yj[j + 1] = y
            hj[j + 1] = h
            j += 1
            idx[j] = 0
            continue
        if ok or j > 0:                       # a scored leaf (or a dead subtree below the first move)
            if N < 8:
                sc = pre[j + 1]
                for _ in range(N - 1 - j):
                    sc += 0.0
            else:
                for jj in range(j + 1, N):
                    buf[jj] = 0.0
                sc = pairwise_sum(buf, 0, N)
            f = idx[0]
            if sc > out[f]:
                out[f] = sc
        # next sibling, climbing up when the choices of a depth are used up
        while True:
            idx[j] += 1
            if idx[j] < (nfirst if j == 0 else 3):
                break
            if j == 0:
                return out
            j -= 1


@njit(cache=True)
def first_scores_geo(H, cells, static_ok, cov, qpow, depth, has_depth, nfirst, value, weight, use_weight,
                     remaining, kind, dist, holes, final, has_final, k_, hist, stationary):  # pragma: no cover
    """:func:`first_scores_single` from a cached sequence geometry (fleet._sequence_geometry):
    looks wider than a cell, gains summed in the geometry's (sorted) cover order."""
    S, N = H.shape
    M = cov.shape[1]
    per = S // nfirst
    out = np.full(nfirst, -np.inf)
    ok = np.zeros(N, dtype=np.bool_)
    buf = np.zeros(M)
    for s in range(S):
        alive = True
        for j in range(N):
            if alive:
                if not static_ok[s, j]:
                    alive = False
                elif not feasible(kind, dist, holes, final, has_final, k_, hist, stationary,
                                  remaining - 1 - j, H[s, j], cells[s, j]):
                    alive = False
            ok[j] = alive
        if not ok[0]:
            continue
        for m in range(M):
            d = depth[s, m] if has_depth else m
            if ok[d]:
                cc = cov[s, m]
                v = value[cc] * weight[cc] if use_weight else value[cc]
                buf[m] = v * qpow[s, m]
            else:
                buf[m] = 0.0
        sc = pairwise_sum(buf, 0, M)
        f = s // per
        if sc > out[f]:
            out[f] = sc
    return out


@njit(cache=True)
def rhc_pick(per_first, cand, h0):  # pragma: no cover
    """The choice rule of fleet.rhc_choice on the per-first-heading scores: ``(best, first top index,
    number of tops, whether h0 is a top)``; tops score >= best - 1e-18 - 1e-9 |best|."""
    best = per_first[0]
    for j in range(1, per_first.shape[0]):
        if per_first[j] > best:
            best = per_first[j]
    thr = best - 1e-18 - 1e-9 * abs(best)
    first = -1
    ntop = 0
    h0_top = False
    for j in range(per_first.shape[0]):
        if per_first[j] >= thr:
            if first < 0:
                first = j
            ntop += 1
            if cand[j] == h0:
                h0_top = True
    return best, first, ntop, h0_top


@njit(cache=True)
def guide_pick(cand, c, ly, dist, value, fp):  # pragma: no cover
    """Index into ``cand`` of the transfer step (fleet.guide_choice): least guide distance, then the
    largest look gain, then the first."""
    best = -1
    bd = np.int64(0)
    bg = 0.0
    F = fp.shape[1]
    buf = np.zeros(F)
    cx = c // ly
    cy = c % ly
    for j in range(cand.shape[0]):
        h = cand[j]
        c2 = (cx + _MX[h]) * ly + (cy + _MY[h])
        d = np.int64(dist[h, c2])
        for f in range(F):
            buf[f] = value[fp[c2, f]]
        g = pairwise_sum(buf, 0, F)
        if best < 0 or d < bd or (d == bd and -g < -bg):
            best, bd, bg = j, d, g
    return best


@njit(cache=True)
def region_value(value, idx):  # pragma: no cover
    """(max, sum) of value[idx] (the sum bit-identical to numpy's)."""
    n = idx.shape[0]
    buf = np.empty(n)
    top = -np.inf
    for j in range(n):
        v = value[idx[j]]
        buf[j] = v
        if v > top:
            top = v
    return top, pairwise_sum(buf, 0, n)


@njit(cache=True)
def region_excess(value, idx, tau):  # pragma: no cover
    """sum of (value[idx] - tau) over the terms > 0, bit-identical to numpy's
    ``e[e > 0].sum()`` with ``e = value[idx] - tau`` (gmm_rhc.subregion_excess)."""
    n = idx.shape[0]
    buf = np.empty(n)
    m = 0
    for j in range(n):
        e = value[idx[j]] - tau
        if e > 0:
            buf[m] = e
            m += 1
    return pairwise_sum(buf, 0, m)


@njit(cache=True)
def region_worth(value, idx, tau):  # pragma: no cover
    """(count, sum) of the value[idx] >= tau (gmm_rhc.patch_rate: the cells worth a look)."""
    n = 0
    total = 0.0
    for j in range(idx.shape[0]):
        v = value[idx[j]]
        if v >= tau:
            n += 1
            total += v
    return n, total


@njit(cache=True)
def masked_max(value, weight, use_weight, idx):  # pragma: no cover
    """max of value[idx] (times weight[idx]); -inf when idx is empty."""
    top = -np.inf
    for j in range(idx.shape[0]):
        v = value[idx[j]] * weight[idx[j]] if use_weight else value[idx[j]]
        if v > top:
            top = v
    return top


@njit(cache=True)
def look(value, q, fp, c, n):  # pragma: no cover
    """One look from cell c (Eq. 4-7): value *= (1 - g) on its footprint; sentinel kept 0."""
    for f in range(fp.shape[1]):
        m = fp[c, f]
        value[m] *= q[m]
    value[n] = 0.0
