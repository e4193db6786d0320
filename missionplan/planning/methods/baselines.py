"""The paper's comparison methods (Yao, Wang & Ji 2017, Sect. 4.3-4.4, Table 2), one interface.

Every method is a policy on the concurrent stepping engine
:class:`missionplan.planning.engine.fleet.Fleet`, which enforces the contract whatever the
policy picks: the turn rule, the grid, no-fly cells (Eq. 15), no shared cell
at a step (Eq. 14) and, for vehicles with an end point, arrival at exactly
t = T (Eq. 17). The paper drops end points for its baselines; here the engine
makes every baseline finish with the shortest transfer to the end cell once
its slack is used up (issue 3). Every random draw, the engine's randomised
backtracking included, comes from the plan's generator (``--seed``).

- ``random``        a random admissible turn every step (seeded).
- ``zamboni``       parallel north-south sweep lanes, one strip of the area per
                    UAV, visited in the Zamboni order (lane 0, lane h, lane 1,
                    lane h+1, ..., so every turn-around is wide); lanes are
                    flown as shortest lattice transfers between their end
                    cells (detours around no-fly zones; the paper uses IFDS).
- ``hill-climbing`` one-step greedy on the increment dP (Eq. 7).
- ``rhc``           plain N-step receding horizon on the whole map (Eq. 33-34).
- ``voronoi-rhc``   the grid split into Voronoi cells of the UAVs' start
                    points; each UAV runs the N-step RHC counting only the
                    increments of its own cell (heading for the richest cells
                    of its own region when the horizon sees nothing there).
- ``ideal``         the ideal paths of Sect. 2.1 (Eq. 9-10): every step every
                    UAV jumps to the largest remaining increment. Not flyable
                    (``flyable = false`` in the plan JSON).
"""

from __future__ import annotations

import numpy as np

from missionplan.objective import payoff_model
from missionplan.world.grid import Grid
from missionplan.world.reach import INF, ReachTable
from missionplan.core.plan import MOVES
from missionplan.planning.engine.fleet import GAIN_EPS, Fleet, guide_choice, rhc_choice, target_max, value_guide
from missionplan.planning.registry import PlannerOutput, register

ZAMBONI_STUCK_MARGIN = 12
"""Moves a Zamboni UAV may spend beyond the table distance to reach a lane end before skipping it."""


class RandomPlanner:
    """``random``: a uniformly random admissible heading every step (seeded by ``rng``)."""

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None) -> PlannerOutput:
        """Paths of random admissible turns (Sect. 4.3's random search)."""
        fleet = Fleet(grid, vehicles, steps, rng=rng)
        return PlannerOutput(fleet.run(lambda fl, i, cand: int(cand[rng.integers(len(cand))]), progress))


class HillClimbingPlanner:
    """``hill-climbing``: the heading whose next look gains the largest dP (Eq. 7); ties keep
    the current heading, else a seeded random choice."""

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None) -> PlannerOutput:
        """One-step greedy paths (the RHC with N = 1)."""
        fleet = Fleet(grid, vehicles, steps, rng=rng)
        return PlannerOutput(fleet.run(lambda fl, i, cand: rhc_choice(fl, i, cand, 1, rng=rng)[0], progress))


class RHCPlanner:
    """``rhc``: plain N-step receding horizon over the whole map (Eq. 33-34).

    ``horizon``: N. ``guide``: when no N-step sequence gains anything, head for the richest
    remaining cells (off for the paper's plain RHC, which is myopic by design).
    """

    def __init__(self, horizon: int = 4, guide: bool = False):
        self.horizon = int(horizon)
        self.guide = bool(guide)

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None) -> PlannerOutput:
        """RHC paths: every step each UAV flies the first move of its best N-step sequence."""
        fleet = Fleet(grid, vehicles, steps, rng=rng)
        guides: dict[int, ReachTable | None] = {}

        def policy(fl: Fleet, i: int, cand: np.ndarray) -> int:
            h, s = rhc_choice(fl, i, cand, self.horizon, rng=rng)
            if s > GAIN_EPS or not self.guide:
                return h
            gd = guides.get(i)
            if gd is None or target_max(fl, gd) <= GAIN_EPS:
                gd = guides[i] = value_guide(fl)
            return guide_choice(fl, i, cand, gd) if gd is not None else h

        return PlannerOutput(fleet.run(policy, progress))


def voronoi_labels(grid: Grid, starts: np.ndarray) -> np.ndarray:
    """Voronoi partition of the grid by the start cells: (Lx, Ly) index of the nearest start
    (Euclidean distance between cell centres; ties go to the lower index)."""
    ix, iy = np.indices(grid.shape)
    d = (ix[None] - starts[:, 0, None, None]) ** 2 + (iy[None] - starts[:, 1, None, None]) ** 2
    return np.argmin(d, axis=0)


