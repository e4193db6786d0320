"""Payoff of cells actually flown over, for the flight report (issue 6 part 6, issue 10 part 3).

The MAVLink side (``sitl/``) must not import planner internals; this small
facade takes plain data (the scenario's :class:`~missionplan.world.grid.Grid`,
built once by the caller, and per-vehicle cell arrays) and returns P_M^T of
Eq. (8) computed by the planner's own looks module, so that the flown payoff
is exactly comparable with the plan's ``payoff``.
"""

from __future__ import annotations

import numpy as np

from missionplan.objective.payoff_model import payoff_of_paths
from missionplan.world.grid import Grid


def payoff_of_cells(grid: Grid, cells_per_vehicle) -> float:
    """P_M^T (Eq. 8) on ``grid`` of the looks taken from ``cells_per_vehicle`` (sequence of (n_k, 2) int arrays).

    Each row is one look from that cell (Eq. 3-5); the arrays may have any
    length (a late or lost vehicle has fewer looks on the plan's clock).
    """
    cells = [np.asarray(c, dtype=np.int64).reshape(-1, 2) for c in cells_per_vehicle]
    cells = [c for c in cells if len(c)]
    if not cells:
        return 0.0
    return float(payoff_of_paths(grid, cells))
