"""``missionplan fly`` against the simulated autopilot on real UDP sockets: small, sped-up flights."""

from __future__ import annotations

import json

import pytest

from helpers.flight_helpers import fleet_for, small_case, write_small_mission_set
from missionplan.cli.main import main
from missionplan.world.geodesy import LocalFrame
from missionplan.export.missionset import load_mission_set
from missionplan.flight.fly import FlyOptions, fly_missions
from sitl.gcs.monitor import tracks_from_tlog
from sitl.gcs.report import build_report


def _conns(fleet):
    return {v.sysid: f"udpout:127.0.0.1:{v.port}" for v in fleet.vehicles}


@pytest.mark.timeout(90)
def test_fly_cli_writes_report_figures_and_a_replayable_tlog(tmp_path, capsys):
    mdir = write_small_mission_set(tmp_path, timing="arrival")  # one speed: the time keeper sets the legs
    ms = load_mission_set(mdir)
    report = tmp_path / "out" / "flight.json"
    with fleet_for(ms.vehicles, speedup=50) as fleet:
        argv = ["fly", str(mdir), "--report", str(report), "--no-view"]
        for vid, url in _conns(fleet).items():
            argv += ["--connect", f"{vid}={url}"]
        code = main(argv)
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "arrival spread" in out.out
    doc = json.loads(report.read_text())
    s = doc["summary"]
    assert s["verified"] and s["completed"] and s["vehicles_lost"] == []
    assert all(v["upload"]["verified"] for v in doc["vehicles"])
    assert all(v["upload"]["nav_params"]["WPNAV_RADIUS"] == 1000 for v in doc["vehicles"])
    step_s = doc["step_s"]
    assert s["arrival_spread_s"] < 2.0  # typically 0.1 s
    assert s["lateness_p95_s"] < step_s  # speed time keeping: within a grid step (max ~2-3 s, more on a busy host)
    assert s["max_lateness_s"] < 2 * step_s
    assert s["payoff_ratio_path"] > 0.99
    assert s["payoff_ratio_clock"] > 0.9
    assert (tmp_path / "out" / "flight-tracks.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "flight-lateness.png").stat().st_size > 10_000
    # the tlog (pymavlink format) replays into the same flight
    tlog = report.with_suffix(".tlog")
    scen = ms.load_scenario()
    missions = {vm.vehicle_id: vm for vm in ms.vehicles}
    tracks = tracks_from_tlog(tlog, missions, LocalFrame(scen.area.origin))
    again = build_report(ms.plan, scen, missions, tracks)
    for v in doc["vehicles"]:
        assert again.vehicle(v["id"]).arrival_s == pytest.approx(v["arrival_s"], abs=0.5)
    assert again.flown_payoff_path == pytest.approx(s["flown_payoff_path"], abs=1e-3)


@pytest.mark.timeout(120)
def test_speed_time_keeping_cancels_the_lateness_of_the_corners():
    scen, plan, ms = small_case()
    results = {}
    for mode in ("none", "speed"):
        with fleet_for(ms.values(), speedup=50) as fleet:
            results[mode] = fly_missions(plan, scen, ms, _conns(fleet),
                                         FlyOptions(timekeeping=mode, live_view=False))
    none, speed = results["none"], results["speed"]
    assert none.completed and speed.completed
    assert none.max_lateness_s > scen.step_s  # corners make the plain mission late
    assert speed.max_lateness_s < none.max_lateness_s / 2
    assert speed.lateness_p95_s < scen.step_s
    assert speed.extra["timekeeping_commands"] > 20
    assert abs(speed.vehicle(1).arrival_lateness_s) < abs(none.vehicle(1).arrival_lateness_s) / 2


@pytest.mark.timeout(120)
def test_guided_link_loss_hands_the_vehicle_back_to_its_mission():
    """Losing the link in GUIDED: the vehicle is put back into AUTO at the item it was flying to (when
    the link returns the keeper insists), and it finishes its uploaded mission."""
    import threading
    import time

    scen, plan, ms = small_case()
    with fleet_for(ms.values(), speedup=25) as fleet:
        v2 = fleet.by_sysid(2)

        def outage():
            while not (v2.mode == "GUIDED" and v2.nav.current >= ms[2].search_seq[0] + 4):
                time.sleep(0.005)
            v2.kill()
            time.sleep(2.0)  # 50 s of sim time: the monitor declares it lost
            v2.revive()

        threading.Thread(target=outage, daemon=True).start()
        r = fly_missions(plan, scen, ms, _conns(fleet), FlyOptions(timekeeping="guided", live_view=False))
        mode2 = v2.mode
    # vehicle 1 flew the timed trajectory: on the plan's clock all the way
    from missionplan.objective.flown import payoff_of_cells
    from missionplan.world.grid import Grid

    v1 = r.vehicle(1)
    assert v1.completed and abs(v1.arrival_lateness_s) <= 3.0  # typically 1-2 s
    assert v1.lateness_p95_s < scen.step_s and v1.max_lateness_s < 2 * scen.step_s
    assert v1.payoff_flown_clock >= 0.98 * payoff_of_cells(Grid.from_scenario(scen), [plan.vehicle(1).cells])
    assert r.extra["guided_targets"] > 100
    v = r.vehicle(2)
    assert v.completed and not v.lost  # it came back and finished its mission in AUTO
    assert mode2 in ("AUTO", "LAND")
    assert v.arrival_lateness_s > 20.0  # it held its last target during the outage
