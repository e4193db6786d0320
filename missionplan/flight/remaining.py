"""Re-plan the rest of a search in flight (paper Sect. 3.5; issue 8 parts 1-2).

Sect. 3.5: when the situation changes (a UAV is lost, an obstacle appears),
re-plan with duration T - t from the current positions. Here that is
:func:`replan_remaining`, the planner-facing half of in-flight replanning;
the MAVLink half (:mod:`missionplan.flight.replanner`) calls it with plain data only.

- The looks already taken (every vehicle's planned cells at steps
  0..k-1, a lost vehicle's only up to its loss) make the target posterior:
  ``p'(m) ~ p(m) (1 - g(m))^L(m)`` (Eq. 2, 6: the probability that the target
  is in m and was missed so far), normalised (Eq. 1).
- The remaining vehicles restart at their plan cells of step k with the
  heading they arrive there with (the turn rule continues), keep their end
  points, and get T - k steps; new no-fly buildings (issue 8 part 2) are added
  to the scenario.
- The planner (:func:`missionplan.planning.registry.make_plan`, any registered method)
  plans that scenario; the result's cells[0] is each vehicle's cell at step k.

Payoffs are compared on the original map (Eq. 8): ``payoff_with`` = looks
of steps < k plus the re-planned paths, ``payoff_without`` = looks of
steps < k plus the rest of the original paths of the vehicles still flying
(what carrying on without re-planning would collect).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from missionplan.core.errors import InputError
from missionplan.core.plan import Plan, VehiclePath
from missionplan.core.scenario import Building, Scenario, VehicleSpec


@dataclass(frozen=True)
class ReplanResult:
    """The re-planned rest of a search.

    ``plan``: paths of the remaining vehicles, ``steps = T - step`` cells
    each, cells[0] = their plan cell at ``step`` (0-based index into the
    original cells). ``payoff_with`` / ``payoff_without``: Eq. 8 on the
    original map with and without re-planning; ``scenario``: the re-planning
    scenario (posterior map, new starts, added buildings).
    """

    plan: Plan
    step: int
    payoff_with: float
    payoff_without: float
    scenario: Scenario

    def spliced(self, original: Plan) -> Plan:
        """The whole plan as now flown: original cells before ``step``, re-planned cells from it.

        Vehicles not re-planned (lost) keep their original paths; a later
        re-plan counts their looks only up to their loss (``lost``).
        """
        new = {v.id: v for v in self.plan.vehicles}
        vps = []
        for old in original.vehicles:
            v = new.get(old.id)
            if v is None:
                vps.append(old)
                continue
            cells = np.vstack([old.cells[: self.step], v.cells])
            heads = np.concatenate([old.headings_deg[: self.step], v.headings_deg])
            vps.append(VehiclePath(v.id, cells, heads))
        return replace(original, vehicles=tuple(vps), payoff=self.payoff_with,
                       method=f"{original.method}+replan@{self.step}")


def posterior_target(scenario: Scenario, looked_cells) -> np.ndarray:
    """p'(m) ~ p(m) (1 - g(m))^L(m) after the looks from ``looked_cells`` (sequence of (n, 2) arrays), normalised."""
    from missionplan.world.grid import Grid
    from missionplan.objective.payoff_model import look_counts

    grid = Grid.from_scenario(scenario)
    cells = [np.asarray(c, dtype=np.int64).reshape(-1, 2) for c in looked_cells if len(c)]
    counts = look_counts(grid, cells) if cells else np.zeros(grid.n, dtype=np.int64)
    post = grid.prob.ravel() * np.power(1.0 - grid.detect.ravel(), counts)
    total = post.sum()
    if total <= 0:
        post = grid.prob.ravel().copy()
        total = post.sum()
    return (post / total).reshape(grid.shape)


def replan_remaining(scenario: Scenario, plan: Plan, step: int, lost: dict[int, int] | None = None,
                     new_buildings: tuple[Building, ...] = (), method: str | None = None,
                     seed: int | None = None) -> ReplanResult:
    """Re-plan steps ``step``..T-1 for the vehicles not in ``lost`` (Sect. 3.5: duration T - t from the current cells).

    ``lost`` maps a lost vehicle's id to the number of its plan steps that were
    looked at before the loss (its cells[:n] count as looks).
    """
    from missionplan.objective.flown import payoff_of_cells
    from missionplan.planning.make import make_plan
    from missionplan.world.grid import Grid

    lost = dict(lost or {})
    T = plan.steps
    if not 0 < step < T - 1:
        raise InputError(None, "step", f"re-planning needs 0 < step < T - 1 = {T - 1}, got {step}")
    survivors = [v for v in plan.vehicles if v.id not in lost]
    if not survivors:
        raise InputError(None, "lost", "no vehicle left to re-plan for")
    looked = [v.cells[: min(lost.get(v.id, step), step)] for v in plan.vehicles]
    specs = {s.id: s for s in scenario.vehicles}
    cs = scenario.area.cell_size_m
    vehicles = []
    for v in survivors:
        c = v.cells[step]
        spec = specs.get(v.id)
        vehicles.append(VehicleSpec(v.id, (float((c[0] + 0.5) * cs), float((c[1] + 0.5) * cs)),
                                    None if spec is None else spec.end_m, float(v.headings_deg[step])))
    scen2 = replace(scenario, target=posterior_target(scenario, looked), vehicles=tuple(vehicles),
                    buildings=tuple(scenario.buildings) + tuple(new_buildings),
                    flight=replace(scenario.flight, steps=T - step))
    if new_buildings:
        _check_clear(scen2, vehicles)
    sub = make_plan(scen2, method=method, steps=T - step, seed=seed)
    grid = Grid.from_scenario(scenario)
    with_ = payoff_of_cells(grid, looked + [v.cells for v in sub.vehicles])
    without = payoff_of_cells(grid, looked + [v.cells[step:] for v in survivors])
    return ReplanResult(sub, step, float(with_), float(without), scen2)


def _check_clear(scen: Scenario, vehicles: list[VehicleSpec]) -> None:
    """A re-planning start inside a new no-fly building cannot be planned from."""
    for v in vehicles:
        for j, b in enumerate(scen.buildings):
            if scen.tall(b) and bool(b.contains(v.start_m[0], v.start_m[1])):
                raise InputError(None, f"vehicles[{v.id}]", f"re-planning start {list(v.start_m)} lies inside the "
                                                           f"new no-fly zone buildings[{j}]")


def load_obstacles(path) -> tuple[Building, ...]:
    """New no-fly zones for ``missionplan fly --obstacles FILE`` (issue 8 part 2).

    A TOML file of ``[[buildings]]`` tables exactly as in the scenario (spec:
    Scenario); errors name the file and the field (exit code 2).
    """
    import sys
    from pathlib import Path

    from missionplan.core.errors import ScenarioError
    from missionplan.core.scenario import _building, _Reader

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(path, None, "file not found")
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(path, None, f"not valid TOML: {exc}") from None
    raw = data.get("buildings")
    if not isinstance(raw, list) or not raw:
        raise ScenarioError(path, "buildings", "at least one [[buildings]] table is required")
    out = []
    for i, b in enumerate(raw):
        if not isinstance(b, dict):
            raise ScenarioError(path, f"buildings[{i}]", "must be a table")
        out.append(_building(_Reader(path, b, f"buildings[{i}]")))
    return tuple(out)
