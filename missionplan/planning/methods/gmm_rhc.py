"""GMM-RHC, the paper's planner (Yao, Wang & Ji 2017, Sect. 3, Table 1, Eq. 18-34).

1. Decompose p(m) into Gaussian subregions (:mod:`missionplan.planning.stages.decompose`, Sect. 3.2).
2. Prioritise them and allocate them to the UAVs (:mod:`missionplan.planning.stages.allocate`, Sect. 3.3).
3. Concurrent RHC (Sect. 3.4, Table 1): every UAV works through its
   subregions in priority order. Outside its current subregion it flies the
   shortest lattice transfer towards it (the paper uses IFDS; we follow the
   exact shortest-time table over (cell, heading) avoiding X^R, ties broken
   by the gain on the way). Inside, it grows a coverage segment one step at
   a time with the N-step RHC of Eq. 33-34, scoring the increments of all
   the predicted looks as Eq. 33 reads (``region_gain_only=True`` counts only
   those inside the subregion; measured worse: mean efficiency 86.8 vs
   88.9 % on 6 random maps, 90.6 vs 93.9 % on 4 paper-2-like maps). All
   transfers are re-planned after each step (table lookups), Eq. 14 holds
   between the UAVs, and arrival at the end cell at exactly t = T is
   guaranteed by the engine (:class:`missionplan.planning.engine.fleet.Fleet`).

The engine rules the paper leaves open are ours. They all measure a cell
against tau_T, the smallest increment the ideal paths of this T use (Eq. 9,
the N_u*T-th largest look; times ``threshold``): a look costs one step, and
tau_T is what the ideal plan still gets for its last step, so a cell is
*worth a look* when its increment is at least tau_T, and only the excess
over tau_T is profit. Short missions thus skim the best cells, long ones
cover more.

- **Entry** (:func:`_entry_table`): the transfer to a subregion heads for its
  cells worth a look, and the subregion counts as entered once one of them
  is a move away; not for the nearest cell of its 3-sigma ellipse, whose rim
  is mostly poor (entered there, the RHC drifted to richer neighbours and
  the subregion's own heart was never flown: gen-9 T = 100, gen-19 T = 300).
- **Done** (:func:`subregion_excess`): a subregion is done when the excess
  over tau_T its cells still offer, sum (dP - tau_T)^+, is less than one
  look's worth (tau_T), or to what would be left after one more look at
  every cell (value times (1 - g), Eq. 7: every cell looked at once; for
  g_s = 0.95 about nothing), or after ``COVER_TIME_FACTOR`` * L_k steps. The excess rather than the whole sum
  of dP: the 3-sigma ellipses hold many cells below tau_T whose sum kept
  subregions "undone" long after their worthwhile cells were flown, and a
  single leftover cell above tau_T kept the earlier max-based rule from
  ever firing (UAVs spent whole missions in exhausted subregions).
- **After** (:func:`patch_rate`): a UAV whose own subregions are all done
  adopts the undone subregion where it adds most per step, travel
  included (the average patch rate of Charnov's marginal value theorem):
  only the cells worth a look that the teammates already working there
  could not look at in the moves they have left count, the richest going
  to them. Without that a UAV with a poor route (common at T = 100, when
  most subregions hold nothing worth a look) ran the whole-map RHC in
  poor cells near its start; counting teammates' capacity keeps it off a
  rich, tight cluster a teammate will clear alone (paper-2-like maps).
  When nothing is worth adopting it falls back to the RHC on the whole map
  (towards the richest remaining cells when the horizon sees nothing) and
  looks again after one horizon.

Measured with this planner alone (mean efficiency over 20 random maps,
seeds 1..20, at T = 100 / 300 / 500 / 700, then the mean; seeds 21..40 were
held out while choosing; 10 ``like="paper-2"`` maps, mean over the T):

- earlier rules (ellipse rim, done on max dP < tau_T or the whole sum,
  whole-map RHC after): 82.7 / 87.6 / 92.3 / 96.5, mean 89.75; held out
  89.19; paper-2-like 93.90;
- entry and done rules only: 83.2 / 89.7 / 92.3 / 96.5, mean 90.41; held
  out 89.94; paper-2-like 93.76;
- all three: 86.4 / 89.3 / 92.6 / 96.6, mean 91.22; held out 90.49;
  paper-2-like 94.12 (paper-scenario-2: 86.2 / 91.9 / 94.2 / 98.0).
  "Done" at (1 - g_s) of the initial excess instead of the excess after
  one more look gave 91.25 / 90.68 / 93.94 at g_s = 0.95, but at g_s = 0.5
  and 0.2 (10 random maps, T = 100 / 300) 83.2 / 91.1 and 85.0 / 91.7
  against 85.9 / 93.8 and 86.2 / 93.3 (earlier rules 81.5 / 90.4 and
  82.3 / 89.1): with g_s = 0.5 it let half the excess count as done.

Tried and dropped (same runs): keeping a UAV inside its subregion (fly
back when off by more than N: 87.1; zero weight on teammates' current
subregions: 87.9), leaving a subregion once the excess is down to
10-50 % (89.6-91.2), a T-aware coverage time-out (cells worth a look
instead of L_k: no gain), a guide once the horizon collects under half an
ideal look per step (+0.3, held out +0.15), leaving by the marginal value
theorem against the next subregion (+0.4, held out +0.0, 1.5x the time),
adoption by remaining value alone or by rate shared evenly with the
teammates (random maps as good, paper-2-like T = 100 84.4 -> 81.7).

Departures from the paper: exhaustive allocation instead of an auction
(exact, see :mod:`missionplan.planning.stages.allocate`); lattice shortest paths instead of
IFDS; the engine rules above (the paper gives none we could apply on a
lattice).
"""

