"""Check a plan against the contract (spec: scenario-and-plan.md, "Plan"; Eq. 11-17).

:func:`check_plan` lists every violation as a readable string; an empty list
means the plan is valid. Checked: T cells per vehicle, in the grid, 8-neighbour
moves (never standing still), turns of at most 45 deg, the start cell at t = 1,
the start heading rule, the end cell at t = T when given, no no-fly cell
(Eq. 15), no two vehicles in one cell at a step (Eq. 14), no move clipping a
tall building and no two simultaneous moves closer than 0.8 cell (flight safety, beyond the
contract; ``check_segments=False`` skips them), the headings
matching the moves, one path per scenario vehicle, and the reported payoff /
ideal payoff / efficiency against a recomputation (Eq. 8, 10).
"""

from __future__ import annotations

import numpy as np

from missionplan.core.plan import HEADINGS_DEG, Plan, heading_index
from missionplan.world.separation import MIN_SEPARATION_CELLS, closest_approach

PAYOFF_RTOL = 1e-6
"""Relative tolerance of the payoff recomputation check."""

MAX_REPORTED = 5
"""Violations of one kind reported per vehicle before summarising."""


def _fmt(idx: np.ndarray) -> str:
    idx = [int(i) for i in idx]
    s = ", ".join(str(i + 1) for i in idx[:MAX_REPORTED])
    return s + (f" (+{len(idx) - MAX_REPORTED} more)" if len(idx) > MAX_REPORTED else "")


def check_plan(plan: Plan, world, check_payoff: bool = True, check_segments: bool = True) -> list[str]:
    """Every contract violation of ``plan`` on a Scenario or Grid ``world``; [] when valid.

    Steps are reported 1-based (t = 1..T), as in the spec. With ``check_segments`` (default) two
    flight-safety rules beyond the contract are checked too: no move clips a tall building between
    cell centres (``Grid.move_ok``), and no two simultaneous moves come closer than
    ``separation.MIN_SEPARATION_CELLS`` (swaps, diagonal crossings, side entries into a vacated cell).
    """
    from missionplan.world.grid import Grid

    grid = world if isinstance(world, Grid) else Grid.from_scenario(world)
    errs: list[str] = []
    T = int(plan.steps)
    by_id = {v.id: v for v in grid.vehicles}
    ids = [v.id for v in plan.vehicles]
    if sorted(ids) != sorted(by_id):
        errs.append(f"vehicles: plan has ids {sorted(ids)}, scenario has {sorted(by_id)}")
    all_ok = True
    cells_t = []
    for vp in plan.vehicles:
        cells = np.asarray(vp.cells, dtype=np.int64).reshape(-1, 2)
        shape = _shape_errors(f"vehicle {vp.id}", cells, grid, T)
        if shape:
            errs += shape
            all_ok = False
            continue
        cells_t.append(grid.flat(cells))
        errs += _path_errors(vp, cells, by_id.get(vp.id), grid, T, check_segments)
    if len(cells_t) == len(plan.vehicles) and len(cells_t) > 1:
        errs += _fleet_errors(grid, np.stack(cells_t, axis=1), check_segments)
    if check_payoff and all_ok and cells_t:
        errs += _payoff_errors(plan, grid, T)
    return errs


def _shape_errors(name: str, cells: np.ndarray, grid, T: int) -> list[str]:
    """T cells, all in the grid (the other checks need both)."""
    if len(cells) != T:
        return [f"{name}: {len(cells)} cells, steps is {T}"]
    inside = grid.inside(cells)
    if not inside.all():
        return [f"{name}: outside the grid at t = {_fmt(np.flatnonzero(~inside))}"]
    return []


def _path_errors(vp, cells: np.ndarray, v, grid, T: int, check_segments: bool) -> list[str]:
    """One vehicle's path: no-fly cells (Eq. 15), the moves, the headings, and against its scenario
    vehicle ``v`` (None: not in the scenario) the start, the end and the start heading."""
    name = f"vehicle {vp.id}"
    errs = []
    nf = grid.nofly[cells[:, 0], cells[:, 1]]
    if nf.any():
        errs.append(f"{name}: in a no-fly cell (X^R) at t = {_fmt(np.flatnonzero(nf))}")
    h = heading_index(np.diff(cells, axis=0)) if T > 1 else np.zeros(0, dtype=np.int64)
    bad = h < 0
    errs += _move_errors(name, cells, h, bad, nf, grid, T, check_segments)
    heads = np.asarray(vp.headings_deg, dtype=float)
    if heads.shape != (T,):
        errs.append(f"{name}: {heads.shape[0] if heads.ndim else 0} headings, steps is {T}")
    elif T > 1 and not bad.any():
        want = HEADINGS_DEG[h]
        diff = np.abs((heads[1:] - want + 180.0) % 360.0 - 180.0) > 1e-6
        if diff.any():
            errs.append(f"{name}: headings_deg do not match the moves at t = {_fmt(np.flatnonzero(diff) + 1)}")
    if v is not None:
        errs += _start_end_errors(name, cells, heads, h, bad, v, T)
    return errs


