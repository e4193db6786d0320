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

from dataclasses import dataclass

import numpy as np

from missionplan.planning.stages.allocate import Allocation, Allocator, Priority, prioritise, transfer_matrices
from missionplan.planning.stages.decompose import GMMDecomposition
from missionplan.world.grid import Grid, Vehicle
from missionplan.world.reach import ReachTable, Viability
from missionplan.planning.engine import kernels as K
from missionplan.planning.engine.fleet import (GAIN_EPS, Fleet, exact_end_tables, guide_choice, rhc_choice,
                                               target_max, value_guide)
from missionplan.planning.registry import PlannerOutput, register

COVER_TIME_FACTOR = 1.0
"""A UAV leaves a subregion after this many times its coverage time L_k at most."""

DONE_THRESHOLD = 1.0
"""tau_T in units of the smallest of the N_u*T increments of the ideal paths (Eq. 9): the
increment a cell must offer to be worth a look (module docstring)."""

ENTRY_MOVES = 1
"""A subregion counts as entered once one of its cells worth a look is this many moves away."""


@dataclass(frozen=True, eq=False)
class GMMSetup:
    """GMM-RHC's set-up of one problem (grid, ``vehicles``, T = ``steps``) for one fitted
    decomposition (Sect. 3.2-3.3), built once by :func:`build_setup` and shared by planners that
    differ only in their RHC policy (``best``'s restarts): the same plans, built once.

    ``priority`` (Eq. 25-28), per subregion in priority order its ``region_tables`` (transfer
    ReachTables), ``region_idx`` (flat cell indices) and ``region_weights`` ((n + 1,) 0/1 masks with
    the Fleet's sentinel); the ``allocation`` (Eq. 29-32) by the EA ``weights``; the Fleet's
    ``end_tables`` and ``viability`` (Eq. 17); ``ideal_tau`` the smallest look of the ideal plan
    (Eq. 9; tau_T at threshold 1).
    """

    vehicles: tuple[Vehicle, ...]
    steps: int
    decomposition: GMMDecomposition
    priority: Priority
    region_tables: tuple[ReachTable, ...]
    region_idx: tuple[np.ndarray, ...]
    region_weights: tuple[np.ndarray, ...]
    weights: tuple[float, float]
    allocation: Allocation
    end_tables: dict[int, ReachTable]
    viability: Viability
    ideal_tau: float


def build_setup(grid: Grid, vehicles, steps: int, decomposition: GMMDecomposition,
                weights: tuple[float, float] = (0.7, 0.3), tables_from: GMMSetup | None = None) -> GMMSetup:
    """Sect. 3.3 on a fitted ``decomposition``: priorities, subregion tables, the allocation that
    minimises EA with ``weights`` (the paper's), the Fleet's end and viability tables (taken from
    ``tables_from``, a set-up of the same problem, when given) and tau_T's unit."""
    vehicles, steps = tuple(vehicles), int(steps)
    pri = prioritise(grid, decomposition.subregions_)
    tables = tuple(ReachTable(grid, m) for m in pri.cells)
    if tables_from is not None:
        if (tables_from.vehicles, tables_from.steps) != (vehicles, steps):
            raise ValueError("tables_from is the set-up of another problem")
        ends, via = tables_from.end_tables, tables_from.viability
    else:
        ends, via = exact_end_tables(grid, vehicles, steps), Viability(grid, steps)
    mats = transfer_matrices(grid, vehicles, tables, pri.cells, ends)
    allocation = Allocator(weights).fit(*mats, pri.L).allocation_
    return GMMSetup(vehicles, steps, decomposition, pri, tables,
                    tuple(np.flatnonzero(m) for m in pri.cells), tuple(np.append(m.astype(float), 0.0) for m in pri.cells),
                    tuple(weights), allocation, ends, via, ideal_tau(grid, steps * len(vehicles)))


