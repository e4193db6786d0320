"""Run a registered planning method on a scenario: :func:`make_plan` (spec: Plan; Eq. 8, 10).

Importing this module imports :mod:`missionplan.planning.methods`, whose modules register
``gmm-rhc``, ``best`` and the paper's baselines in :data:`missionplan.planning.registry.PLANNERS`.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

import missionplan.planning.methods  # noqa: F401  (registers every method)
from missionplan.core.errors import InputError
from missionplan.core.plan import Plan, VehiclePath, headings_from_cells
from missionplan.planning.registry import PLANNERS, PlannerOutput, PlannerSpec

PLANNER_BLAS_THREADS = 1
"""BLAS threads while planning (the GMM's 2x2 solves are 4x slower with 2 threads on a busy machine)."""

def available_methods() -> list[str]:
    """Names of every registered method, sorted."""
    return sorted(PLANNERS)


DEFAULT_METHOD = "best"
"""The method used when neither the caller nor the scenario names one (issue 9: the improved planner)."""


def get_planner(name: str) -> PlannerSpec:
    """The registered method ``name`` (InputError listing the known ones otherwise)."""
    if name not in PLANNERS:
        raise InputError(None, "method", f"unknown method {name!r}; known: {', '.join(sorted(PLANNERS))}")
    return PLANNERS[name]


def make_plan(scenario, method: str | None = None, steps: int | None = None, seed: int | None = None,
              progress: Callable[[float, str], None] | None = None, grid=None, check: bool = True,
              bound: bool = True) -> Plan:
    """Plan a scenario with a registered method (spec: Plan; payoff Eq. 8, ideal Eq. 10).

    ``method`` defaults to the scenario's ``[planner].method`` when it names one, else to
    :data:`DEFAULT_METHOD` (missionplan's improved planner; ``gmm-rhc`` is the paper's), ``steps`` to
    ``scenario.flight.steps``, ``seed`` to ``scenario.seed``. A prebuilt
    ``grid`` of the same scenario may be passed to skip rasterising. With
    ``bound`` (default) ``Plan.extra`` gets the certified ``upper_bound``
    (:func:`missionplan.objective.bounds.certified_bound`) and ``optimality_gap``
    = 1 - payoff / upper_bound; ``runtime_s`` covers planning only.
    Raises InputError for an unknown method or an infeasible end point, and
    RuntimeError when a flyable method breaks the contract (a planner bug).
    """
    from missionplan.objective import payoff_model
    from missionplan.world.grid import Grid

    name = method or (scenario.planner.method if scenario.planner.method_given else DEFAULT_METHOD)
    spec = get_planner(name)
    T = int(steps if steps is not None else scenario.flight.steps)
    if T < 1:
        raise InputError(scenario.path, "flight.steps", f"must be >= 1, got {T}")
    rng = np.random.default_rng(scenario.seed if seed is None else int(seed))
    t0 = time.perf_counter()
    if grid is None:
        grid = Grid.from_scenario(scenario)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(PLANNER_BLAS_THREADS):   # tiny BLAS calls: threads only contend
        out = spec.fn(grid, grid.vehicles, T, rng, scenario.planner, progress=progress)
    runtime = time.perf_counter() - t0
    if not isinstance(out, PlannerOutput):
        out = PlannerOutput(list(out))
    paths = [np.asarray(p, dtype=np.int64).reshape(-1, 2) for p in out.paths]
    heads = out.headings or [headings_from_cells(p, v.start_heading_deg) for v, p in zip(grid.vehicles, paths)]
    vps = tuple(VehiclePath(v.id, p, h) for v, p, h in zip(grid.vehicles, paths, heads))
    payoff = payoff_model.payoff_of_paths(grid, paths)
    ideal = payoff_model.ideal_payoff(grid, T)
    extra: dict[str, Any] = dict(out.info)
    if bound:
        from missionplan.objective.bounds import certified_bound

        ub = certified_bound(grid, T)["upper_bound"]
        extra["upper_bound"] = ub
        extra["optimality_gap"] = max(0.0, 1.0 - payoff / ub) if ub > 0 else 0.0
    plan = Plan(
        scenario=scenario.name,
        method=name,
        steps=T,
        vehicles=vps,
        payoff=payoff,
        ideal_payoff=ideal,
        efficiency=payoff / ideal if ideal > 0 else 0.0,
        runtime_s=runtime,
        flyable=spec.flyable,
        extra=extra,
    )
    if check and spec.flyable:
        from missionplan.planning.validate import check_plan

        problems = check_plan(plan, grid)
        if problems:
            raise RuntimeError(f"method {name!r} produced an invalid plan: " + "; ".join(problems[:5]))
    return plan