from __future__ import annotations

import numpy as np

from missionplan.planning.stages.allocate import Allocator, prioritise, transfer_matrices
from missionplan.planning.stages.decompose import GMMDecomposition
from missionplan.world.grid import Grid
from missionplan.world.reach import ReachTable
from missionplan.planning.engine import kernels as K
from missionplan.planning.engine.fleet import GAIN_EPS, Fleet, guide_choice, rhc_choice, target_max, value_guide
from missionplan.planning.registry import PlannerOutput, register

COVER_TIME_FACTOR = 1.0
"""A UAV leaves a subregion after this many times its coverage time L_k at most."""

DONE_THRESHOLD = 1.0
"""tau_T in units of the smallest of the N_u*T increments of the ideal paths (Eq. 9): the
increment a cell must offer to be worth a look (module docstring)."""

ENTRY_MOVES = 1
"""A subregion counts as entered once one of its cells worth a look is this many moves away."""


class GMMRHCPlanner:
    """The GMM-RHC planner (Sect. 3). Parameters from ``PlannerConfig``; after :meth:`plan`:
    ``decomposition_``, ``priority_``, ``allocation_``, ``region_tables_``.

    ``shared``: a dict in which :meth:`prepare` keeps its set-up (priorities, subregion tables,
    transfer matrices, allocations, the Fleet's end and viability tables), keyed by the
    decomposition, for planners that differ only in their RHC policy (``best``'s variants): the
    same plans, built once. ``weighted_gmm`` (fit p*g on cells instead of sampled p) is off for the
    paper's method; the ``best`` planner may switch it on. ``threshold``: tau_T in units of
    the ideal plan's smallest look (None: tau = 0, every cell worth a look); ``done_fraction``:
    a subregion is done when its excess over tau_T drops to this fraction of the initial one
    (None: to the excess left after one more look at every cell; module docstring).
    """

    def __init__(self, horizon: int = 4, max_components: int = 8, samples: int = 10000,
                 weights: tuple[float, float] = (0.7, 0.3), dilation: tuple[float, float] = (1.0, 1.0),
                 weighted_gmm: bool = False, done_fraction: float | None = None,
                 cover_time_factor: float = COVER_TIME_FACTOR, threshold: float | None = DONE_THRESHOLD,
                 order: str = "priority", allocation_rank: int = 0, region_gain_only: bool = False,
                 allocation_objective: str = "EA", outside_weight: float | None = None,
                 stay_in_region: bool = False, shared: dict | None = None):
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
        # weight of increments outside the current subregion in its RHC (1: all looks, 0: region only)
        self.outside_weight = (0.0 if region_gain_only else 1.0) if outside_weight is None else float(outside_weight)
        self.shared = shared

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
        sh = self.shared if self.shared is not None else {}
        dec = decomposition if decomposition is not None else GMMDecomposition(
            self.max_components, self.samples, dilation=self.dilation, weighted=self.weighted_gmm).fit(grid, rng)
        key = id(dec)
        if self.shared is not None:
            sh.setdefault("keep", []).append(dec)          # ids stay unique while the cache lives
        if ("pri", key) not in sh:
            pri = prioritise(grid, dec.subregions_)
            sh["pri", key] = (pri, [ReachTable(grid, m) for m in pri.cells])
        pri, tables = sh["pri", key]
        ends, via = sh.get("fleet", (None, None))
        fleet = Fleet(grid, vehicles, steps, end_tables=ends, viability=via, rng=rng)
        sh.setdefault("fleet", (dict(fleet.end_tables), fleet.viability))
        if ("mats", key) not in sh:
            sh["mats", key] = transfer_matrices(grid, vehicles, tables, pri.cells, fleet.end_tables)
        mats = sh["mats", key]
        akey = ("alloc", key, self.allocation_objective, tuple(self.weights))
        if akey not in sh:
            if self.allocation_objective == "detect-time":       # not the paper (a best variant)
                sh[akey] = Allocator(self.weights, detect_weights=pri.R, horizon=steps).fit(*mats, pri.L)
            else:
                sh[akey] = Allocator(self.weights).fit(*mats, pri.L)
        allocator = sh[akey]
        alloc = allocator.ranked_[min(self.allocation_rank, len(allocator.ranked_) - 1)]
        self.decomposition_, self.priority_, self.allocation_, self.region_tables_ = dec, pri, alloc, tables
        return fleet

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None,
             decomposition=None) -> PlannerOutput:
        """Sect. 3.4, Table 1: the concurrent RHC over the allocated subregions (engine rules: module
        docstring)."""
        fleet = self.prepare(grid, vehicles, steps, rng, decomposition)
        pri, alloc = self.priority_, self.allocation_
        weights = [np.append(m.astype(float), 0.0) for m in pri.cells]
        ow = self.outside_weight
        rhc_weights = [None if ow == 1.0 else np.where(w > 0, 1.0, ow) for w in weights]
        region_idx = [np.flatnonzero(m) for m in pri.cells]
        queue = [list(r) for r in alloc.routes]
        if self.order == "nearest":
            queue = [self._nearest_chain(grid, v, r) for v, r in zip(vehicles, queue)]
        entered = [None] * len(vehicles)         # step at which the current subregion was entered
        idle_until = [0] * len(vehicles)         # an idle UAV looks for a subregion to adopt again from then
        guides: dict = {}
        tau = 0.0 if self.threshold is None else float(self.threshold) * ideal_tau(grid, steps * len(vehicles))
        if self.done_fraction is None:           # the excess left after one more look at every cell
            once = fleet.value * fleet.q
            limit = [subregion_excess(once, idx, tau) for idx in region_idx]
        else:
            limit = [self.done_fraction * subregion_excess(fleet.value, idx, tau) for idx in region_idx]

        finished: set = set()                    # done subregions stay done (the increments only shrink)

        def done(k: int) -> bool:
            if k in finished:
                return True
            if subregion_excess(fleet.value, region_idx[k], tau) <= limit[k] + GAIN_EPS:
                finished.add(k)
                return True
            return False

        def entry_table(k: int):
            """Transfer table to subregion k's cells worth a look, built on first use (kept: a UAV
            arriving where a teammate has been meanwhile starts its RHC there all the same)."""
            if ("entry", k) not in guides:
                guides["entry", k] = _entry_table(grid, pri.cells[k], fleet.value, tau)
            return guides["entry", k]

        def whole_map(i, cand):
            h, s = rhc_choice(fleet, i, cand, self.horizon)
            if s > GAIN_EPS:
                return h
            gd = guides.get("map")
            if gd is None or target_max(fleet, gd) <= GAIN_EPS:
                gd = guides["map"] = value_guide(fleet)
            return guide_choice(fleet, i, cand, gd) if gd is not None else h

        def moves_to(fl: Fleet, j: int, k: int) -> int:
            """Least moves of UAV j to subregion k (0 once it has entered it)."""
            if queue[j] and queue[j][0] == k and entered[j] is not None:
                return 0
            return self.region_tables_[k].moves(int(fl.head[j]), int(fl.cell[j]))

        def adopt(fl: Fleet, i: int):
            """The undone subregion where UAV i adds most per step (patch_rate), or None."""
            working: dict = {}                     # subregion -> teammates working on it
            for j, q in enumerate(queue):
                if j != i and q:
                    working.setdefault(q[0], []).append(j)
            best, bk = 0.0, None
            for k in range(len(region_idx)):
                if done(k):
                    continue
                d = moves_to(fl, i, k)
                if d >= fl.remaining:
                    continue
                n_w, _ = K.region_worth(fl.value, region_idx[k], tau)
                cap = sum(max(0, fl.remaining - moves_to(fl, j, k)) for j in working.get(k, ()))
                if n_w <= cap:
                    continue
                v = fl.value[region_idx[k]]
                r = patch_rate(v[v >= tau], d, fl.remaining, cap)
                if r > best:
                    best, bk = r, k
            return bk

        def policy(fl: Fleet, i: int, cand: np.ndarray) -> int:
            while queue[i]:
                k = queue[i][0]
                spent = 0 if entered[i] is None else fl.t - entered[i]
                if done(k) or spent > self.cover_time_factor * pri.L[k] + self.horizon:
                    queue[i].pop(0)
                    entered[i] = None
                    continue
                break
            if not queue[i]:
                k = adopt(fl, i) if fl.t >= idle_until[i] else None
                if k is None:
                    if fl.t >= idle_until[i]:
                        idle_until[i] = fl.t + self.horizon    # look again after one horizon
                    return whole_map(i, cand)
                queue[i].append(k)
            k = queue[i][0]
            if entered[i] is None:
                gd = entry_table(k)
                if gd is None or gd.moves(int(fl.head[i]), int(fl.cell[i])) <= ENTRY_MOVES:
                    entered[i] = fl.t
                else:
                    return guide_choice(fl, i, cand, gd)
            elif self.stay_in_region and not pri.cells[k][fl.cell[i]] and \
                    int(self.region_tables_[k].dist_[:, fl.cell[i]].min()) > self.horizon:
                return guide_choice(fl, i, cand, self.region_tables_[k])   # drifted off: fly back
            h, s = rhc_choice(fl, i, cand, self.horizon, weight=rhc_weights[k])
            if s > GAIN_EPS:
                return h
            gd = guides.get(k)
            if gd is None or target_max(fleet, gd, weights[k]) <= GAIN_EPS:
                gd = guides[k] = value_guide(fl, weights[k])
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