class VoronoiRHCPlanner:
    """``voronoi-rhc``: N-step RHC where UAV i counts only the increments of its Voronoi cell.

    After :meth:`plan`: ``labels_`` (Lx, Ly), the UAV index owning each cell.
    """

    def __init__(self, horizon: int = 4):
        self.horizon = int(horizon)

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None) -> PlannerOutput:
        """RHC paths, each UAV confined (in its objective) to its own Voronoi cell."""
        fleet = Fleet(grid, vehicles, steps, rng=rng)
        starts = np.array([v.start for v in vehicles], dtype=np.int64).reshape(-1, 2)
        self.labels_ = voronoi_labels(grid, starts)
        weights = [np.append((self.labels_ == i).ravel().astype(float), 0.0) for i in range(len(vehicles))]
        guides: dict[int, ReachTable | None] = {}

        def policy(fl: Fleet, i: int, cand: np.ndarray) -> int:
            h, s = rhc_choice(fl, i, cand, self.horizon, weight=weights[i], rng=rng)
            if s > GAIN_EPS:
                return h
            gd = guides.get(i)
            if gd is None or target_max(fl, gd, weights[i]) <= GAIN_EPS:
                gd = guides[i] = value_guide(fl, weights[i])
            return guide_choice(fl, i, cand, gd) if gd is not None else h

        return PlannerOutput(fleet.run(policy, progress))


