"""Planner registry and the one planner interface (spec: scenario-and-plan.md, "Plan").

A planner is a function registered under a method name::

    from missionplan.planning.registry import register

    @register("my-method", description="one line for --help")
    def my_method(grid, vehicles, steps, rng, config, progress=None):
        ...
        return [cells_0, cells_1, ...]          # one (steps, 2) int array per vehicle

Arguments:

- ``grid``      :class:`missionplan.world.grid.Grid` (p, g, X^R, X^D, footprints);
- ``vehicles``  tuple of :class:`missionplan.world.grid.Vehicle` to plan for
  (``grid.vehicles`` for the whole fleet), in that order;
- ``steps``     T, the number of cells per path (t = 1..T);
- ``rng``       a seeded ``numpy.random.Generator`` (every random choice);
- ``config``    the scenario's :class:`missionplan.core.scenario.PlannerConfig`
  (``horizon`` N, ``max_components`` K, ``samples`` D, ``weights``, ``extra``);
- ``progress``  optional callable ``progress(fraction, message)``.

It returns a list of paths, or a :class:`PlannerOutput` (paths plus an
``info`` dict, e.g. the GMM subregions, that ``make_plan`` stores in
``Plan.extra``). :func:`missionplan.planning.make.make_plan` builds the Grid, runs the
planner, checks the result against the contract
(:func:`missionplan.planning.validate.check_plan`) for flyable methods, and fills payoff,
ideal payoff, efficiency and runtime.

Building blocks for new planners (the baselines reuse them):

- :class:`missionplan.planning.engine.fleet.Fleet`: the concurrent stepping engine. It keeps the
  look counts, applies Eq. 14 (no shared cell at a step), the turn rule, the
  no-fly rule and guarantees exact arrival at end points at t = T; a policy
  only picks one heading among the admissible ones each step.
  ``Fleet.run(policy)`` returns the paths.
- :func:`missionplan.planning.engine.fleet.rhc_choice`: the N-step receding-horizon step
  (Eq. 33-34) as a policy building block, with an optional cell weight mask
  (restrict the gain to a subregion, e.g. a Voronoi cell); N = 1 is
  hill-climbing on dP (Eq. 7).
- :class:`missionplan.world.reach.ReachTable`: shortest transfer to a cell set and
  exact-time arrival (``path_from``); :class:`missionplan.world.reach.Viability`.
- :mod:`missionplan.planning.stages`: the GMM decomposition and the subregion
  allocation of GMM-RHC (Eq. 18-32); :mod:`missionplan.planning.improve`: the
  whole-path label DP and the window DP, improvers of finished paths.
- :mod:`missionplan.objective.payoff_model`: increments, payoff, ideal paths.

The methods live in :mod:`missionplan.planning.methods`, one module each, and
register themselves when that package is imported (``make_plan``'s module does):
``gmm-rhc`` (the paper, :mod:`missionplan.planning.methods.gmm_rhc`), ``best``
(missionplan's improved planner on top of GMM-RHC, :mod:`missionplan.planning.methods.best`)
and the paper's baselines (:mod:`missionplan.planning.methods.baselines`). A
scenario picks its method with ``[planner] method``; when it names none,
``make_plan`` uses ``best`` (:data:`missionplan.planning.make.DEFAULT_METHOD`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable


@dataclass(frozen=True)
class PlannerOutput:
    """Paths (one (T, 2) array per vehicle) and planner-specific info for ``Plan.extra``.

    ``headings``: optional (T,) headings in degrees per vehicle, for paths whose moves are not
    lattice steps (the ideal paths jump); by default they follow from the cells.
    """

    paths: list
    info: dict = field(default_factory=dict)
    headings: list | None = None


@dataclass(frozen=True)
class PlannerSpec:
    """A registered method: its function, whether its plans are flyable, a description."""

    name: str
    fn: Callable
    flyable: bool = True
    description: str = ""


PLANNERS: dict[str, PlannerSpec] = {}
"""Registered methods by name."""


def register(name: str, *, flyable: bool = True, description: str = "") -> Callable:
    """Decorator registering a planner function under ``name`` (see the module docstring)."""

    def deco(fn: Callable) -> Callable:
        PLANNERS[name] = PlannerSpec(name, fn, flyable, description or (fn.__doc__ or "").strip().split("\n")[0])
        return fn

    return deco