class GMMRHCPlanner:
    """The GMM-RHC planner (Sect. 3). Parameters from ``PlannerConfig``; after :meth:`plan`:
    ``setup_`` (:class:`GMMSetup`: decomposition, priorities, allocation, tables).

    ``weighted_gmm`` (fit p*g on cells instead of sampled p) is off for the paper's method; the
    ``best`` planner may switch it on. ``threshold``: tau_T in units of the ideal plan's smallest
    look (None: tau = 0, every cell worth a look). ``region_gain_only``: the RHC inside a
    subregion counts only the increments there (module docstring; a ``best`` restart).
    """

    def __init__(self, horizon: int = 4, max_components: int = 8, samples: int = 10000,
                 weights: tuple[float, float] = (0.7, 0.3), dilation: tuple[float, float] = (1.0, 1.0),
                 weighted_gmm: bool = False, threshold: float | None = DONE_THRESHOLD,
                 region_gain_only: bool = False):
        self.horizon = int(horizon)
        self.max_components = int(max_components)
        self.samples = int(samples)
        self.weights = tuple(weights)
        self.dilation = tuple(dilation)
        self.weighted_gmm = bool(weighted_gmm)
        self.threshold = threshold
        self.region_gain_only = bool(region_gain_only)

    @classmethod
    def from_config(cls, config, **kw) -> "GMMRHCPlanner":
        """Parameters of a scenario's ``[planner]`` table."""
        params = dict(horizon=config.horizon, max_components=config.max_components, samples=config.samples,
                      weights=config.weights, dilation=config.dilation)
        params.update(kw)                   # variants may override the scenario's values
        return cls(**params)

    def prepare(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator,
                tables_from: GMMSetup | None = None) -> GMMSetup:
        """Sect. 3.2-3.3: the decomposition fitted with ``rng``, then :func:`build_setup`."""
        dec = GMMDecomposition(self.max_components, self.samples, dilation=self.dilation,
                               weighted=self.weighted_gmm).fit(grid, rng)
        return build_setup(grid, vehicles, steps, dec, self.weights, tables_from)

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None,
             setup: GMMSetup | None = None) -> PlannerOutput:
        """Sect. 3.4, Table 1: the concurrent RHC over the allocated subregions (engine rules: module
        docstring), on ``setup`` when given (a set-up of this problem with this planner's GMM and
        allocation settings), else on one prepared with ``rng``."""
        if setup is None:
            setup = self.prepare(grid, vehicles, steps, rng)
        else:
            self._check_setup(setup, vehicles, steps)
        fleet = Fleet(grid, vehicles, steps, end_tables=setup.end_tables, viability=setup.viability, rng=rng)
        tau = 0.0 if self.threshold is None else float(self.threshold) * setup.ideal_tau
        policy = SubregionRHC(setup, fleet, tau, self.horizon, self.region_gain_only)
        paths = fleet.run(policy, progress)
        self.setup_ = setup
        return PlannerOutput(paths, plan_info(grid, setup))

    def _check_setup(self, setup: GMMSetup, vehicles, steps: int) -> None:
        dec = setup.decomposition
        mine = (self.max_components, self.samples, self.dilation, self.weighted_gmm, self.weights)
        if (dec.max_components, dec.samples, dec.dilation, dec.weighted, setup.weights) != mine:
            raise ValueError("the set-up was built with other GMM or allocation settings than this planner's")
        if (setup.vehicles, setup.steps) != (tuple(vehicles), int(steps)):
            raise ValueError("the set-up is that of another problem (vehicles or steps)")


def plan_info(grid: Grid, setup: GMMSetup) -> dict:
    """``Plan.extra`` of a GMM-RHC plan: the subregions in priority order (Eq. 25-28) and the
    allocation (Eq. 29-32)."""
    pri, alloc = setup.priority, setup.allocation
    return {
        "subregions": [
            dict(setup.decomposition.subregions_[k].to_dict(grid.cell_size_m), priority=j,
                 R=round(float(pri.R[j]), 6), L=round(float(pri.L[j]), 2), EP=float(pri.EP[j]))
            for j, k in enumerate(pri.order)
        ],
        "allocation": {"routes": [list(r) for r in alloc.routes], "EA": round(alloc.EA, 3),
                       "EA_i": [round(float(x), 3) for x in alloc.EA_i], "method": alloc.method},
    }