def ideal_tau(grid: Grid, looks: int) -> float:
    """tau_T: the smallest of the ``looks`` = N_u*T increments the ideal paths use (Eq. 9-10)."""
    from missionplan.objective.payoff_model import _greedy_looks, _top_increments_single

    vals = (_top_increments_single(grid, looks) if grid.single_cell_looks else _greedy_looks(grid, looks))[1]
    return float(vals[-1]) if len(vals) else 0.0


def subregion_excess(value: np.ndarray, idx: np.ndarray, tau: float) -> float:
    """The "done" measure of a subregion (module docstring): sum over its cells ``idx`` of the
    increments' excess over tau_T, (dP - tau)^+ (Eq. 7); 0 when less than one look's worth (tau)
    is left. With tau = 0 it is the subregion's remaining sum of dP."""
    if tau <= 0:
        return float(K.region_value(value, idx)[1])
    s = float(K.region_excess(value, idx, float(tau)))     # numpy's sum of (value[idx] - tau)^+
    return s if s >= tau else 0.0


def patch_rate(worth: np.ndarray, d: int, remaining: int, capacity: int = 0) -> float:
    """Value per step a UAV adds by adopting a subregion (Charnov's average patch rate, travel
    included, counting only what the teammates there could not collect in time).

    ``worth``: the increments dP (Eq. 7) of the subregion's cells worth a look (dP >= tau_T),
    one step each; the UAV needs ``d`` moves to get there and has ``remaining`` moves. The
    teammates already working there can still look at ``capacity`` cells (their moves left
    after their own transfers); they take the richest first (the RHC does), so the UAV adds
    the best of the rest, as many as its moves after the transfer allow. Returns that value /
    (d + its looks there), 0 when nothing would be left for it.
    """
    r = remaining - d
    left = worth.size - max(0, int(capacity))
    if left <= 0 or r <= 0:
        return 0.0
    m = min(left, r)
    rest = np.sort(worth)[:left] if capacity > 0 else worth
    got = float(rest.sum()) if m == left else float(np.sort(rest)[left - m:].sum())
    return got / (d + m)


def _entry_table(grid: Grid, region: np.ndarray, value: np.ndarray, tau: float) -> ReachTable | None:
    """ReachTable to the cells of ``region`` (flat mask) whose increment is worth a look
    (value >= tau_T; all its cells when tau = 0), None when there are none."""
    target = region & (value[:-1] >= tau)
    return ReachTable(grid, target) if target.any() else None


@register("gmm-rhc", description="GMM decomposition + allocation + concurrent N-step RHC (the paper, Sect. 3)")
def gmm_rhc(grid, vehicles, steps, rng, config, progress=None):
    """GMM-RHC of Yao, Wang & Ji 2017 (Sect. 3, Table 1)."""
    return GMMRHCPlanner.from_config(config).plan(grid, vehicles, steps, rng, progress)
