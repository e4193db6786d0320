"""Concurrent receding-horizon stepping (paper Sect. 3.4, Eq. 14-17, 33-34).

:class:`Fleet` flies all vehicles one lattice step at a time. At each step
the vehicles decide in turn (least end-point slack first); each sees the looks
of those that already moved (the concurrent update of Table 1) and may only
take an *admissible* heading: turn rule, in the grid, not X^R (Eq. 15), not a
cell another vehicle takes at this step (Eq. 14), and one from which the end
cell is still reachable in exactly the remaining moves (Eq. 17, via
:class:`missionplan.world.reach.ReachTable`), or, without an end point, from which
the remaining moves can be flown at all (:class:`missionplan.world.reach.Viability`).
So every plan the engine returns meets the contract whatever the policy.

A policy is ``policy(fleet, i, cand) -> heading`` where ``cand`` holds the
admissible headings of vehicle i. :func:`rhc_choice` is the N-step RHC of
Eq. 33-34: it scores every turn sequence of length N by the payoff increments
it would collect (Eq. 7, repeated looks at a cell decay by (1-g)), optionally
weighted by a cell mask, and returns the best first heading.

Speed (issue 9): the per-decision work (admissible headings with Eq. 14 and
the separation rule, the N-step sequence scores per first heading, the
transfer step, the look update) runs in :mod:`missionplan.planning.engine.kernels`, the same
arithmetic in the same order as the numpy formulation kept here
(:meth:`Fleet._admissible`, :meth:`Fleet._separated`, :func:`sequence_gains`),
so plans are bit-identical (``tools/plan_fingerprint.py``,
``tests/planning/test_planner_speed.py``).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import numpy as np

from missionplan.planning.engine import kernels as K
from missionplan.world.grid import Grid, Vehicle
from missionplan.world.reach import INF, ReachTable, Viability, heading_sequences, next_headings
from missionplan.core.plan import MOVES
from missionplan.world.separation import MIN_SEPARATION_CELLS, closest_approach

_NEXT = np.array([next_headings(h) for h in range(8)], dtype=np.int64)
"""Headings after heading h (turn rule), (8, 3)."""

_NO_WEIGHT = np.zeros(1)

GAIN_EPS = 1e-15
"""Gains below this are treated as zero (the RHC then follows its guide)."""

BACKTRACK_DEPTH = 12
"""Steps undone per try (growing with repeated tries) when no collision-free joint move exists."""

MAX_BACKTRACKS = 400
"""Randomised backtracks tried before giving up on a plan."""


def exact_end_tables(grid: Grid, vehicles: tuple[Vehicle, ...], steps: int) -> dict[int, ReachTable]:
    """The exact-time ReachTable to the end cell of every vehicle that has one (vehicle index -> table):
    the Eq. 17 test of :class:`Fleet` for T = ``steps``."""
    return {i: ReachTable.for_cells(grid, [v.end], exact=True, max_k=int(steps) + 1)
            for i, v in enumerate(vehicles) if v.end is not None}


class Fleet:
    """The concurrent multi-UAV stepping engine (Eq. 14-17). Results: ``paths()``.

    Parameters: ``grid``, ``vehicles`` (tuple of Vehicle), ``steps`` T; ``end_tables`` and
    ``viability`` when already built for this problem (:func:`exact_end_tables`, ``Viability(grid, T)``),
    ``rng`` for the randomised backtracking (default: a fixed seed).
    Attributes: ``value`` (n + 1,) the current increments p g (1-g)^L (Eq. 7,
    sentinel 0 at n), ``q`` (n + 1,) 1 - g, ``t`` the index of the current cell
    (0..T-1), ``cell[i]``, ``head[i]`` (-1 before the first move), ``end_tables``
    (vehicle index -> exact ReachTable), ``viability``.
    """

    def __init__(self, grid: Grid, vehicles: tuple[Vehicle, ...], steps: int,
                 end_tables: dict[int, ReachTable] | None = None, viability: Viability | None = None,
                 rng: np.random.Generator | None = None):
        from missionplan.core.errors import InputError

        self.grid = grid
        self.rng = np.random.default_rng(0) if rng is None else rng
        self.backtracks_ = 0
        self.vehicles = tuple(vehicles)
        self.T = int(steps)
        self.n = grid.n
        self.value = np.append((grid.prob * grid.detect).ravel(), 0.0)
        self.q = np.append(1.0 - grid.detect.ravel(), 1.0)
        self.fp = grid.footprints
        self.nofly = np.append(grid.nofly.ravel(), True)
        self.move_ok = grid.move_ok_flat
        self._seq_cache: dict = {}
        gpos = grid.detect[grid.detect > 0]
        # one g_s on every cell that can be seen: (1-g)^k factors depend on the sequence shape only
        self.uniform_q = float(1.0 - gpos[0]) if gpos.size and np.all(gpos == gpos[0]) else None
        self.t = 0
        nv = len(self.vehicles)
        self.cell = np.array([grid.flat(v.start) for v in self.vehicles], dtype=np.int64)
        self.head = np.full(nv, -1, dtype=np.int64)
        self._cells = np.zeros((self.T, nv), dtype=np.int64)
        self._cells[0] = self.cell
        self._heads = np.full((self.T, nv), -1, dtype=np.int64)
        self.end_tables = exact_end_tables(grid, self.vehicles, self.T) if end_tables is None else dict(end_tables)
        self.viability = viability if viability is not None else Viability(grid, self.T)
        self._first = [np.array(v.first_headings, dtype=np.int64) for v in self.vehicles]
        self._lx, self._ly = grid.shape
        self._single_uniform = bool(grid.single_cell_looks and self.uniform_q is not None)
        self._feas = [K.feasibility_args(self.end_tables[i] if i in self.end_tables else self.viability)
                      for i in range(nv)]
        self._taken = np.zeros(max(1, nv), dtype=np.int64)      # cells taken at this step (Eq. 14)
        self._mv_from = np.zeros(max(1, nv), dtype=np.int64)    # moves chosen at this step: from cell, heading
        self._mv_head = np.zeros(max(1, nv), dtype=np.int64)
        self._n_mv = 0
        for i, v in enumerate(self.vehicles):
            if self.T == 1:
                if v.end is not None and v.end != v.start:
                    raise InputError(grid.scenario.path if grid.scenario else None, f"vehicles[{v.index}].end_m",
                                     "with steps = 1 the end cell must be the start cell")
                continue
            ok = self._admissible(i, np.array(v.first_headings), self.cell[i], self.T - 1)[0]
            if not ok.any():
                tab = self.end_tables.get(i)
                what = "end_m" if tab is not None else "start_m"
                need = ""
                if tab is not None:
                    d = int(ReachTable.for_cells(grid, [v.end]).min_dist([self.cell[i]])[0])
                    need = f" (needs at least {d + 1} steps)" if d < INF else " (unreachable)"
                raise InputError(grid.scenario.path if grid.scenario else None, f"vehicles[{v.index}].{what}",
                                 f"no admissible path of exactly {self.T} steps{need}")
        for c in self.cell:
            self.look(int(c))

    # ------------------------------------------------------------------ state
    @property
    def remaining(self) -> int:
        """Moves left after the current cell: T - 1 - t."""
        return self.T - 1 - self.t

    def look(self, c: int) -> None:
        """Apply one look from cell c (Eq. 4-7): value *= (1 - g) on its footprint."""
        K.look(self.value, self.q, self.fp, int(c), self.n)

    def _admissible(self, i: int, hs: np.ndarray, c: int, moves_left: int) -> tuple[np.ndarray, np.ndarray]:
        """For headings hs from cell c: (ok, next cells) given ``moves_left`` moves incl. this one."""
        ly = self.grid.shape[1]
        x = c // ly + MOVES[hs, 0]
        y = c % ly + MOVES[hs, 1]
        ok = (x >= 0) & (x < self.grid.shape[0]) & (y >= 0) & (y < ly)
        c2 = np.where(ok, x * ly + y, self.n)
        ok &= self.move_ok[hs, c]  # free landing cell, no tall building clipped between centres
        c2 = np.where(ok, c2, 0)
        ok &= self.state_ok(i, hs, c2, moves_left - 1)
        return ok, c2

    def state_ok(self, i: int, h, c, k) -> np.ndarray:
        """Whether vehicle i can still finish from states (h, c) with k moves left (Eq. 17)."""
        tab = self.end_tables.get(i)
        if tab is not None:
            return tab.feasible(k, h, c)
        return self.viability.feasible(k, h, c)

    def slack(self, i: int) -> int:
        """Spare moves of vehicle i before it must head for its end cell (large without one)."""
        tab = self.end_tables.get(i)
        if tab is None or self.head[i] < 0:
            return 1 << 20
        return self.remaining - int(tab.dist_[self.head[i], self.cell[i]])

    def _slack_key(self, i: int) -> tuple[int, int]:
        """Decision order key of :meth:`step`: (slack, index)."""
        return self.slack(i), i

    def _candidates(self, i: int, taken: np.ndarray, n_taken: int) -> tuple[np.ndarray, np.ndarray]:
        """Admissible headings of vehicle i now and the cells they lead to (Eq. 14-17), given the
        ``n_taken`` cells ``taken`` and the moves already chosen at this step (kernels.candidates)."""
        h0 = self.head[i]
        return K.candidates_compact(self._first[i] if h0 < 0 else _NEXT[h0], int(self.cell[i]), self.T - 1 - self.t,
                                    self._lx, self._ly, self.move_ok, *self._feas[i], taken, n_taken,
                                    self._mv_from, self._mv_head, self._n_mv)

    def _separated(self, c: int, c2: np.ndarray) -> np.ndarray:
        """Whether the moves c -> c2 keep MIN_SEPARATION_CELLS from every move already chosen at this
        step (swaps, diagonal crossings and side entries into a vacated cell meet mid-step, which
        Eq. 14, testing cells only, lets through). The reference the kernel's CLOSE table follows."""
        a0 = self.grid.unflat(c)
        a1 = self.grid.unflat(np.asarray(c2, dtype=np.int64))
        ok = np.ones(len(a1), dtype=bool)
        for j in range(self._n_mv):
            b0 = self.grid.unflat(int(self._mv_from[j]))
            b1 = b0 + MOVES[self._mv_head[j]]
            ok &= closest_approach(a0, a1, b0, b1) >= MIN_SEPARATION_CELLS - 1e-9
        return ok

    # ------------------------------------------------------------------ stepping
    def step(self, policy: Callable) -> bool:
        """Advance every vehicle one move (Table 1's concurrent loop body); False on deadlock."""
        nv = len(self.vehicles)
        base = sorted(range(nv), key=self._slack_key)
        taken = self._taken
        for attempt in range(nv + 1):
            order = base
            self._n_mv = 0
            plan = []
            saved = self.value.copy()          # every attempt's looks are undone when it fails
            failed = None
            for i in order:
                hs, cs = self._candidates(i, taken, len(plan))
                if len(hs) == 0:
                    failed = i
                    break
                if len(hs) > 1:
                    h = int(policy(self, i, hs))
                    j = hs.tolist().index(h)
                else:
                    h, j = int(hs[0]), 0
                c = int(cs[j])
                k = len(plan)
                taken[k] = c
                c0 = int(self.cell[i])
                self._mv_from[k] = c0
                self._mv_head[k] = h
                self._n_mv = k + 1
                plan.append((i, h, c))
                self.look(c)
            self._n_mv = 0
            if failed is None:
                break
            self.value = saved
            if failed == base[0]:
                return False
            base = [failed] + [i for i in base if i != failed]
        else:
            return False
        self.t += 1
        for i, h, c in plan:
            self.head[i] = h
            self.cell[i] = c
        self._cells[self.t] = self.cell
        self._heads[self.t] = self.head
        return True

    def restore(self, t: int) -> None:
        """Go back to step index t (cells, headings, and the values recomputed from the looks)."""
        self.t = int(t)
        self.cell = self._cells[self.t].copy()
        self.head = self._heads[self.t].copy()
        counts = np.bincount(self.fp[self._cells[: self.t + 1].ravel()].ravel(), minlength=self.n + 1)
        self.value = np.append((self.grid.prob * self.grid.detect).ravel(), 0.0) * np.power(self.q, counts)
        self.value[self.n] = 0.0

    def run(self, policy: Callable, progress: Callable | None = None, every: int = 50) -> list[np.ndarray]:
        """Step until t = T and return the paths ((T, 2) cells per vehicle).

        When no collision-free joint move exists (two vehicles forced into one
        cell), the last steps are undone and re-flown with random admissible
        moves, going back further on repeated failures, up to the start
        (randomised backtracking, at most MAX_BACKTRACKS tries).
        """
        random_until = -1
        rand = lambda fl, i, cand: int(fl.rng.choice(cand))  # noqa: E731
        while self.t < self.T - 1:
            if self.step(rand if self.t < random_until else policy):
                if progress is not None and self.t % every == 0:
                    progress(self.t / max(1, self.T - 1), f"step {self.t}/{self.T - 1}")
                continue
            self.backtracks_ += 1
            if self.backtracks_ > MAX_BACKTRACKS:
                raise RuntimeError(f"no collision-free joint move found at step {self.t + 1} (Eq. 14) "
                                   f"after {MAX_BACKTRACKS} randomised backtracks")
            fail_t = self.t
            b = self.backtracks_
            back = b if b <= BACKTRACK_DEPTH else BACKTRACK_DEPTH * (1 + (b - BACKTRACK_DEPTH) // 4)
            self.restore(max(0, self.t - back))
            random_until = fail_t + 1
        return self.paths()

    def paths(self) -> list[np.ndarray]:
        """Paths flown so far, (t + 1, 2) cells per vehicle."""
        cells = self._cells[: self.t + 1]
        return [self.grid.unflat(cells[:, i]) for i in range(len(self.vehicles))]


def sequence_gains(fleet: Fleet, i: int, horizon: int, weight: np.ndarray | None = None,
                   first: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Scores of every N-step heading sequence of vehicle i (Eq. 33): ``(H (S, N), score (S,))``.

    The score sums the increments (Eq. 7) the sequence's looks collect, a cell
    looked at twice gaining (1-g) less the second time; only the admissible
    prefix of a sequence counts (grid, X^R, end/viability). ``weight`` (n + 1,) multiplies cell values (a
    subregion mask, say); ``first`` restricts the first heading.
    """
    N = max(1, min(int(horizon), fleet.remaining))
    h0 = int(fleet.head[i])
    if first is None:
        first = np.array(fleet.vehicles[i].first_headings if h0 < 0 else next_headings(h0))
    first_t = tuple(int(x) for x in first)
    if fleet.grid.single_cell_looks and fleet.uniform_q is not None:
        geo = _single_cell_geometry(fleet, first_t, int(fleet.cell[i]), N)
    else:
        geo = _cached_geometry(fleet, first_t, int(fleet.cell[i]), N)
    H, cells, static_ok, cov, qpow, depth = geo
    k_left = fleet.remaining - 1 - np.arange(N)
    ok = static_ok & fleet.state_ok(i, H, cells, k_left[None, :])
    ok = np.cumprod(ok, axis=1).astype(bool)
    value = fleet.value if weight is None else fleet.value * weight
    okc = ok if depth is None else np.take_along_axis(ok, depth, axis=1)
    gains = value[cov] * qpow * okc
    score = gains.sum(axis=1)
    score = np.where(ok[:, 0], score, -np.inf)
    return H, score


@lru_cache(maxsize=1024)
def _repeat_pattern(first: tuple[int, ...], N: int, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Per sequence and depth, (1-g)^(earlier visits of the same cell): it depends on the offsets only."""
    H, off = heading_sequences(first, N)
    key = off[..., 0] * 4099 + off[..., 1]
    same = (key[:, :, None] == key[:, None, :]) & np.tri(N, N, -1, dtype=bool)[None]
    rep = same.sum(axis=2)
    qpow = np.power(q, rep)
    qpow.setflags(write=False)
    return H, qpow


def _single_cell_geometry(fleet: Fleet, first: tuple[int, ...], c0: int, N: int) -> tuple:
    """:func:`_sequence_geometry` for one-cell looks and one g on every lookable cell (no cache needed)."""
    H, off = heading_sequences(first, N)
    _, qpow = _repeat_pattern(first, N, fleet.uniform_q)
    grid = fleet.grid
    lx, ly = grid.shape
    x = c0 // ly + off[..., 0]
    y = c0 % ly + off[..., 1]
    ok = (x >= 0) & (x < lx) & (y >= 0) & (y < ly)
    cells = np.where(ok, x * ly + y, 0)
    prev = np.empty_like(cells)
    prev[:, 0] = c0
    prev[:, 1:] = cells[:, :-1]
    ok &= fleet.move_ok[H, prev]
    ok = np.cumprod(ok, axis=1).astype(bool)
    cov = np.where(ok, cells, fleet.n)
    return H, cells, ok, cov, qpow, None


SEQ_CACHE_SIZE = 200_000
"""Cached sequence geometries (first headings, cell, N) per Fleet before the cache is cleared."""


def _cached_geometry(fleet: Fleet, first: tuple[int, ...], c0: int, N: int) -> tuple:
    """:func:`_sequence_geometry`, memoised per fleet (at most SEQ_CACHE_SIZE entries)."""
    key = (first, c0, N)
    geo = fleet._seq_cache.get(key)
    if geo is None:
        geo = _sequence_geometry(fleet, *key)
        if len(fleet._seq_cache) > SEQ_CACHE_SIZE:
            fleet._seq_cache.clear()
        fleet._seq_cache[key] = geo
    return geo


def _sequence_geometry(fleet: Fleet, first: tuple[int, ...], c0: int, N: int) -> tuple:
    """Static part of :func:`sequence_gains` for one state: cells, grid/move admissibility and the
    repeated-look factors (1-g)^(earlier looks of the same cell in the sequence) (Eq. 7, 33)."""
    H, off = heading_sequences(first, N)
    grid = fleet.grid
    ly = grid.shape[1]
    x = c0 // ly + off[..., 0]
    y = c0 % ly + off[..., 1]
    ok = (x >= 0) & (x < grid.shape[0]) & (y >= 0) & (y < ly)
    cells = np.where(ok, x * ly + y, fleet.n)
    prev = np.concatenate([np.full((len(H), 1), c0, dtype=np.int64), cells[:, :-1]], axis=1)
    ok &= fleet.move_ok[H, prev]  # sentinel column n is False
    cells = np.where(ok, cells, 0)
    ok = np.cumprod(ok, axis=1).astype(bool)
    if grid.single_cell_looks:
        cov = np.where(ok, cells, fleet.n)                                  # (S, N)
        same = (cov[:, :, None] == cov[:, None, :]) & np.tri(N, N, -1, dtype=bool)[None]
        rep = same.sum(axis=2)
        depth = None
    else:
        F = fleet.fp.shape[1]
        full = np.where(ok[..., None], fleet.fp[cells], fleet.n).reshape(len(H), N * F)
        order = np.argsort(full, axis=1, kind="stable")
        cov = np.take_along_axis(full, order, axis=1)
        newrun = np.ones_like(cov, dtype=bool)
        newrun[:, 1:] = cov[:, 1:] != cov[:, :-1]
        pos = np.broadcast_to(np.arange(cov.shape[1]), cov.shape)
        start = np.maximum.accumulate(np.where(newrun, pos, 0), axis=1)
        rep = pos - start
        depth = order // F
    qpow = np.power(fleet.q[cov], rep)
    return H, cells, ok, cov, qpow, depth


def first_scores(fleet: Fleet, i: int, horizon: int, weight: np.ndarray | None, cand: np.ndarray) -> np.ndarray:
    """Best :func:`sequence_gains` score per first heading in ``cand`` (-inf where inadmissible), by the
    kernels (same arithmetic, same summation order: bit-identical to ``score.reshape(len(cand), -1).max(1)``)."""
    rem = fleet.T - 1 - fleet.t
    N = max(1, min(int(horizon), rem))
    if not (isinstance(cand, np.ndarray) and cand.dtype == np.int64):
        cand = np.asarray(cand, dtype=np.int64)
    first_t = tuple(cand.tolist())
    w, use_w = (_NO_WEIGHT, False) if weight is None else (weight, True)
    c0 = int(fleet.cell[i])
    if fleet._single_uniform:
        qpow = _repeat_pattern(first_t, N, fleet.uniform_q)[1]
        return K.first_scores_single(cand, N, qpow, c0, fleet._lx, fleet._ly, fleet.move_ok, fleet.value, w, use_w,
                                     rem, *fleet._feas[i])
    H, cells, static_ok, cov, qpow, depth = _cached_geometry(fleet, first_t, c0, N)
    has_depth = depth is not None
    return K.first_scores_geo(H, cells, static_ok, cov, qpow, depth if has_depth else cells, has_depth, len(first_t),
                              fleet.value, w, use_w, fleet.remaining, *fleet._feas[i])


def rhc_choice(fleet: Fleet, i: int, cand: np.ndarray, horizon: int, weight: np.ndarray | None = None,
               guide: ReachTable | None = None, rng: np.random.Generator | None = None) -> tuple[int, float]:
    """The RHC decision of Eq. 34: first heading of the best N-step sequence, and its score.

    Candidates ``cand`` are the fleet's admissible headings. When no sequence
    gains anything (score <= GAIN_EPS) and a ``guide`` table is given, the
    heading that gets closest to the guide's targets is taken (a transfer),
    else ties keep the current heading when possible. The scores are those of
    :func:`sequence_gains` (computed by :func:`first_scores`).
    """
    if not (isinstance(cand, np.ndarray) and cand.dtype == np.int64):
        cand = np.asarray(cand, dtype=np.int64)
    per_first = first_scores(fleet, i, horizon, weight, cand)
    h0 = int(fleet.head[i])
    best, j0, ntop, h0_top = K.rhc_pick(per_first, cand, h0)
    if best <= GAIN_EPS and guide is not None:
        return guide_choice(fleet, i, cand, guide), 0.0
    if ntop > 1:
        if h0_top:
            return h0, best
        if rng is not None:
            thr = best - 1e-18 - 1e-9 * abs(best)
            tops = [int(cand[j]) for j, s in enumerate(per_first.tolist()) if s >= thr]
            return tops[rng.integers(len(tops))], best
    return int(cand[j0]), best


def guide_choice(fleet: Fleet, i: int, cand: np.ndarray, guide: ReachTable) -> int:
    """Admissible heading that most reduces the distance to ``guide``'s targets (a transfer step);
    ties: the largest look gain, then the first (kernels.guide_pick)."""
    cand = np.asarray(cand, dtype=np.int64)
    j = K.guide_pick(cand, int(fleet.cell[i]), fleet.grid.shape[1], guide.dist_, fleet.value, fleet.fp)
    return int(cand[j])


def target_max(fleet: Fleet, guide: ReachTable, weight: np.ndarray | None = None) -> float:
    """Largest (weighted) remaining value on a guide table's target cells (kernels.masked_max): when it
    is gone, the guide leads nowhere and is rebuilt."""
    return K.masked_max(fleet.value, _NO_WEIGHT if weight is None else weight, weight is not None, guide.target_idx)


def value_guide(fleet: Fleet, weight: np.ndarray | None = None, frac: float = 0.5) -> ReachTable | None:
    """Guide table towards the cells holding the most remaining value (for zero-gain horizons).

    Targets are the free cells whose (weighted) value is at least ``frac`` of the largest one.
    """
    v = fleet.value[: fleet.n] if weight is None else fleet.value[: fleet.n] * weight[: fleet.n]
    v = np.where(fleet.grid.free.ravel(), v, 0.0)
    top = v.max()
    if top <= GAIN_EPS:
        return None
    return ReachTable(fleet.grid, v >= frac * top)
