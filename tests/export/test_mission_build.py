"""Plan -> missions (issue 4): structure, cells, timing, synchronised arrival, limits, fences."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from helpers.mission_helpers import walk_plan
from missionplan.core.errors import InputError
from missionplan.export import timing as tm
from missionplan.export.build import MissionBuilder, MissionOptions, build_missions
from missionplan.export.fence import footprint_distance, sample_polyline
from missionplan.world.geodesy import GEOD, LocalFrame
from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_DELAY, CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, CMD_NAV_LAND, CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_UNLIM, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT
from missionplan.core.scenario import load_scenario

STEPS = 160


@pytest.fixture(scope="module")
def sc1(request):
    from conftest import MISSIONS
    return load_scenario(MISSIONS / "paper-scenario-1.toml")


@pytest.fixture(scope="module")
def sc2():
    from conftest import MISSIONS
    return load_scenario(MISSIONS / "paper-scenario-2.toml")


@pytest.fixture(scope="module")
def plan1(sc1):
    return walk_plan(sc1, steps=STEPS, seed=3)


def search_waypoints(vm):
    first, last = vm.search_seq
    return [s for s in range(first, last + 1) if vm.mission[s].command in (CMD_NAV_WAYPOINT, CMD_NAV_LOITER_TIME)
            and (vm.mission[s].x or vm.mission[s].y)]


def fly(vm, frame):
    """Fly the mission's search legs at the speeds its DO_CHANGE_SPEED items command (geodesic lengths).

    Returns {seq: time after the search start} for every search waypoint; the
    search starts on leaving the first one.
    """
    first, last = vm.search_seq
    speed = None
    for it in vm.mission[:first]:
        if it.command == CMD_DO_CHANGE_SPEED:
            speed = it.param2
    t = 0.0
    times = {}
    prev = None
    for s in range(first, last + 1):
        it = vm.mission[s]
        if it.command == CMD_DO_CHANGE_SPEED:
            speed = it.param2
            continue
        if not (it.x or it.y):
            times[s] = t
            continue
        if prev is not None:
            _, _, d = GEOD.inv(prev.lon, prev.lat, it.lon, it.lat)
            t += d / speed
        times[s] = t
        prev = it
    return times


def test_structure_home_takeoff_hold_search_finish(sc1, plan1):
    ms = build_missions(plan1, sc1)
    frame = LocalFrame(sc1.area.origin)
    H = sc1.flight.altitude_m
    for vm, vp, spec in zip(ms, plan1.vehicles, sc1.vehicles):
        home, take = vm.mission[0], vm.mission[1]
        assert home.command == CMD_NAV_WAYPOINT and home.frame == FRAME_GLOBAL
        assert home.z == sc1.area.origin.alt_amsl_m
        hx, hy = frame.from_int(home.x, home.y)
        assert np.hypot(hx - spec.start_m[0], hy - spec.start_m[1]) < 0.02
        assert take.command == CMD_NAV_TAKEOFF and take.frame == FRAME_GLOBAL_RELATIVE_ALT_INT and take.z == H
        first, last = vm.search_seq
        assert vm.mission[first].command == CMD_NAV_LOITER_TIME and vm.mission[first].param1 >= 10
        assert vm.mission[first].param1 == int(vm.mission[first].param1)  # ArduPilot keeps whole seconds
        assert vm.mission[last + 1].command == CMD_NAV_LAND and last + 2 == len(vm.mission)
        assert len(vm.timeline_s) == len(vm.mission) and vm.timeline_s[first] == 0.0
        # all positioned search items fly at H relative
        assert all(vm.mission[s].z == H and vm.mission[s].frame == FRAME_GLOBAL_RELATIVE_ALT_INT
                   for s in search_waypoints(vm))
        assert vm.fence and vm.rally and vm.vehicle_type == "copter"


def test_every_waypoint_inside_its_cell_and_every_turn_kept(sc1, plan1):
    frame = LocalFrame(sc1.area.origin)
    for vm, vp in zip(build_missions(plan1, sc1), plan1.vehicles):
        seqs = search_waypoints(vm)
        x, y = frame.from_int([vm.mission[s].x for s in seqs], [vm.mission[s].y for s in seqs])
        cells = np.floor(np.column_stack([x, y]) / sc1.area.cell_size_m).astype(int)
        legs = tm.merge_legs(vp.cells, sc1.area.cell_size_m)
        assert np.array_equal(cells, legs.cells)
        # within a cell means within 1 cm of its centre here (no rounding beyond int 1e7)
        centres = sc1.area.cell_centre_m(cells)
        assert np.max(np.hypot(x - centres[:, 0], y - centres[:, 1])) < 0.02
        # every turn of the plan is a waypoint, no collinear interior waypoint remains
        d = np.diff(vp.cells, axis=0)
        turns = np.flatnonzero(np.any(d[1:] != d[:-1], axis=1)) + 1
        assert np.array_equal(legs.index[1:-1], turns)
        assert cells[0].tolist() == vp.cells[0].tolist() and cells[-1].tolist() == vp.cells[-1].tolist()


def test_per_step_timing_keeps_every_step(sc1, plan1):
    frame = LocalFrame(sc1.area.origin)
    step = sc1.step_s
    for vm, vp in zip(build_missions(plan1, sc1), plan1.vehicles):
        legs = tm.merge_legs(vp.cells, sc1.area.cell_size_m)
        flown = fly(vm, frame)
        seqs = search_waypoints(vm)
        planned = legs.index * step
        got = np.array([flown[s] for s in seqs])
        assert np.max(np.abs(got - planned)) < 0.05  # geodesic vs plane metres, speeds rounded to 1 mm/s
        assert np.allclose([vm.timeline_s[s] for s in seqs], planned)
        speeds = {round(it.param2, 3) for it in vm.mission[vm.search_seq[0]:] if it.command == CMD_DO_CHANGE_SPEED}
        assert speeds <= {10.0, 14.142}
        assert vm.timeline_s[vm.search_seq[1]] == pytest.approx((STEPS - 1) * step)


def test_arrival_timing_one_speed_exact_duration(sc1, plan1):
    frame = LocalFrame(sc1.area.origin)
    ms = build_missions(plan1, sc1, MissionOptions(timing="arrival"))
    for vm in ms:
        first, last = vm.search_seq
        changes = [it for it in vm.mission[first:] if it.command == CMD_DO_CHANGE_SPEED]
        assert len(changes) == 1
        assert fly(vm, frame)[last] == pytest.approx((STEPS - 1) * sc1.step_s, abs=0.5)
        assert vm.meta["speed_changes"] == 1


@pytest.mark.parametrize("timing", ["per-step", "arrival"])
def test_predicted_arrivals_agree_within_one_control_period(sc1, plan1, timing):
    # homes far apart and at different distances from their start cells: the holds absorb it
    frame = LocalFrame(sc1.area.origin)
    homes = {}
    for k, (vp, dist) in enumerate(zip(plan1.vehicles, (0.0, 400.0, 900.0))):
        c = sc1.area.cell_centre_m(vp.cells[0])
        lat, lon = frame.to_geodetic(max(c[0] - dist, 0.0), c[1])
        homes[vp.id] = (float(lat), float(lon), sc1.area.origin.alt_amsl_m)
    b = MissionBuilder(MissionOptions(timing=timing, homes=homes)).build(plan1, sc1)
    holds = [vm.meta["hold_s"] for vm in b.missions_]
    assert max(holds) - min(holds) > 30  # the hold really compensates
    starts = [vm.meta["search_start_mission_s"] for vm in b.missions_]
    arrivals = [vm.meta["arrival_mission_s"] for vm in b.missions_]
    assert max(starts) - min(starts) < 1.0
    assert max(arrivals) - min(arrivals) <= sc1.step_s
    assert b.arrival_spread_s_ == pytest.approx(max(arrivals) - min(arrivals))


def test_start_at_uses_nav_delay(sc1, plan1):
    ms = build_missions(plan1, sc1, MissionOptions(start_at="09:30:15"))
    held = build_missions(plan1, sc1)
    for vm, vh in zip(ms, held):
        first = vm.search_seq[0]
        it = vm.mission[first]
        assert it.command == CMD_NAV_DELAY and it.params == (-1.0, 9.0, 30.0, 15.0)
        prev = vm.mission[first - 1]  # the vehicle waits at its start cell: where the hold would loiter
        start = vh.mission[vh.search_seq[0]]
        assert prev.command == CMD_NAV_WAYPOINT and (prev.x, prev.y, prev.z) == (start.x, start.y, start.z)
        assert vm.timeline_s[first] == 0.0 and vm.timeline_s[1] is None
        assert vm.meta["search_start_utc"] == "09:30:15" and vm.meta["arrival_mission_s"] is None
    with pytest.raises(InputError, match="--start-at"):
        MissionOptions(start_at="9:30")


def test_amsl_frame_when_homes_differ_in_elevation(sc1, plan1):
    frame = LocalFrame(sc1.area.origin)
    homes = {}
    for vp, dz in zip(plan1.vehicles, (0.0, 12.5, -3.0)):
        c = sc1.area.cell_centre_m(vp.cells[0])
        lat, lon = frame.to_geodetic(c[0], c[1])
        homes[vp.id] = (float(lat), float(lon), sc1.area.origin.alt_amsl_m + dz)
    ms = build_missions(plan1, sc1, MissionOptions(homes=homes))
    target = sc1.area.origin.alt_amsl_m + sc1.flight.altitude_m
    for vm, dz in zip(ms, (0.0, 12.5, -3.0)):
        assert vm.mission[0].z == sc1.area.origin.alt_amsl_m + dz
        pos = [it for it in vm.mission[1:] if it.command in (CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, CMD_NAV_LOITER_TIME)]
        assert all(it.frame == FRAME_GLOBAL_INT and it.z == target for it in pos)
        assert vm.rally[0].z == pytest.approx(sc1.flight.altitude_m - dz)  # rally points are relative to home


@pytest.mark.parametrize("finish,cmd", [("land", CMD_NAV_LAND), ("loiter", CMD_NAV_LOITER_UNLIM),
                                        ("rtl", CMD_NAV_RETURN_TO_LAUNCH)])
def test_finish(sc1, plan1, finish, cmd):
    vm = build_missions(plan1, sc1, MissionOptions(finish=finish))[0]
    assert vm.mission[-1].command == cmd and vm.search_seq[1] == len(vm.mission) - 2
    if finish != "rtl":
        assert (vm.mission[-1].x, vm.mission[-1].y) == (vm.mission[-2].x, vm.mission[-2].y)


def test_refuses_unflyable_plan(sc1, plan1):
    with pytest.raises(InputError, match="flyable") as err:
        build_missions(replace(plan1, flyable=False, method="ideal"), sc1, plan_path="p.json")
    assert str(err.value).startswith("p.json: flyable: ")


def test_refuses_over_max_items(sc1, plan1):
    n = max(len(vm.mission) for vm in build_missions(plan1, sc1))
    build_missions(plan1, sc1, MissionOptions(max_items=n))
    with pytest.raises(InputError, match=rf"needs {n} items .*--max-items {n - 1}"):
        build_missions(plan1, sc1, MissionOptions(max_items=n - 1), plan_path="p.json")


def test_refuses_too_fast_and_says_what_works(sc1, plan1):
    with pytest.raises(InputError, match=r"14\.14 m/s .* --max-speed 12 m/s") as err:
        build_missions(plan1, sc1, MissionOptions(max_speed_m_s=12.0))
    msg = str(err.value)
    need = float(msg.split("use --timing arrival (needs ")[1].split(" m/s")[0])
    assert need < 12.0
    build_missions(plan1, sc1, MissionOptions(max_speed_m_s=12.0, timing="arrival"))  # the advice works
    slow = float(msg.split("flight.speed_m_s <= ")[1].split(" m/s")[0])
    build_missions(plan1, replace(sc1, flight=replace(sc1.flight, speed_m_s=slow)), MissionOptions(max_speed_m_s=12.0))


def test_refuses_jump_naming_the_cell(sc1, plan1):
    vp = plan1.vehicles[1]
    cells = vp.cells.copy()
    cells[7] = cells[6] + [3, 0]
    bad = replace(plan1, vehicles=(plan1.vehicles[0], replace(vp, cells=cells), plan1.vehicles[2]))
    with pytest.raises(InputError, match=r"vehicles\[1\]\.cells: cells\[6\] -> cells\[7\]"):
        build_missions(bad, sc1)


def test_turn_load_reported_for_45_degree_turns(sc1, plan1):
    vm = build_missions(plan1, sc1)[0]
    # a 45-deg turn between a 1-cell orthogonal leg and a diagonal one at 14.14 m/s:
    # radius 25 m / tan(22.5 deg) = 60.36 m, a = 200 / 60.36 = 3.31 m/s^2
    legs = tm.merge_legs(np.array([[0, 0], [1, 0], [2, 1], [3, 2]]), 50.0)
    load = tm.turn_load(legs, tm.per_step_speeds(legs, 5.0))
    assert load.min_radius_m == pytest.approx(25 / math.tan(math.radians(22.5)))
    assert load.max_lateral_accel_m_s2 == pytest.approx(200.0 / load.min_radius_m)
    assert 0 < vm.meta["max_lateral_accel_m_s2"] <= load.max_lateral_accel_m_s2 + 1e-3
    with pytest.raises(InputError, match="lateral acceleration"):
        build_missions(plan1, replace(sc1, flight=replace(sc1.flight, speed_m_s=30.0)),
                       MissionOptions(max_speed_m_s=60.0, timing="arrival"))


def test_corner_compensation(sc1, plan1):
    base = build_missions(plan1, sc1)[0]
    comp = build_missions(plan1, sc1, MissionOptions(corner_loss_s=None))[0]
    # the plan's clock is unchanged: the same waypoints at the same times
    assert [comp.timeline_s[s] for s in search_waypoints(comp)] == [base.timeline_s[s] for s in search_waypoints(base)]
    # under the fitted ArduCopter corner model plain per-step speeds run late (every speed-up after a
    # corner costs time); the compensated speeds keep the end cell on time within the speed limit
    planned = (STEPS - 1) * sc1.step_s
    assert base.meta["predicted_lateness_end_s"] > 2 * sc1.step_s
    assert abs(comp.meta["predicted_lateness_end_s"]) < sc1.step_s
    assert comp.meta["predicted_lateness_max_s"] < base.meta["predicted_lateness_max_s"] / 3
    assert comp.meta["leg_speed_max_m_s"] <= 15.0
    # the recurrence itself: replaying the model over the compensated speeds lands on the plan's clock
    legs = tm.merge_legs(plan1.vehicles[0].cells, sc1.area.cell_size_m)
    v0 = tm.per_step_speeds(legs, sc1.step_s)
    v1 = tm.compensate_corners(legs, v0, tm.ARDUCOPTER_TUNED, 10.0, 0.0, 40.0, "per-step")
    flown = tm.flown_times(legs, v1, tm.ARDUCOPTER_TUNED, 10.0)
    assert np.max(np.abs(flown - legs.index * sc1.step_s)) < 2.0
    # a constant loss per turn: each leg ending at a turn is flown that much faster
    v2 = tm.compensate_corners(legs, v0, tm.constant_turn_model(0.5), 10.0, 0.0, 40.0, "per-step")
    assert np.allclose(legs.length_m[:-1] / v2[:-1], legs.length_m[:-1] / v0[:-1] - 0.5)
    assert v2[-1] == pytest.approx(v0[-1])
    # arrival timing: one speed, predicted to arrive on time
    va = tm.compensate_corners(legs, tm.leg_speeds(legs, "arrival", STEPS, sc1.step_s), tm.ARDUCOPTER_TUNED, 10.0,
                               0.0, 40.0, "arrival")
    assert np.ptp(va) == 0
    assert tm.flown_times(legs, va, tm.ARDUCOPTER_TUNED, 10.0)[-1] == pytest.approx(planned, abs=0.05)


def test_fence_contains_path_and_excludes_tall_buildings(sc1, plan1):
    b = MissionBuilder().build(plan1, sc1)
    frame = b.frame_
    vm = b.missions_[0]
    inc = [it for it in vm.fence if it.command == CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION]
    assert len(inc) == 4 and all(it.param1 == 4 for it in inc)
    x, y = frame.from_int([it.x for it in inc], [it.y for it in inc])
    w, h = sc1.area.extent_m
    assert np.allclose(sorted(set(np.round(x))), [-50, w + 50], atol=0.05)
    assert np.allclose(sorted(set(np.round(y))), [-50, h + 50], atol=0.05)
    tall = [i for i, bd in enumerate(sc1.buildings) if sc1.tall(bd)]
    zoned = {z.building for z in b.zones_ if not z.inclusion}
    warned = {i for i in tall if any(f"building[{i}]" in w and "no exclusion zone" in w for w in b.warnings_)}
    assert zoned | warned == set(tall) and not zoned & warned
    # no flown path point lies in any exclusion zone
    for vm2, vp in zip(b.missions_, plan1.vehicles):
        pts = sample_polyline(sc1.area.cell_centre_m(vp.cells))
        for z in b.zones_:
            if z.inclusion:
                continue
            bd = sc1.buildings[z.building]
            assert footprint_distance(bd, pts[:, 0], pts[:, 1]).min() > z.margin_m
    # one circle item per zoned cylinder, four vertices (param1 = 4) per zoned cuboid
    n_circ = sum(it.command == CMD_NAV_FENCE_CIRCLE_EXCLUSION for it in vm.fence)
    verts = [it for it in vm.fence if it.command == CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION]
    assert n_circ == sum(sc1.buildings[i].shape == "cylinder" for i in zoned)
    assert len(verts) == 4 * sum(sc1.buildings[i].shape == "cuboid" for i in zoned)
    assert all(it.param1 == 4 for it in verts)
    # rally point: the vehicle's end cell
    end = vm.mission[vm.search_seq[1]]
    assert (vm.rally[0].x, vm.rally[0].y) == (end.x, end.y)


def test_plane(sc1, plan1):
    vm = build_missions(plan1, sc1, MissionOptions(vehicle_type="plane"))[0]
    assert vm.vehicle_type == "plane" and vm.mission[1].param1 == 15.0
    assert all(it.param1 == 0.0 for it in vm.mission if it.command == CMD_DO_CHANGE_SPEED)  # airspeed
    slow = replace(sc1, flight=replace(sc1.flight, speed_m_s=6.0))
    with pytest.raises(InputError, match="minimum 10"):
        build_missions(plan1, slow, MissionOptions(vehicle_type="plane"))


def test_scenario_without_end_cells(sc2):
    plan = walk_plan(sc2, steps=80, seed=5)
    ms = build_missions(plan, sc2, MissionOptions(timing="arrival", finish="loiter"))
    assert [vm.vehicle_id for vm in ms] == [1, 2, 3]
    assert all(vm.timeline_s[-1] is None for vm in ms)  # an unlimited loiter never completes


def test_min_separation_finds_crossing_diagonals():
    # two vehicles swap corners of a 2x2 block at the same time: distinct cells at every step, yet they meet
    a = np.array([[0.0, 0.0], [50.0, 50.0], [100.0, 100.0]])
    b = np.array([[100.0, 0.0], [50.0, 50.0], [0.0, 100.0]])
    c = np.array([[0.0, 300.0], [100.0, 300.0]])
    t = np.array([0.0, 5.0, 10.0])
    d, when, pair = tm.min_separation([a, b, c], [t, t, np.array([0.0, 10.0])])
    assert d == pytest.approx(0.0) and when == pytest.approx(5.0) and pair == (0, 1)
    d2, _, _ = tm.min_separation([a, c], [t, np.array([0.0, 10.0])])
    assert d2 == pytest.approx(200.0)


def test_builder_reports_separation(sc1, plan1):
    b = MissionBuilder().build(plan1, sc1)
    assert 0 < b.min_separation_m_ < math.inf


def test_unsafe_segments_through_a_thin_building_and_crossing_diagonals_are_named():
    from missionplan.core.plan import Plan, VehiclePath, headings_from_cells
    from missionplan.core.scenario import parse_scenario

    doc = {"name": "thin", "area": {"origin": {"lat": -35.36, "lon": 149.16, "alt_amsl_m": 500.0},
                                    "cell_size_m": 50.0, "cells": [10, 10]},
           "target": {"map": "inline"}, "sensor": {"detection_probability": 0.9, "fov_radius_m": 50.0},
           "flight": {"altitude_m": 100.0, "steps": 6, "speed_m_s": 10.0},
           # a wall 10 m thick along the anti-diagonal through (250, 250): the centres (225, 225) and
           # (275, 275) lie outside it, the diagonal move between them crosses it
           "buildings": [{"shape": "cuboid", "center_m": [250.0, 250.0], "size_m": [80.0, 10.0], "yaw_deg": 135.0,
                          "height_m": 150.0}],
           "vehicles": [{"id": 1, "start_m": [125.0, 125.0]}, {"id": 2, "start_m": [475.0, 225.0]},
                        {"id": 3, "start_m": [475.0, 125.0]}]}
    sc = parse_scenario(doc, target=np.ones((10, 10)))
    p1 = np.array([[2, 2], [3, 3], [4, 4], [5, 5], [6, 6], [7, 7]])  # step 3 -> 4 crosses the wall
    p2 = np.array([[9, 4], [9, 5], [9, 6], [9, 7], [9, 8], [9, 9]])
    p3 = np.array([[9, 2], [8, 3], [7, 4], [6, 5], [5, 6], [4, 7]])  # crosses p1's step 4 -> 5 at its midpoint
    plan = Plan("thin", "hand", 6, tuple(VehiclePath(i + 1, c, headings_from_cells(c)) for i, c in
                                          enumerate((p1, p2, p3))), 0.1, 0.2, 0.5, 0.0)
    b = MissionBuilder().build(plan, sc)
    wall = [w for w in b.warnings_ if "building[0]" in w]
    assert len(wall) == 1 and wall[0].startswith("UNSAFE: vehicle 1 between steps 3 and 4 ([4, 4] -> [5, 5])")
    assert not [z for z in b.zones_ if not z.inclusion]  # no exclusion zone the planned path would breach
    meet = [w for w in b.warnings_ if "come within" in w]
    assert len(meet) == 1 and meet[0].startswith("UNSAFE: vehicles 1 and 3 come within 0.0 m")
    assert "17.5 s into the search" in meet[0] and b.min_separation_m_ < 1e-6
    with pytest.raises(InputError, match=r"--strict: UNSAFE: vehicle 1 between steps 3 and 4 .*\(and 1 more\)"):
        MissionBuilder(MissionOptions(strict=True)).build(plan, sc)
