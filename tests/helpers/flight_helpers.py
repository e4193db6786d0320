"""Small flyable scenarios, plans and synthetic tracks for the fly/monitor/report tests.

``small_case()`` gives a 12 x 12 grid of 50 m cells with two vehicles flying
chamfered loops in disjoint rows (valid lattice paths: 8-neighbour moves,
turns of 45 deg, no shared cell), T = 30 steps of 5 s, at 30 m altitude, and
its missions built by the exporter (:func:`missionplan.export.build.build_missions`).
``synthetic_track`` flies a mission's schedule exactly (optionally stretched
in time) as the monitor would record it.
"""

from __future__ import annotations

import numpy as np

from missionplan.world.geodesy import LocalFrame
from missionplan.world.grid import Grid
from missionplan.core.plan import MOVES, Plan, VehiclePath, headings_from_cells
from missionplan.core.scenario import parse_scenario

from sitl.gcs.report import Track
from sitl.gcs.schedule import SearchSchedule

LOOP = [0] * 6 + [1] + [2] * 2 + [3] + [4] * 6 + [5] + [6] * 2 + [7]


def loop_cells(start: tuple[int, int], steps: int) -> np.ndarray:
    """A chamfered rectangle walked from ``start`` heading east: ``steps`` cells."""
    heads = (LOOP * (steps // len(LOOP) + 1))[: steps - 1]
    moves = MOVES[np.array(heads)]
    return np.vstack([[start], np.asarray(start) + np.cumsum(moves, axis=0)])


def small_scenario(steps: int = 30, altitude_m: float = 30.0, n_vehicles: int = 2, cells: int = 12):
    """Scenario (in memory) and the loop paths of its vehicles."""
    starts = [(1, 1), (1, 7), (1, 13)][:n_vehicles]
    paths = [loop_cells(s, steps) for s in starts]
    ly = max(cells, 6 * n_vehicles)
    x, y = np.meshgrid(np.arange(cells), np.arange(ly), indexing="ij")
    target = np.exp(-((x - 5.0) ** 2 + (y - ly / 2.0) ** 2) / 18.0) + 0.01
    data = {
        "name": "fly-test", "seed": 1,
        "area": {"origin": {"lat": -35.363261, "lon": 149.165230, "alt_amsl_m": 584.0},
                 "cell_size_m": 50.0, "cells": [cells, ly]},
        "target": {"map": "in-memory.npy"},
        "sensor": {"detection_probability": 0.95, "fov_radius_m": 50.0},
        "flight": {"altitude_m": altitude_m, "steps": steps, "speed_m_s": 10.0},
        "vehicles": [{"id": i + 1, "start_m": [(p[0][0] + 0.5) * 50.0, (p[0][1] + 0.5) * 50.0],
                      "end_m": [(p[-1][0] + 0.5) * 50.0, (p[-1][1] + 0.5) * 50.0]} for i, p in enumerate(paths)],
    }
    scen = parse_scenario(data, base_dir=".", target=target)
    return scen, paths


def small_case(steps: int = 30, altitude_m: float = 30.0, n_vehicles: int = 2, **mission_options):
    """(scenario, plan, missions by id) for a small flight."""
    from missionplan.objective.flown import payoff_of_cells
    from missionplan.export.build import MissionOptions, build_missions

    scen, paths = small_scenario(steps, altitude_m, n_vehicles)
    vehicles = tuple(VehiclePath(i + 1, p, headings_from_cells(p)) for i, p in enumerate(paths))
    payoff = payoff_of_cells(Grid.from_scenario(scen), paths)
    plan = Plan(scen.name, "test-loop", steps, vehicles, payoff, payoff, 1.0, 0.0)
    opts = MissionOptions(**{"sync_margin_s": 2.0, "fence_margin_m": 50.0, **mission_options})
    missions = {vm.vehicle_id: vm for vm in build_missions(plan, scen, opts)}
    return scen, plan, missions


def synthetic_track(vm, scen, t0: float = 100.0, stretch: float = 1.0, rate_hz: float = 10.0,
                    xte_m: float = 0.0, lost_after_s: float | None = None) -> Track:
    """A track flying ``vm``'s search on the plan's clock (``stretch`` > 1: slower by that factor)."""
    frame = LocalFrame(scen.area.origin)
    sc = SearchSchedule.from_mission(vm, frame)
    t = np.arange(t0 - 5.0, t0 + sc.t_s[-1] * stretch + 5.0, 1.0 / rate_hz)
    tau = np.clip((t - t0) / stretch, sc.t_s[0] - 1.0, sc.t_s[-1] + 1.0)
    xy = sc.planned_position(tau)
    if xte_m:
        xy = xy + np.array([0.0, xte_m])
    # MISSION_CURRENT: the waypoint being flown to; reached at each waypoint's (stretched) time
    j = np.searchsorted(sc.t_s, tau, side="right")
    cur = np.where(j < len(sc.seqs), sc.seqs[np.clip(j, 0, len(sc.seqs) - 1)], sc.seqs[-1] + 1)
    reached_t = t0 + sc.t_s * stretch
    reached = np.column_stack([reached_t, sc.seqs])
    changes = np.flatnonzero(np.diff(np.concatenate([[-1], cur])) != 0)
    current = np.column_stack([t[changes], cur[changes]])
    lost = None
    if lost_after_s is not None:
        keep = t <= t0 + lost_after_s
        t, xy, cur = t[keep], xy[keep], cur[keep]
        reached = reached[reached[:, 0] <= t0 + lost_after_s]
        current = current[current[:, 0] <= t0 + lost_after_s]
        lost = float(t0 + lost_after_s)
    lat, lon = frame.to_geodetic(xy[:, 0], xy[:, 1])
    return Track(vm.vehicle_id, t, np.asarray(lat), np.asarray(lon), np.full(len(t), 30.0),
                 cur.astype(np.int64), reached, current, lost)


def write_small_mission_set(tmp_path, steps: int = 30, altitude_m: float = 30.0, n_vehicles: int = 2,
                            **mission_options):
    """Scenario TOML + map on disk, the loop plan, and its exported mission set directory; returns the dir."""
    from missionplan.objective.flown import payoff_of_cells
    from missionplan.export.build import MissionOptions
    from missionplan.export.missionset import export_mission_set
    from missionplan.core.scenario import load_scenario

    scen, paths = small_scenario(steps, altitude_m, n_vehicles)
    np.save(tmp_path / "fly-test-map.npy", np.asarray(scen.target))
    lines = ['name = "fly-test"', "seed = 1", "[area]",
             "origin = { lat = -35.363261, lon = 149.165230, alt_amsl_m = 584.0 }",
             "cell_size_m = 50.0", f"cells = {list(scen.area.cells)}", "[target]", 'map = "fly-test-map.npy"',
             "[sensor]", "detection_probability = 0.95", "fov_radius_m = 50.0", "[flight]",
             f"altitude_m = {altitude_m}", f"steps = {steps}", "speed_m_s = 10.0"]
    for v in scen.vehicles:
        lines += ["[[vehicles]]", f"id = {v.id}", f"start_m = {list(v.start_m)}", f"end_m = {list(v.end_m)}"]
    (tmp_path / "fly-test.toml").write_text("\n".join(lines) + "\n")
    scen = load_scenario(tmp_path / "fly-test.toml")
    vehicles = tuple(VehiclePath(i + 1, p, headings_from_cells(p)) for i, p in enumerate(paths))
    payoff = payoff_of_cells(Grid.from_scenario(scen), paths)
    plan = Plan(scen.name, "test-loop", steps, vehicles, payoff, payoff, 1.0, 0.0)
    opts = MissionOptions(**{"sync_margin_s": 2.0, **mission_options})
    out = tmp_path / "missions"
    export_mission_set(plan, scen, out, opts)
    return out


def fleet_for(missions, speedup: float = 50.0, **config):
    """A SimFleet with one vehicle per mission, homed at the mission's home, ephemeral ports."""
    from sitl.vehicle import SimFleet, VehicleConfig

    cfgs = [VehicleConfig(sysid=vm.vehicle_id, home=(vm.home.lat, vm.home.lon, vm.home.z), **config)
            for vm in missions]
    return SimFleet(cfgs, base_port=0, speedup=speedup, seed=1)
