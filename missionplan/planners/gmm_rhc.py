"""GMM-RHC, the paper's planner (Yao, Wang & Ji 2017, Sect. 3, Table 1, Eq. 18-34).

1. Decompose p(m) into Gaussian subregions (:mod:`missionplan.decompose`, Sect. 3.2).
2. Prioritise them and allocate them to the UAVs (:mod:`missionplan.allocate`, Sect. 3.3).
3. Concurrent RHC (Sect. 3.4, Table 1): every UAV works through its
   subregions in priority order. Outside its current subregion it flies the
   shortest lattice transfer towards it (the paper uses IFDS; we follow the
   exact shortest-time table over (cell, heading) avoiding X^R, ties broken
   by the gain on the way). Inside, it grows a coverage segment one step at
   a time with the N-step RHC of Eq. 33-34, scoring the increments of all
   the predicted looks as Eq. 33 reads (``region_gain_only=True`` counts only
   those inside the subregion; measured worse: mean efficiency 86.8 vs
   88.9 % on 6 random maps, 90.6 vs 93.9 % on 4 paper-2-like maps). The
   subregion is done when its remaining probability of detection has dropped
   to (1 - g_s) of its initial value (every cell looked at once, on
   average), or when none of its cells still offers an increment of at least
   tau_T, the smallest increment the ideal paths of this T use (Eq. 9; short
   missions skim the best cells, long ones cover more), or after
   ``COVER_TIME_FACTOR`` * L_k steps. With all its subregions done a UAV
   continues with the RHC on the whole map (towards the richest remaining
   cells when the horizon sees nothing). All transfers are re-planned after
   each step (table lookups), Eq. 14 holds between the UAVs, and arrival at
   the end cell at exactly t = T is guaranteed by the engine
   (:class:`missionplan.rhc.Fleet`).

Departures from the paper: exhaustive allocation instead of an auction
(exact, see :mod:`missionplan.allocate`); lattice shortest paths instead of
IFDS; the subregion "done" rule above (the paper does not give one we could
apply on a lattice; the tau_T part raised the mean efficiency on random maps
from 85.5 to 86.9 % and on paper-2-like maps from 87.3 to 90.9 %).
"""

from __future__ import annotations

import numpy as np

from ..allocate import Allocator, prioritise, transfer_matrices
from ..decompose import GMMDecomposition
from ..grid import Grid
from ..motion import ReachTable
from .. import kernels as K
from ..rhc import _NO_WEIGHT, GAIN_EPS, Fleet, guide_choice, rhc_choice, value_guide
from . import PlannerOutput, register

COVER_TIME_FACTOR = 1.0
"""A UAV leaves a subregion after this many times its coverage time L_k at most."""

DONE_THRESHOLD = 1.0
"""A subregion is done when no cell in it offers an increment of at least this many tau_T
(tau_T: the smallest of the N_u*T increments of the ideal paths, Eq. 9)."""


