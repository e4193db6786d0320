"""``best``: missionplan's default planner, GMM-RHC plus measured improvements (issue 9).

Pipeline (each step kept because it paid on the benchmark, see
``tools/bench_planner.py`` and the closing note of issue 9):

1. GMM-RHC (:class:`missionplan.planning.methods.gmm_rhc.GMMRHCPlanner`) with a
   T-aware "done" rule: a subregion is left once none of its cells still
   offers an increment of at least the ideal plan's smallest look increment
   tau_T (the N_u*T-th largest increment, Eq. 9), and after at most one
   coverage time L_k; short missions thus skim the best cells and long ones
   cover more.
2. Restarts: a few variants (gmm-rhc itself, RHC gains counted only inside
   the current subregion, 2 tau_T as threshold, GMM fitted to p*g on the
   cells instead of D samples of p, horizon N = 6) are planned and the one
   with the highest payoff (Eq. 8) is kept (the decomposition is fitted once
   per GMM setting). Measured on 4 random maps, T = 100/300/500: 84.9 %
   (gmm-rhc) -> 87.5 % with 4 restarts; DP alone 89.5 %; both 90.3 %;
   the N = 6 restart 90.8 %.
3. Whole-path label DP (:mod:`missionplan.planning.improve.label_dp`; issue 9's "DP over whole
   paths" and "constructive variant"), while N_u * T * cells <= LABEL_MAX_WORK:

   a. coordinate descent (:class:`missionplan.planning.improve.label_dp.LabelDescent`, two
      rounds): each vehicle's whole path in turn is replaced by the label
      DP's best path given the others (a path-dependent Viterbi that
      remembers the cells each partial path has looked at, so a repeat look
      gains (1 - g) of the first, Eq. 7), kept when the payoff grows;
   b. sequential constructs (:func:`missionplan.planning.improve.label_dp.label_construct`):
      vehicle after vehicle the label DP's best path on what the earlier ones
      left, in up to 6 vehicle orders (:data:`CONSTRUCTS`, as many as
      :data:`CONSTRUCT_BUDGET` allows: 6 at T = 100, 2 from T = 300); the best
      of these and of the descended variant is kept.

   Above FEW_VARIANTS_LOOKS looks only variant 0 is planned and (a) skipped
   (the constructs won every map there).
4. Local improvement (:class:`missionplan.planning.improve.window_dp.SegmentImprover`): windows
   of every path are replaced by the exact best lattice segment between the
   same two states (dynamic programming), accepted only when the recomputed
   payoff grows. Window sizes 16/32/48/80, one cycle (:data:`WINDOWS`) after
   the label DP, twice where it does not run (looks wider than one cell, or
   more than LABEL_MAX_WORK).

Which of these stages a problem gets follows from its size alone
(:func:`choose_pipeline`, each rule in its docstring); the plan records the
stages run in ``Plan.extra["best_pipeline"]`` (a :class:`Pipeline`) and what
each gained in ``Plan.extra["best"]``.

Speed: the variants share their set-up (:class:`missionplan.planning.methods.gmm_rhc.GMMSetup`:
decomposition, priorities, subregion tables, allocation, built once per GMM
setting; the end and viability tables once) and the DP is a numba kernel over
the cells within reach of both window ends; both leave the plans unchanged
(checked plan for plan).

Measured (``python tools/bench_planner.py --random 20 --paper2 5``):

- last session, before -> after its speed work: random maps 87.1 / 92.1 /
  95.0 / 97.9 % -> 89.0 / 93.0 / 95.2 / 98.0 % at T = 100/300/500/700 (mean
  93.0 -> 93.8 %), mean runtime 0.69 / 1.55 / 2.45 / 3.33 s -> 0.50 / 1.06 /
  1.59 / 2.13 s; paper-2-like 95.3 -> 95.5 % mean.
- this session, the label DP (step 3), same loaded 2-core machine: random
  maps 88.8 / 92.9 / 95.1 / 98.0 % (mean 93.7) -> 91.9 / 95.7 / 97.1 / 98.8 %
  (mean 95.9), min 80.7 / 89.4 / 92.4 / 95.8 -> 83.8 / 93.9 / 95.6 / 96.8 %,
  certified gap 10.0 / 7.0 / 4.9 / 2.0 -> 6.9 / 4.2 / 2.9 / 1.2 %;
  paper-2-like (5 maps) -> 90.1 / 97.4 / 99.1 / 99.6 %. Runtime per plan
  0.36 / 0.73 / 1.16 / 1.52 s (old, load ~1) -> 0.64 / 1.64 / 1.43 / 2.48 s
  (load ~3).
- the steps one by one (``python tools/bench_planner.py --stages 8``: 8 random
  maps, mean efficiency at T = 100/300/500/700, mean s per plan on a loaded
  machine): gmm-rhc 80.4 / 85.9 / 92.0 / 96.0; variants 83.1 / 89.6 / 93.6 /
  97.3; + two window-DP cycles (last session's best) 87.5 / 92.4 / 94.9 / 97.9
  (0.39 / 0.81 / 1.03 / 1.46 s); variants + label descent 90.0 / 94.6 / 96.0 /
  98.0; + constructs 90.5 / 95.2 / 96.8 / 98.6; + one window-DP cycle (best)
  90.5 / 95.2 / 96.9 / 98.7 (0.58 / 1.72 / 1.33 / 2.10 s). A construct alone
  (no GMM-RHC, forward order) 90.0 / 94.8 / 96.6 / 98.6: at long T it beats
  the descended variant.
- tried and dropped: label descent on the top 3 or all variants (+0.3 / +0.6 %
  at T = 100 for 2x / 5x the label time); pair rebuilds (two vehicles rebuilt
  in both orders around the third: +0.2 % at T = 100, +0.07 % at T = 300 for
  0.3 / 1 s); kick-and-repair iterated local search over DP windows (+1.5 % at
  T = 100 on its own, +0.05 % after the label DP, for 0.6 s); Lagrangian
  penalties on revisited cells for a plain whole-path DP (never beat the
  incumbent: the DP keeps circling); an RHC policy with a 20-30 move DP
  look-ahead and a terminal value (5-8 % below the GMM-RHC variants); damped
  retries of rejected DP windows (+0.5 % at T = 300, -0.3 % at T = 100, 2.5x
  the DP time); a second window-DP cycle after the label DP (no gain).

The plan stays under the contract (the engine and the DP enforce it; make_plan
re-checks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from missionplan.planning.improve.window_dp import SegmentImprover
from missionplan.objective.payoff_model import payoff_of_paths
from missionplan.planning.improve.label_dp import LabelDescent, label_construct
from missionplan.planning.registry import PlannerOutput, register
from missionplan.planning.methods.gmm_rhc import GMMRHCPlanner, GMMSetup

VARIANTS = ({}, {"region_gain_only": True}, {"threshold": 2.0}, {"weighted_gmm": True}, {"horizon": 6})
"""GMM-RHC variants planned before choosing the best (step 2); the first is ``gmm-rhc`` itself."""

WINDOWS = ((16, 4), (32, 4), (48, 4), (80, 4))
"""(window, passes) of the DP improvement rounds (step 4): short windows first, then longer ones.
Once the label DP has run, a second cycle gains nothing measurable (8 random maps x T =
100..700: 90.41 / 95.22 / 96.89 / 98.72 % with one cycle or two), so one cycle.

