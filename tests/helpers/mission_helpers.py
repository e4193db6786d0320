"""Hand-made valid lattice plans for the mission tests (until/independently of the planner).

A seeded walk on the 8-heading lattice: each move turns at most 45 deg,
stays in the grid, avoids tall-building cells and cells another vehicle holds
at the same step, looking a few cells ahead so it never runs into a wall.
"""

from __future__ import annotations

import numpy as np

from missionplan.core.plan import MOVES, Plan, VehiclePath, headings_from_cells
from missionplan.core.scenario import Scenario


def no_fly(scenario: Scenario) -> np.ndarray:
    """Boolean (Lx, Ly): cell centre inside a tall building."""
    lx, ly = scenario.area.cells
    ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
    c = scenario.area.cell_centre_m(np.stack([ix, iy], axis=-1))
    mask = np.zeros((lx, ly), bool)
    for b in scenario.buildings:
        if scenario.tall(b):
            mask |= b.contains(c[..., 0], c[..., 1])
    return mask


def viable(blocked: np.ndarray) -> np.ndarray:
    """(Lx, Ly, 8): from cell c arrived with heading h the walk can go on for ever (fixpoint)."""
    lx, ly = blocked.shape
    safe = np.repeat(~blocked[:, :, None], 8, axis=2)
    while True:
        nxt = np.zeros_like(safe)
        pad = np.zeros((lx + 2, ly + 2, 8), bool)
        pad[1:-1, 1:-1] = safe
        for h in range(8):  # 8 headings x 3 turns: small fixed loops over lattice moves
            for dh in (-1, 0, 1):
                hh = (h + dh) % 8
                dx, dy = MOVES[hh]
                nxt[:, :, h] |= pad[1 + dx:lx + 1 + dx, 1 + dy:ly + 1 + dy, hh]
        nxt &= ~blocked[:, :, None]
        if np.array_equal(nxt, safe):
            return safe
        safe = nxt


def walk_plan(scenario: Scenario, steps: int | None = None, seed: int = 0, straight: float = 0.75,
              method: str = "test-walk") -> Plan:
    """A flyable plan of lattice walks, one per scenario vehicle (no shared cell at a step)."""
    rng = np.random.default_rng(seed)
    steps = steps or scenario.flight.steps
    blocked = no_fly(scenario)
    safe = viable(blocked)
    taken = [set() for _ in range(steps)]
    vehicles = []
    for v in scenario.vehicles:
        c = np.array(scenario.area.cell_of(v.start_m))
        heads = np.flatnonzero(safe[c[0], c[1]])
        h = int(heads[rng.integers(len(heads))])
        cells = [c]
        taken[0].add(tuple(c))
        for t in range(1, steps):
            options = []
            for dh in (0, -1, 1):
                hh = (h + dh) % 8
                n = c + MOVES[hh]
                if 0 <= n[0] < blocked.shape[0] and 0 <= n[1] < blocked.shape[1] and safe[n[0], n[1], hh] \
                        and tuple(n) not in taken[t]:
                    options.append(hh)
            if not options:
                raise RuntimeError("walk stuck")
            if not (options[0] == h and rng.random() < straight):
                h = int(options[rng.integers(len(options))])
            c = c + MOVES[h]
            cells.append(c)
            taken[t].add(tuple(c))
        cells = np.array(cells)
        vehicles.append(VehiclePath(v.id, cells, headings_from_cells(cells)))
    return Plan(scenario.name, method, steps, tuple(vehicles), 0.5, 0.6, 0.5 / 0.6, 0.01)