class GMMRHCPlanner:
    """The GMM-RHC planner (Sect. 3). Parameters from ``PlannerConfig``; after :meth:`plan`:
    ``decomposition_``, ``priority_``, ``allocation_``, ``region_tables_``.

    ``weighted_gmm`` (fit p*g on cells instead of sampled p) is off for the
    paper's method; the ``best`` planner may switch it on.
    """

    def __init__(self, horizon: int = 4, max_components: int = 8, samples: int = 10000,
                 weights: tuple[float, float] = (0.7, 0.3), dilation: tuple[float, float] = (1.0, 1.0),
                 weighted_gmm: bool = False, done_fraction: float | None = None,
                 cover_time_factor: float = COVER_TIME_FACTOR, threshold: float | None = DONE_THRESHOLD,
                 order: str = "priority", allocation_rank: int = 0, region_gain_only: bool = False,
                 allocation_objective: str = "EA", outside_weight: float | None = None,
                 stay_in_region: bool = False, gain_floor: float = 0.0, guide_frac: float = 0.5,
                 done_mass: bool = False, busy: str | None = None, after: str | None = None,
                 guide_tau: float = 0.0, entry: str | None = None, entry_reach: int = 1,
                 cover: str | None = None, leave_after: int = 0, mvt: float = 0.0, mvt_window: int = 4,
                 mvt_any: bool = False, after_free: bool = False, share_model: bool = False):
        self.horizon = int(horizon)
        self.max_components = int(max_components)
        self.samples = int(samples)
        self.weights = tuple(weights)
        self.dilation = tuple(dilation)
        self.weighted_gmm = bool(weighted_gmm)
        self.done_fraction = done_fraction
        self.cover_time_factor = float(cover_time_factor)
        self.threshold = threshold
        self.order = order
        self.allocation_rank = int(allocation_rank)
        self.region_gain_only = bool(region_gain_only)
        self.allocation_objective = allocation_objective
        self.stay_in_region = bool(stay_in_region)
        self.gain_floor = float(gain_floor)
        self.guide_frac = float(guide_frac)
        self.done_mass = done_mass
        self.busy = busy
        self.after = after
        self.guide_tau = float(guide_tau)
        self.entry = entry
        self.entry_reach = int(entry_reach)
        self.cover = cover
        self.leave_after = int(leave_after)
        self.mvt = float(mvt)
        self.mvt_window = int(mvt_window)
        self.mvt_any = bool(mvt_any)
        self.after_free = bool(after_free)
        self.share_model = bool(share_model)
        # weight of increments outside the current subregion in its RHC (1: all looks, 0: region only)
        self.outside_weight = (0.0 if region_gain_only else 1.0) if outside_weight is None else float(outside_weight)

    @classmethod
    def from_config(cls, config, **kw) -> "GMMRHCPlanner":
        """Parameters of a scenario's ``[planner]`` table."""
        params = dict(horizon=config.horizon, max_components=config.max_components, samples=config.samples,
                      weights=config.weights, dilation=config.dilation)
        params.update(kw)                   # variants may override the scenario's values
        return cls(**params)

    def _nearest_chain(self, grid: Grid, vehicle, route: list[int]) -> list[int]:
        """Visiting order by nearest next subregion (lattice transfer time) from the start."""
        left, out = list(route), []
        cells = [grid.flat(vehicle.start)]
        while left:
            d = [min(int(self.region_tables_[k].dist_[:, c].min()) for c in cells[-1:]) for k in left]
            k = left.pop(int(np.argmin(d)))
            out.append(k)
            cells.append(int(np.flatnonzero(self.priority_.cells[k])[0]))
        return out

    # ------------------------------------------------------------------ stages
    def prepare(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, decomposition=None) -> Fleet:
        """Sect. 3.2-3.3: decomposition (or a given fitted one), priorities, tables, allocation
        (the ``allocation_rank``-th best by EA, 0 = the paper's); returns the Fleet."""
        dec = decomposition if decomposition is not None else GMMDecomposition(
            self.max_components, self.samples, dilation=self.dilation, weighted=self.weighted_gmm).fit(grid, rng)
        pri = prioritise(grid, dec.subregions_)
        tables = [ReachTable(grid, m) for m in pri.cells]
        fleet = Fleet(grid, vehicles, steps, rng=rng)
        mats = transfer_matrices(grid, vehicles, tables, pri.cells, fleet.end_tables)
        if self.allocation_objective == "detect-time":       # not the paper (a best variant)
            allocator = Allocator(self.weights, detect_weights=pri.R, horizon=steps).fit(*mats, pri.L)
        else:
            allocator = Allocator(self.weights).fit(*mats, pri.L)
        alloc = allocator.ranked_[min(self.allocation_rank, len(allocator.ranked_) - 1)]
        self.decomposition_, self.priority_, self.allocation_, self.region_tables_ = dec, pri, alloc, tables
        return fleet

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None,
             decomposition=None) -> PlannerOutput:
        """Sect. 3.4, Table 1: the concurrent RHC over the allocated subregions."""
        fleet = self.prepare(grid, vehicles, steps, rng, decomposition)
        pri, alloc = self.priority_, self.allocation_
        weights = [np.append(m.astype(float), 0.0) for m in pri.cells]
        ow = self.outside_weight
        rhc_weights = [None if ow == 1.0 else np.where(w > 0, 1.0, ow) for w in weights]
        value0 = fleet.value.copy()
        init = [float(value0[:-1][m].sum()) for m in pri.cells]
        region_idx = [np.flatnonzero(m) for m in pri.cells]
        frac = (1.0 - grid.detection_probability) if self.done_fraction is None else self.done_fraction
        queue = [list(r) for r in alloc.routes]
        if self.order == "nearest":
            queue = [self._nearest_chain(grid, v, r) for v, r in zip(vehicles, queue)]
        low = [0] * len(vehicles)
        hist = [[] for _ in vehicles]
        entered = [None] * len(vehicles)         # step at which the current subregion was entered
        guides: dict = {}

        tau = 0.0
        if self.threshold is not None:
            from ..looks import _top_increments_single, _greedy_looks
            k_looks = steps * len(vehicles)
            vals = (_top_increments_single(grid, k_looks) if grid.single_cell_looks else _greedy_looks(grid, k_looks))[1]
            tau = float(self.threshold) * (float(vals[-1]) if len(vals) else 0.0)
        floor = GAIN_EPS
        if self.gain_floor > 0:
            from ..looks import _top_increments_single, _greedy_looks
            k_looks = steps * len(vehicles)
            vals = (_top_increments_single(grid, k_looks) if grid.single_cell_looks else _greedy_looks(grid, k_looks))[1]
            floor = max(GAIN_EPS, self.gain_floor * (float(vals[-1]) if len(vals) else 0.0))

        def remaining_value(k: int) -> float:
            if self.done_mass == "excess":
                v = fleet.value[region_idx[k]] - tau
                e = float(v[v > 0].sum())
                return e if e >= tau else 0.0
            if self.done_mass:
                v = fleet.value[region_idx[k]]
                return float(v[v >= tau].sum())
            top, total = K.region_value(fleet.value, region_idx[k])     # max and numpy's sum of value[idx]
            if tau > 0 and top < tau:
                return 0.0
            return float(total)

        if self.done_mass:
            init = [remaining_value(k) for k in range(len(pri.cells))]

        guide_idx: dict = {}                     # guide table id -> its target cells (flat indices)
        cover_L = list(pri.L)
        if self.cover == "tau" and tau > 0:
            F = max(1.0, float((grid.footprints[grid.free.ravel()] < grid.n).sum(1).mean()))
            cover_L = [max(1.0, float(np.count_nonzero(value0[region_idx[k]] >= tau)) / F) for k in range(len(region_idx))]

        def guide_max(gd, w) -> float:
            """max of the (weighted) remaining value on the guide's targets (kernels.masked_max)."""
            idx = guide_idx.get(id(gd))
            if idx is None or idx[0] is not gd:
                idx = guide_idx[id(gd)] = (gd, np.flatnonzero(gd.target))
            return K.masked_max(fleet.value, w if w is not None else _NO_WEIGHT, w is not None, idx[1])

        busy_cache: dict = {}

        def busy_weight(i, k):
            """Weight 0 on the cells of the teammates' current subregions (other than k)."""
            others = frozenset(queue[j][0] for j in range(len(queue)) if j != i and queue[j] and entered[j] is not None) - {k}
            if not others:
                return None if k is None else rhc_weights[k]
            key = (k, others)
            w = busy_cache.get(key)
            if w is None:
                w = np.ones(grid.n + 1)
                for o in others:
                    w[:-1][pri.cells[o]] = 0.0
                w[-1] = 0.0
                busy_cache[key] = w
            return w

        tau_look = 0.0
        if self.guide_tau > 0 or self.entry is not None or self.mvt > 0:
            from ..looks import _top_increments_single, _greedy_looks
            k_looks = steps * len(vehicles)
            vals = (_top_increments_single(grid, k_looks) if grid.single_cell_looks else _greedy_looks(grid, k_looks))[1]
            tau_look = float(vals[-1]) if len(vals) else 0.0
        free_flat = grid.free.ravel()

        def tau_guide(fl, i, cand, key, w):
            """Guide towards the nearest cells still worth an ideal look (value >= tau_T), rebuilt when stale."""
            gd = guides.get(key)
            if gd is not None:
                idx = guide_idx[id(gd)][1]
                if idx.size == 0 or (fl.value[idx] * (1.0 if w is None else w[idx])).min() < tau_look:
                    gd = None
            if gd is None:
                v = fl.value[:-1] if w is None else fl.value[:-1] * w[:-1]
                tgt = (v >= tau_look) & free_flat
                if not tgt.any():
                    return None
                gd = guides[key] = ReachTable(grid, tgt)
                guide_idx[id(gd)] = (gd, np.flatnonzero(gd.target))
            return guide_choice(fl, i, cand, gd)

        def entry_guide(fl, k):
            """Transfer table to the cells of subregion k still worth an ideal look (rebuilt when stale)."""
            key = ("enter", k)
            gd = guides.get(key)
            if gd is not None:
                idx = guide_idx[id(gd)][1]
                if fl.value[idx].min() < tau_look:
                    gd = None
            if gd is None:
                tgt = pri.cells[k] & (fl.value[:-1] >= tau_look)
                if not tgt.any():
                    return None
                gd = guides[key] = ReachTable(grid, tgt)
                guide_idx[id(gd)] = (gd, np.flatnonzero(gd.target))
            return gd

        def whole_map(i, cand):
            h, s = rhc_choice(fleet, i, cand, self.horizon, weight=busy_weight(i, None) if self.busy == "mask-all" else None)
            if self.guide_tau > 0:
                if s >= self.guide_tau * min(self.horizon, fleet.remaining) * tau_look:
                    return h
                hg = tau_guide(fleet, i, cand, "map", None)
                return h if hg is None else hg
            if s > floor:
                return h
            gd = guides.get("map")
            if gd is None or guide_max(gd, None) <= floor:
                gd = guides["map"] = value_guide(fleet, frac=self.guide_frac)
            return guide_choice(fleet, i, cand, gd) if gd is not None else h

        def patch_rate(fl, i, q):
            """Value per step of flying to subregion q and covering its cells worth a look (Charnov's
            marginal-value comparison: the average rate there, travel included)."""
            v = fl.value[region_idx[q]]
            worth = v[v >= tau_look]
            n_w = worth.size
            if n_w == 0:
                return 0.0
            c = int(fl.cell[i])
            h0 = int(fl.head[i])
            tab = self.region_tables_[q]
            d = float(tab.dist_[h0, c] if h0 >= 0 else tab.dist_[:, c].min())
            r = fl.remaining - d
            if r <= 0:
                return 0.0
            V = float(worth.sum())
            if self.share_model:
                mates = sum(1 for j in range(len(queue)) if j != i and queue[j] and queue[j][0] == q)
                if mates:
                    n_left = n_w - d * mates                   # cells the teammates take before I arrive
                    if n_left <= 0:
                        return 0.0
                    V *= n_left / n_w
                    n_w = n_left / (mates + 1.0)               # my share of the cells left
                    V /= mates + 1.0
            m = min(n_w, r)
            got = V * (m / n_w)
            return got / (d + m)

        def adopt(fl, i, exclude=None, free_only=False):
            """An undone subregion for a UAV whose own are done: best remaining value per step."""
            best, bk = 0.0, None
            c = int(fl.cell[i])
            h = int(fl.head[i])
            for k in range(len(pri.cells)):
                if k == exclude:
                    continue
                if free_only and any(queue[j] and queue[j][0] == k for j in range(len(queue)) if j != i):
                    continue
                rem = remaining_value(k)
                if rem <= frac * init[k] + GAIN_EPS:
                    continue
                d = self.region_tables_[k].dist_[h, c] if h >= 0 else self.region_tables_[k].dist_[:, c].min()
                v = fl.value[region_idx[k]]
                if self.after == "share":
                    others = sum(1 for j in range(len(queue)) if j != i and queue[j] and queue[j][0] == k)
                    score = patch_rate(fl, i, k) / (1.0 + others)
                elif self.after == "patch":
                    score = patch_rate(fl, i, k)
                elif self.after == "rate":
                    ncov = float(np.count_nonzero(v >= tau)) if tau > 0 else float(len(v))
                    score = rem / (float(d) + max(1.0, ncov))
                elif self.after == "near":
                    score = 1.0 / (1.0 + float(d))
                else:
                    score = rem
                if d > fl.remaining:
                    continue
                if score > best:
                    best, bk = score, k
            return bk

        def policy(fl: Fleet, i: int, cand: np.ndarray) -> int:
            while queue[i]:
                k = queue[i][0]
                spent = 0 if entered[i] is None else fl.t - entered[i]
                if remaining_value(k) <= frac * init[k] + GAIN_EPS or spent > self.cover_time_factor * cover_L[k] + self.horizon:
                    queue[i].pop(0)
                    entered[i] = None
                    hist[i] = []
                    continue
                break
            if not queue[i] and self.after is not None:
                k = adopt(fl, i, free_only=self.after_free) if self.after_free else adopt(fl, i)
                if k is not None:
                    queue[i].append(k)
                    return policy(fl, i, cand)
            if not queue[i]:
                return whole_map(i, cand)
            k = queue[i][0]
            if entered[i] is None and self.entry == "tau":
                gd = entry_guide(fl, k)
                c = int(fl.cell[i])
                d = 0 if gd is None else int(gd.dist_[:, c].min() if fl.head[i] < 0 else gd.dist_[fl.head[i], c])
                if d <= self.entry_reach:
                    entered[i] = fl.t
                else:
                    return guide_choice(fl, i, cand, gd)
            if entered[i] is None:
                if pri.cells[k][fl.cell[i]]:
                    entered[i] = fl.t
                else:
                    return guide_choice(fl, i, cand, self.region_tables_[k])
            elif self.stay_in_region and not pri.cells[k][fl.cell[i]] and \
                    int(self.region_tables_[k].dist_[:, fl.cell[i]].min()) > self.horizon:
                return guide_choice(fl, i, cand, self.region_tables_[k])   # drifted off: fly back
            if self.busy == "steer":
                for j in range(len(queue)):
                    if j != i and queue[j] and entered[j] is not None and queue[j][0] != k and pri.cells[queue[j][0]][fl.cell[i]]:
                        return guide_choice(fl, i, cand, self.region_tables_[k])
            w_rhc = busy_weight(i, k) if self.busy in ("mask", "mask-all") else rhc_weights[k]
            h, s = rhc_choice(fl, i, cand, self.horizon, weight=w_rhc)
            if self.mvt > 0:
                hist[i].append(s / max(1, min(self.horizon, fl.remaining)))
                if len(hist[i]) >= self.mvt_window:
                    here = float(np.mean(hist[i][-self.mvt_window:]))
                    nxt = [q for q in queue[i][1:] if remaining_value(q) > frac * init[q] + GAIN_EPS][:1]
                    if not nxt and self.mvt_any:
                        queue[i].pop(0)
                        a = adopt(fl, i, exclude=k, free_only=True)
                        queue[i].insert(0, k)
                        nxt = [] if a is None else [a]
                    best_next = max((patch_rate(fl, i, q) for q in nxt), default=0.0)
                    if here < self.mvt * best_next:
                        queue[i].pop(0)
                        entered[i] = None
                        hist[i] = []
                        if nxt[0] not in queue[i]:
                            queue[i].insert(0, nxt[0])
                        return policy(fl, i, cand)
            if self.guide_tau > 0:
                if s >= self.guide_tau * min(self.horizon, fl.remaining) * tau_look:
                    low[i] = 0
                    return h
                low[i] += 1
                if self.leave_after and low[i] >= self.leave_after:
                    low[i] = 0
                    queue[i].pop(0)
                    entered[i] = None
                    return policy(fl, i, cand)
                hg = tau_guide(fl, i, cand, k, weights[k])
                if hg is not None:
                    return hg
            if s > floor:
                return h
            gd = guides.get(k)
            if gd is None or guide_max(gd, weights[k]) <= floor:
                gd = guides[k] = value_guide(fl, weights[k], frac=self.guide_frac)
            if gd is None:
                queue[i].pop(0)
                entered[i] = None
                return policy(fl, i, cand)
            return guide_choice(fl, i, cand, gd)

        paths = fleet.run(policy, progress)
        info = {
            "subregions": [
                dict(self.decomposition_.subregions_[k].to_dict(grid.cell_size_m), priority=j,
                     R=round(float(pri.R[j]), 6), L=round(float(pri.L[j]), 2), EP=float(pri.EP[j]))
                for j, k in enumerate(pri.order)
            ],
            "allocation": {"routes": [list(r) for r in alloc.routes], "EA": round(alloc.EA, 3),
                           "EA_i": [round(float(x), 3) for x in alloc.EA_i], "method": alloc.method},
        }
        return PlannerOutput(paths, info)


@register("gmm-rhc", description="GMM decomposition + allocation + concurrent N-step RHC (the paper, Sect. 3)")
def gmm_rhc(grid, vehicles, steps, rng, config, progress=None):
    """GMM-RHC of Yao, Wang & Ji 2017 (Sect. 3, Table 1)."""
    return GMMRHCPlanner.from_config(config).plan(grid, vehicles, steps, rng, progress)