Before the label DP (last session):
Measured on 8 maps (6 random, 2 paper-2-like) x T = 100/300/500 from the same
variant plans (mean efficiency, DP CPU s per plan): ((32, 2), (48, 1)) 91.60 % / 0.13;
one cycle 92.07 % / 0.30; two cycles 92.43 % / 0.51; three 92.46 % / 0.70; more
passes per size (12) no gain; also a whole-path window (T) no gain; the DP on the
top 2 or 3 variants instead of the best only +0.1-0.2 %."""

LABEL_ROUNDS = 2
"""Rounds of whole-path label DP coordinate descent (:class:`missionplan.planning.improve.label_dp.LabelDescent`) on the
chosen variant, before the window DP (step 3a)."""

CONSTRUCTS = ("forward", "reverse", "rot1", "rot2", "revrot1", "revrot2")
"""Vehicle orders of the sequential whole-horizon label DP plans (:func:`missionplan.planning.improve.label_dp.label_construct`)
competing with the improved variant (step 3b); :func:`choose_pipeline` keeps as many as
:data:`CONSTRUCT_BUDGET` allows."""

CONSTRUCT_BUDGET = 2_250_000
"""Label DP work (N_u * T * cells summed over the constructs): 3 orders at 3 UAVs, T = 100 on 50x50,
MIN_CONSTRUCTS from T = 200 on. On the 20 random maps at T = 100: 2 / 3 / 4 / 6 orders 91.78 / 91.93 /
91.97 / 92.05 % in 0.54 / 0.64 / 0.77 / 0.92 s per plan; on 4 maps at T = 300 6 orders +0.03 % for
1.4x the time."""

MIN_CONSTRUCTS = 2

FEW_VARIANTS_LOOKS = 1200
"""Above this many looks N_u*T only the first variant (gmm-rhc itself) is planned and the label DP
descent is skipped: the constructs won on every map measured there (step 3b)."""

LABEL_MAX_WORK = 6_000_000
"""Largest N_u * T * cells for the label DP (its time grows with it; 3 UAVs x T = 700 x 50x50 is 5.25e6)."""

LARGE_WINDOWS = ((32, 1),)
"""DP rounds above LARGE_LOOKS looks."""

LARGE_LOOKS = 6000
"""Above this many looks N_u*T, plan one variant and one DP pass (runtime at scale)."""

HUGE_LOOKS = 20000
"""Above this many looks, no DP pass either: ``best`` is then GMM-RHC with the tau_T rule."""


def _construct_order(name: str, nv: int) -> list[int] | None:
    """Vehicle order of a construct: "forward", "reverse", "rotK" (start at vehicle K), "revrotK"; None
    when it repeats another for this fleet size."""
    base = list(range(nv))
    if name == "forward":
        return base
    if name == "reverse":
        return base[::-1] if nv > 1 else None
    k = int(name.removeprefix("revrot").removeprefix("rot"))
    if k >= nv or k == 0 or nv < 3:
        return None
    order = base[k:] + base[:k]
    return order[::-1] if name.startswith("revrot") else order


@dataclass(frozen=True)
class Pipeline:
    """The stages ``best`` runs on one problem (module docstring, steps 2-4), as chosen by
    :func:`choose_pipeline`: the GMM-RHC ``variants`` planned (step 2), the label DP descent
    ``label_rounds`` (3a; 0: none) and ``constructs`` (3b, vehicle orders, each distinct for this
    fleet), the window DP rounds ``windows`` (step 4), and ``rules``, the size rules that cut the
    requested stages. Stored in ``Plan.extra["best_pipeline"]``."""

    variants: tuple[dict, ...]
    label_rounds: int
    constructs: tuple[str, ...]
    windows: tuple[tuple[int, int], ...]
    rules: tuple[str, ...] = ()

    @property
    def label_dp(self) -> bool:
        """Whether the label DP stage (step 3) runs."""
        return bool(self.label_rounds or self.constructs)

    def to_dict(self) -> dict:
        """The pipeline as JSON-ready values (``Plan.extra["best_pipeline"]``)."""
        return {"variants": [dict(v) for v in self.variants], "label_rounds": self.label_rounds,
                "constructs": list(self.constructs), "windows": [list(w) for w in self.windows],
                "rules": list(self.rules)}


def choose_pipeline(n_vehicles: int, steps: int, cells: int, single_cell_looks: bool = True,
                    variants=VARIANTS, windows=WINDOWS, label_rounds: int = LABEL_ROUNDS,
                    constructs=CONSTRUCTS) -> Pipeline:
    """The stages of ``best`` for N_u = ``n_vehicles``, T = ``steps`` on a grid of ``cells`` cells: the
    requested ones (default: the full pipeline), cut by the size rules, in this order (each named
    in ``Pipeline.rules`` when it applies; N_u T looks, N_u T cells of label DP work):

    1. looks wider than one cell: no label DP (it never won there: 4 maps, R_s = 2-3 cells);
    2. work above :data:`LABEL_MAX_WORK`: no label DP (its time grows with the work);
    3. no label DP and the default windows: two window-DP cycles (the second paid without it);
    4. with the label DP (descent and constructs), looks above :data:`FEW_VARIANTS_LOOKS`: variant 0
       only and no descent (the constructs won on every map measured there);
    5. looks above :data:`LARGE_LOOKS`: variant 0 only, the window DP cut to :data:`LARGE_WINDOWS`;
    6. looks above :data:`HUGE_LOOKS`: no window DP (``best`` is GMM-RHC with the tau_T rule).

    Of the constructs, the first max(:data:`MIN_CONSTRUCTS`, :data:`CONSTRUCT_BUDGET` // work) are
    kept, less those that repeat another order for this fleet size.
    """
    variants, windows, constructs = tuple(variants), tuple(windows), tuple(constructs)
    label_rounds = int(label_rounds)
    looks, work = n_vehicles * steps, n_vehicles * steps * cells
    rules = []
    labelled = True
    if not single_cell_looks:
        label_rounds, constructs, labelled = 0, (), False
        rules.append("looks wider than a cell: no label DP")
    elif work > LABEL_MAX_WORK:
        labelled = False
        rules.append(f"N_u T cells = {work} > LABEL_MAX_WORK: no label DP")
    if not labelled:
        label_rounds, constructs = 0, ()
    if not (label_rounds or constructs) and windows == WINDOWS:
        windows = WINDOWS * 2
        rules.append("no label DP: two window-DP cycles")
    if looks > FEW_VARIANTS_LOOKS and label_rounds and constructs:
        variants, label_rounds = variants[:1], 0
        rules.append(f"N_u T = {looks} > FEW_VARIANTS_LOOKS: variant 0 only, no label descent")
    if looks > LARGE_LOOKS:
        variants, windows = variants[:1], (LARGE_WINDOWS if windows else ())
        rules.append(f"N_u T = {looks} > LARGE_LOOKS: variant 0 only, window DP {LARGE_WINDOWS}")
    if looks > HUGE_LOOKS:
        windows = ()
        rules.append(f"N_u T = {looks} > HUGE_LOOKS: no window DP")
    n_cons = max(MIN_CONSTRUCTS, CONSTRUCT_BUDGET // max(1, work))
    constructs = tuple(c for c in constructs[:n_cons] if _construct_order(c, n_vehicles) is not None)
    return Pipeline(variants, label_rounds, constructs, windows, tuple(rules))


class BestPlanner:
    """Restarted, threshold-aware GMM-RHC plus DP improvement (module docstring).

    Parameters: ``config`` (PlannerConfig), the stages asked for: ``variants``, ``windows``,
    ``label_rounds``, ``constructs`` (:func:`choose_pipeline` cuts them by the problem's size).
    Attributes after :meth:`plan`: ``pipeline_`` the stages run, ``scores_`` payoff of each
    variant, ``chosen_`` index of the kept variant, ``label_gain_``, ``source_`` (the variant or
    the construct kept), ``improved_gain_`` (window DP).
    """

    def __init__(self, config, variants=VARIANTS, windows=WINDOWS, label_rounds=LABEL_ROUNDS, constructs=CONSTRUCTS):
        self.config = config
        self.constructs = tuple(constructs)
        self.label_rounds = int(label_rounds)
        self.variants = tuple(variants)
        self.windows = tuple(windows)

    def plan(self, grid, vehicles, steps, rng, progress=None) -> PlannerOutput:
        """Plan every variant, keep the best, improve it (module docstring, steps 2-4)."""
        pipe = choose_pipeline(len(vehicles), steps, grid.n, grid.single_cell_looks, self.variants, self.windows,
                               self.label_rounds, self.constructs)
        self.pipeline_ = pipe
        best, best_info = self.plan_variants(grid, vehicles, steps, rng, pipe.variants, progress)
        label_gain, source, constructs = 0.0, "variant", {}
        if pipe.label_dp:
            if progress is not None:
                progress(len(pipe.variants) / (len(pipe.variants) + 1), "whole-path label DP")
            best, label_gain, source, constructs = self.label_stage(grid, vehicles, steps, best, pipe)
        best, gain = self.improve_windows(grid, best, vehicles, pipe.windows)
        self.label_gain_ = label_gain
        self.improved_gain_ = gain
        self.source_ = source
        info = dict(best_info)
        info["best"] = {"variant": dict(pipe.variants[self.chosen_]),
                        "variant_payoffs": [round(s, 6) for s in self.scores_],
                        "label_gain": round(label_gain, 6), "construct_payoffs": constructs, "source": source,
                        "dp_gain": round(gain, 6)}
        info["best_pipeline"] = pipe.to_dict()
        return PlannerOutput(best, info)

    def plan_variants(self, grid, vehicles, steps, rng, variants, progress=None) -> tuple[list, dict]:
        """Step 2: every GMM-RHC variant on a set-up shared per GMM setting; returns the paths and the
        info of the best (``scores_``, ``chosen_``)."""
        best, best_pay, best_info, scores = None, -1.0, {}, []
        setups: dict[bool, GMMSetup] = {}          # one set-up per GMM setting, shared by the variants
        for j, kw in enumerate(variants):
            planner = GMMRHCPlanner.from_config(self.config, **kw)
            # variant 0 is GMM-RHC itself, drawn from the same generator: best >= gmm-rhc
            r = rng if j == 0 else np.random.default_rng(int(rng.integers(2 ** 31 - 1)))
            if planner.weighted_gmm not in setups:
                other = next(iter(setups.values()), None)      # its end and viability tables serve all
                setups[planner.weighted_gmm] = planner.prepare(grid, vehicles, steps, r, tables_from=other)
            out = planner.plan(grid, vehicles, steps, r, setup=setups[planner.weighted_gmm])
            pay = payoff_of_paths(grid, out.paths)
            scores.append(pay)
            if pay > best_pay:
                best, best_pay, best_info, self.chosen_ = out.paths, pay, out.info, j
            if progress is not None:
                progress((j + 1) / (len(variants) + 1), f"variant {j + 1}/{len(variants)}")
        self.scores_ = scores
        return best, best_info

    def label_stage(self, grid, vehicles, steps, paths, pipe: Pipeline) -> tuple[list, float, str, dict]:
        """Step 3: the label DP descent on ``paths``, then the constructs competing with the result;
        returns (paths, descent gain, source, {construct: payoff})."""
        gain, source, payoffs = 0.0, "variant", {}
        if pipe.label_rounds:
            ld = LabelDescent(rounds=pipe.label_rounds)
            paths = ld.improve(grid, paths, vehicles)
            gain = ld.gain_
        best_pay = payoff_of_paths(grid, paths)
        for name in pipe.constructs:
            built = label_construct(grid, vehicles, steps, order=_construct_order(name, len(vehicles)))
            if built is None:
                continue
            pay = payoff_of_paths(grid, built)
            payoffs[name] = round(pay, 6)
            if pay > best_pay:
                paths, best_pay, source = built, pay, f"construct-{name}"
        return paths, gain, source, payoffs

    def improve_windows(self, grid, paths, vehicles, windows):
        """Step 4: the DP rounds ``windows`` on ``paths``; returns (paths, payoff gain)."""
        gain, log, seen = 0.0, [], {}         # log: spans changed so far; seen: log length at a size's last run
        for window, passes in windows:
            imp = SegmentImprover(window=window, passes=passes)
            key = (window, passes)
            since = None if key not in seen else log[seen[key]:]
            if since is not None and not since:
                continue
            paths = imp.improve(grid, paths, vehicles, since=since)
            log.extend(imp.changed_)
            seen[key] = len(log)
            gain += imp.gain_
        return paths, gain


@register("best", description="GMM-RHC with T-aware subregion rule, restarts and exact DP path improvement")
def best(grid, vehicles, steps, rng, config, progress=None):
    """missionplan's default planner (issue 9)."""
    return BestPlanner(config).plan(grid, vehicles, steps, rng, progress)