def _move_errors(name: str, cells: np.ndarray, h: np.ndarray, bad: np.ndarray, nf: np.ndarray, grid, T: int,
                 check_segments: bool) -> list[str]:
    """8-neighbour moves (never standing still), no tall building clipped, turns of at most 45 deg."""
    errs = []
    if bad.any():
        errs.append(f"{name}: not an 8-neighbour move (or standing still) into t = {_fmt(np.flatnonzero(bad) + 1)}")
    elif T > 1 and check_segments:
        clip = ~grid.move_ok[h, cells[:-1, 0], cells[:-1, 1]] & ~nf[1:] & ~nf[:-1]
        if clip.any():
            errs.append(f"{name}: the move into t = {_fmt(np.flatnonzero(clip) + 1)} clips a tall building "
                        "between the cell centres")
    if len(h) > 1:
        turn = (h[1:] - h[:-1]) % 8
        badturn = ~np.isin(turn, (0, 1, 7)) & ~bad[1:] & ~bad[:-1]
        if badturn.any():
            errs.append(f"{name}: turn of more than 45 deg into t = {_fmt(np.flatnonzero(badturn) + 2)}")
    return errs


def _start_end_errors(name: str, cells: np.ndarray, heads: np.ndarray, h: np.ndarray, bad: np.ndarray, v,
                      T: int) -> list[str]:
    """The start cell at t = 1, the end cell at t = T when given, the start heading rule."""
    errs = []
    if tuple(cells[0]) != tuple(v.start):
        errs.append(f"{name}: starts in {cells[0].tolist()}, start cell is {list(v.start)}")
    if v.end is not None and tuple(cells[-1]) != tuple(v.end):
        errs.append(f"{name}: ends in {cells[-1].tolist()} at t = T, end cell is {list(v.end)}")
    if heads.shape != (T,):
        return errs
    if v.start_heading_deg is not None:
        if abs((heads[0] - v.start_heading_deg + 180.0) % 360.0 - 180.0) > 1e-6:
            errs.append(f"{name}: headings_deg[0] = {heads[0]:g}, start heading is {v.start_heading_deg:g}")
        if T > 1 and not bad[0] and int(h[0]) not in v.first_headings:
            errs.append(f"{name}: first move turns more than 45 deg from the start heading "
                        f"{v.start_heading_deg:g}")
    elif T > 1 and not bad[0] and abs((heads[0] - HEADINGS_DEG[h[0]] + 180) % 360 - 180) > 1e-6:
        errs.append(f"{name}: headings_deg[0] = {heads[0]:g} is not the first move's heading")
    return errs


def _fleet_errors(grid, stack: np.ndarray, check_segments: bool) -> list[str]:
    """Between the vehicles (``stack`` (T, N_u) flat cells): no shared cell at a step (Eq. 14), and with
    ``check_segments`` no two simultaneous moves closer than MIN_SEPARATION_CELLS."""
    errs = []
    T = stack.shape[0]
    srt = np.sort(stack, axis=1)
    clash = (srt[:, 1:] == srt[:, :-1]).any(axis=1)
    if clash.any():
        errs.append(f"vehicles share a cell (Eq. 14) at t = {_fmt(np.flatnonzero(clash))}")
    if check_segments and T > 1:
        # closest approach of every pair of simultaneous moves: swaps, diagonal crossings and side
        # entries into a just-vacated cell meet mid-step although no cell is shared
        xy = grid.unflat(stack)                              # (T, N_u, 2)
        close = np.zeros(T - 1, dtype=bool)
        nu = xy.shape[1]
        for a in range(nu):
            for b in range(a + 1, nu):
                d = closest_approach(xy[:-1, a], xy[1:, a], xy[:-1, b], xy[1:, b])
                close |= d < MIN_SEPARATION_CELLS - 1e-9
        if close.any():
            errs.append(f"vehicles come closer than {MIN_SEPARATION_CELLS:g} cell (swap, crossing or side "
                        f"entry) on the move into t = {_fmt(np.flatnonzero(close) + 1)}")
    return errs


def _payoff_errors(plan: Plan, grid, T: int) -> list[str]:
    """The reported payoff, ideal payoff and efficiency against a recomputation (Eq. 8, 10)."""
    from missionplan.objective import payoff_model

    errs = []
    payoff = payoff_model.payoff_of_paths(grid, [vp.cells for vp in plan.vehicles])
    if not np.isclose(plan.payoff, payoff, rtol=PAYOFF_RTOL, atol=1e-12):
        errs.append(f"payoff: reported {plan.payoff:.9g}, recomputed {payoff:.9g} (Eq. 8)")
    ideal = payoff_model.ideal_payoff(grid, T, len(plan.vehicles))
    if not np.isclose(plan.ideal_payoff, ideal, rtol=PAYOFF_RTOL, atol=1e-12):
        errs.append(f"ideal_payoff: reported {plan.ideal_payoff:.9g}, recomputed {ideal:.9g} (Eq. 10)")
    if ideal > 0 and not np.isclose(plan.efficiency, plan.payoff / plan.ideal_payoff, rtol=PAYOFF_RTOL):
        errs.append(f"efficiency: reported {plan.efficiency:.9g}, payoff / ideal_payoff is "
                    f"{plan.payoff / plan.ideal_payoff:.9g}")
    return errs