class ZamboniPlanner:
    """``zamboni``: parallel sweep lanes in the Zamboni order, one vertical strip per UAV.

    ``lane_spacing``: cells between lanes (default: the width of one look's footprint).
    After :meth:`plan`: ``lanes_`` per UAV the lane waypoints in visiting order, each
    ``(x, ys)``: reach any cell (x, y) with y in ``ys``.
    """

    ENTRY_CELLS = 3
    """A lane is entered at any of its first cells (some arrival headings at a cell next to
    the boundary are dead ends, so a one-cell target could be unreachable)."""

    def __init__(self, lane_spacing: int | None = None):
        self.lane_spacing = lane_spacing

    def waypoints(self, grid: Grid, vehicles) -> list[list[tuple[int, tuple[int, ...]]]]:
        """Lane waypoints per UAV: strips split by x (UAVs sorted by start x), lanes in Zamboni
        order from the strip side nearer the start, alternately flown north and south (first
        away from the start's edge); lane ends in no-fly cells move along the lane."""
        lx, ly = grid.shape
        off = grid.footprint_offsets
        w = int(self.lane_spacing or max(1, 2 * int(np.abs(off[:, 0]).max()) + 1))
        nv = len(vehicles)
        order = np.argsort([v.start[0] for v in vehicles], kind="stable")
        edges = np.linspace(0, lx, nv + 1).round().astype(int)
        y_lo, y_hi = (2, ly - 3) if ly >= 8 else (0, ly - 1)  # room to turn round inside the grid
        out: list[list] = [[] for _ in range(nv)]
        for strip, i in enumerate(order):
            x0, x1 = edges[strip], edges[strip + 1]
            lanes = list(range(x0 + w // 2, x1, w)) or [min(x0, lx - 1)]
            sx, sy = vehicles[i].start
            if abs(sx - lanes[-1]) < abs(sx - lanes[0]):  # begin at the strip side nearer the start
                lanes = lanes[::-1]
            north_first = sy <= (y_lo + y_hi) / 2         # first lane away from the start's edge
            h = (len(lanes) + 1) // 2
            zam = [lanes[j // 2] if j % 2 == 0 else lanes[h + j // 2] for j in range(len(lanes))]
            wps: list = []
            for j, x in enumerate(zam):
                free_y = np.flatnonzero(grid.free[x, y_lo:y_hi + 1]) + y_lo
                if free_y.size == 0:
                    continue
                ys = free_y if (j % 2 == 0) == north_first else free_y[::-1]
                wps += [(int(x), tuple(int(y) for y in ys[:self.ENTRY_CELLS])), (int(x), (int(ys[-1]),))]
            out[i] = wps
        return out

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None) -> PlannerOutput:
        """Sweep paths: each UAV flies its lanes end to end by shortest lattice transfers."""
        fleet = Fleet(grid, vehicles, steps, rng=rng)
        self.lanes_ = self.waypoints(grid, vehicles)
        ly = grid.shape[1]
        tables: dict = {}
        pos = [0] * len(vehicles)
        since = [0] * len(vehicles)
        budget = [0] * len(vehicles)

        def table(wp) -> ReachTable:
            if wp not in tables:
                mask = np.zeros(grid.shape, dtype=bool)
                mask[wp[0], list(wp[1])] = True
                tables[wp] = ReachTable(grid, mask)
            return tables[wp]

        def current(fl: Fleet, i: int):
            wps = self.lanes_[i]
            for _ in range(2 * len(wps) + 1):
                if not wps:
                    return None, None
                wp = wps[pos[i] % len(wps)]
                tab = table(wp)
                if since[i] == 0:
                    d = int(tab.min_dist([fl.cell[i]])[0])
                    budget[i] = d + ZAMBONI_STUCK_MARGIN if d < INF else -1
                if tab.target[fl.cell[i]] or since[i] > budget[i]:
                    pos[i] += 1
                    since[i] = 0
                    continue
                return wp, tab
            return None, None

        def policy(fl: Fleet, i: int, cand: np.ndarray) -> int:
            wp, tab = current(fl, i)
            since[i] += 1
            if tab is None:
                return int(cand[0])
            c = int(fl.cell[i])
            c2 = (c // ly + MOVES[cand, 0]) * ly + (c % ly + MOVES[cand, 1])
            d = tab.dist_[cand, c2].astype(np.int64)
            lateral = np.abs(c2 // ly - wp[0])  # keep to the lane's column
            turn = cand != fl.head[i]
            return int(cand[np.lexsort((turn, lateral, d))[0]])

        return PlannerOutput(fleet.run(policy, progress))


class IdealPlanner:
    """``ideal``: the paper's ideal paths (Sect. 2.1, Eq. 9-10), jumping to the best payoff_model.

    The paths are not flyable; their payoff is the ideal payoff, the bound every efficiency
    is measured against. Two UAVs may look at one cell in one step.
    """

    def plan(self, grid: Grid, vehicles, steps: int, rng: np.random.Generator, progress=None) -> PlannerOutput:
        """Ideal look cells per UAV ((T, 2) each)."""
        flat = payoff_model.ideal_looks(grid, steps, len(vehicles))            # (T, N_u)
        paths = [grid.unflat(flat[:, i]) for i in range(len(vehicles))]
        return PlannerOutput(paths, headings=[jump_headings(p) for p in paths])


def jump_headings(cells: np.ndarray) -> np.ndarray:
    """Headings (deg, 0 = east, CCW) of jumping paths: the direction of each jump, the previous
    heading where a path stays in its cell (the first is that of the first jump, or 0)."""
    d = np.diff(np.asarray(cells, dtype=float), axis=0)
    ang = np.round(np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0, 6) % 360.0
    stay = (d == 0).all(axis=1)
    idx = np.where(~stay, np.arange(len(d)), -1)
    idx = np.maximum.accumulate(idx) if len(idx) else idx
    heads = np.where(idx >= 0, ang[np.maximum(idx, 0)], np.nan)
    first = heads[~np.isnan(heads)][0] if np.any(~np.isnan(heads)) else 0.0
    heads = np.where(np.isnan(heads), first, heads)
    return np.concatenate([[first], heads])


@register("random", description="random admissible turns (seeded)")
def random_search(grid, vehicles, steps, rng, config, progress=None):
    """Random search (Sect. 4.3)."""
    return RandomPlanner().plan(grid, vehicles, steps, rng, progress)


@register("zamboni", description="parallel sweep lanes in Zamboni order, one strip per UAV")
def zamboni(grid, vehicles, steps, rng, config, progress=None):
    """Zamboni coverage (Sect. 4.3), lanes joined by shortest lattice transfers."""
    return ZamboniPlanner(config.extra.get("lane_spacing")).plan(grid, vehicles, steps, rng, progress)


@register("hill-climbing", description="one-step greedy on the increment dP (Eq. 7)")
def hill_climbing(grid, vehicles, steps, rng, config, progress=None):
    """Hill climbing (Sect. 4.3)."""
    return HillClimbingPlanner().plan(grid, vehicles, steps, rng, progress)


@register("rhc", description="plain N-step receding horizon on the whole map (Eq. 33-34)")
def rhc(grid, vehicles, steps, rng, config, progress=None):
    """Plain RHC (Sect. 4.3)."""
    return RHCPlanner(config.horizon).plan(grid, vehicles, steps, rng, progress)


@register("voronoi-rhc", description="N-step RHC inside each UAV's Voronoi cell of the start points")
def voronoi_rhc(grid, vehicles, steps, rng, config, progress=None):
    """Voronoi partition + RHC (Sect. 4.3)."""
    return VoronoiRHCPlanner(config.horizon).plan(grid, vehicles, steps, rng, progress)


@register("ideal", flyable=False, description="the ideal paths of Sect. 2.1 (jumps; not flyable)")
def ideal(grid, vehicles, steps, rng, config, progress=None):
    """Ideal paths (Sect. 2.1, Eq. 9-10)."""
    return IdealPlanner().plan(grid, vehicles, steps, rng, progress)