class SubregionRHC:
    """The policy of one GMM-RHC plan (Sect. 3.4, Table 1; engine rules: module docstring), a
    ``policy(fleet, i, cand)`` for :meth:`Fleet.run`.

    Every UAV works through its queue of subregions (the allocation's route, in priority order):
    it flies the entry transfer to a subregion's cells worth a look, then the N-step RHC (Eq.
    33-34) until the subregion is done or its coverage time is up; with an empty queue it adopts
    the undone subregion where it adds most per step, or runs the RHC on the whole map.

    State of the run: ``queue[i]`` UAV i's subregions left, ``entered[i]`` the step it entered
    the current one (None before), ``idle_until[i]`` when an idle UAV looks for one to adopt
    again, ``finished`` the subregions found done, the guide tables built so far.
    """

    def __init__(self, setup: GMMSetup, fleet: Fleet, tau: float, horizon: int, region_gain_only: bool = False):
        self.setup = setup
        self.tau = float(tau)
        self.horizon = int(horizon)
        self.region_gain_only = bool(region_gain_only)
        self.queue = [list(r) for r in setup.allocation.routes]
        self.entered: list[int | None] = [None] * len(setup.vehicles)
        self.idle_until = [0] * len(setup.vehicles)
        self.finished: set[int] = set()             # done subregions stay done (the increments only shrink)
        once = fleet.value * fleet.q                # done: the excess left after one more look at every cell
        self.limit = [subregion_excess(once, idx, self.tau) for idx in setup.region_idx]
        self.entry_tables: dict[int, ReachTable | None] = {}
        self.region_guides: dict[int, ReachTable | None] = {}
        self.map_guide: ReachTable | None = None

    def __call__(self, fl: Fleet, i: int, cand: np.ndarray) -> int:
        k = self._current(fl, i)
        if k is None:
            return self._whole_map(fl, i, cand)
        if self.entered[i] is None:
            gd = self._entry_table(fl, k)
            if gd is not None and gd.moves(int(fl.head[i]), int(fl.cell[i])) > ENTRY_MOVES:
                return guide_choice(fl, i, cand, gd)
            self.entered[i] = fl.t
        return self._cover(fl, i, cand, k)

    def done(self, k: int, value: np.ndarray) -> bool:
        """Whether subregion k is done: its excess over tau_T is down to its limit (module docstring)."""
        if k in self.finished:
            return True
        if subregion_excess(value, self.setup.region_idx[k], self.tau) <= self.limit[k] + GAIN_EPS:
            self.finished.add(k)
            return True
        return False

    def _current(self, fl: Fleet, i: int) -> int | None:
        """UAV i's subregion now: done or timed-out ones are dropped; an idle UAV adopts one (at most
        once per horizon); None: none, fly the whole-map RHC."""
        queue = self.queue[i]
        while queue:
            k = queue[0]
            spent = 0 if self.entered[i] is None else fl.t - self.entered[i]
            if not (self.done(k, fl.value) or spent > COVER_TIME_FACTOR * self.setup.priority.L[k] + self.horizon):
                return k
            queue.pop(0)
            self.entered[i] = None
        if fl.t < self.idle_until[i]:
            return None
        k = self._adopt(fl, i)
        if k is None:
            self.idle_until[i] = fl.t + self.horizon        # look again after one horizon
            return None
        queue.append(k)
        return k

    def _entry_table(self, fl: Fleet, k: int) -> ReachTable | None:
        """Transfer table to subregion k's cells worth a look, built on first use (kept: a UAV
        arriving where a teammate has been meanwhile starts its RHC there all the same)."""
        if k not in self.entry_tables:
            self.entry_tables[k] = _entry_table(fl.grid, self.setup.priority.cells[k], fl.value, self.tau)
        return self.entry_tables[k]

    def _cover(self, fl: Fleet, i: int, cand: np.ndarray, k: int) -> int:
        """The RHC inside subregion k (Eq. 33-34); towards its richest cells when the horizon sees
        nothing there; the next subregion when nothing is left in it."""
        weight = self.setup.region_weights[k]
        h, s = rhc_choice(fl, i, cand, self.horizon, weight=weight if self.region_gain_only else None)
        if s > GAIN_EPS:
            return h
        gd = self.region_guides.get(k)
        if gd is None or target_max(fl, gd, weight) <= GAIN_EPS:
            gd = self.region_guides[k] = value_guide(fl, weight)
        if gd is None:
            self.queue[i].pop(0)
            self.entered[i] = None
            return self(fl, i, cand)
        return guide_choice(fl, i, cand, gd)

    def _whole_map(self, fl: Fleet, i: int, cand: np.ndarray) -> int:
        """The RHC on the whole map; towards the richest remaining cells when the horizon sees nothing."""
        h, s = rhc_choice(fl, i, cand, self.horizon)
        if s > GAIN_EPS:
            return h
        gd = self.map_guide
        if gd is None or target_max(fl, gd) <= GAIN_EPS:
            gd = self.map_guide = value_guide(fl)
        return guide_choice(fl, i, cand, gd) if gd is not None else h

    def _moves_to(self, fl: Fleet, j: int, k: int) -> int:
        """Least moves of UAV j to subregion k (0 once it has entered it)."""
        if self.queue[j] and self.queue[j][0] == k and self.entered[j] is not None:
            return 0
        return self.setup.region_tables[k].moves(int(fl.head[j]), int(fl.cell[j]))

    def _adopt(self, fl: Fleet, i: int) -> int | None:
        """The undone subregion where UAV i adds most per step (:func:`patch_rate`), or None."""
        working: dict[int, list[int]] = {}          # subregion -> teammates working on it
        for j, q in enumerate(self.queue):
            if j != i and q:
                working.setdefault(q[0], []).append(j)
        best, best_k = 0.0, None
        for k, idx in enumerate(self.setup.region_idx):
            if self.done(k, fl.value):
                continue
            d = self._moves_to(fl, i, k)
            if d >= fl.remaining:
                continue
            n_worth, _ = K.region_worth(fl.value, idx, self.tau)
            cap = sum(max(0, fl.remaining - self._moves_to(fl, j, k)) for j in working.get(k, ()))
            if n_worth <= cap:
                continue
            v = fl.value[idx]
            r = patch_rate(v[v >= self.tau], d, fl.remaining, cap)
            if r > best:
                best, best_k = r, k
        return best_k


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
