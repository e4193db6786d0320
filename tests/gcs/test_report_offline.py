"""Flight report from synthetic tracks: every measure against hand-derived values (no network)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers.flight_helpers import small_case, synthetic_track
from sitl.gcs.report import Track, build_report


@pytest.fixture(scope="module")
def case():
    return small_case()


def test_exact_flight_matches_the_plan(case):
    scen, plan, ms = case
    tracks = {vid: synthetic_track(vm, scen) for vid, vm in ms.items()}
    r = build_report(plan, scen, ms, tracks)
    assert r.completed and r.verified
    assert r.payoff_ratio_clock == pytest.approx(1.0, abs=1e-12)
    assert r.payoff_ratio_path == pytest.approx(1.0, abs=1e-12)
    assert r.arrival_spread_s == pytest.approx(0.0, abs=1e-6)
    assert r.max_lateness_s == pytest.approx(0.0, abs=1e-6)
    for v in r.vehicles:
        assert v.cross_track_max_m < 0.05
        assert v.arrival_lateness_s == pytest.approx(0.0, abs=1e-6)
        assert np.array_equal(v.flown_cells, plan.vehicle(v.vehicle_id).cells)
    # loops 6 rows apart: 300 m planned; the flown track is the planned one
    assert r.min_separation_planned_m == pytest.approx(300.0, abs=1e-6)
    assert r.min_separation_flown_m == pytest.approx(300.0, abs=0.1)


def test_slow_flight_is_late_and_loses_looks_on_the_clock(case):
    scen, plan, ms = case
    tracks = {vid: synthetic_track(vm, scen, stretch=1.2) for vid, vm in ms.items()}
    r = build_report(plan, scen, ms, tracks)
    duration = plan.steps * scen.step_s - scen.step_s  # 145 s
    for v in r.vehicles:
        assert v.arrival_lateness_s == pytest.approx(0.2 * duration, abs=0.2)
        assert v.final_lateness_s == pytest.approx(0.2 * duration, abs=1.5)
        # lateness grows linearly: at search time t it is t * (1 - 1/1.2)
        mid = len(v.lateness_t_s) // 2
        assert v.lateness_s[mid] == pytest.approx(v.lateness_t_s[mid] * (1 - 1 / 1.2), abs=0.3)
    assert r.payoff_ratio_clock < 1 - 1e-3  # the looks of the last ~5 steps are missing on the clock
    assert r.payoff_ratio_path == pytest.approx(1.0, abs=1e-12)  # the path itself was flown
    assert r.arrival_spread_s == pytest.approx(0.0, abs=1e-6)


def test_arrival_spread_and_cross_track(case):
    scen, plan, ms = case
    tracks = {1: synthetic_track(ms[1], scen, xte_m=4.0), 2: synthetic_track(ms[2], scen, t0=103.0)}
    r = build_report(plan, scen, ms, tracks)
    # (vehicle 1 flies 4 m north of its path: on its last leg, northward, that is 0.4 s ahead)
    assert r.arrival_spread_s == pytest.approx(3.4, abs=1e-6)
    # the fleet's clock starts at the median start: the two are 1.5 s either side of it
    assert sorted(v.arrival_lateness_s for v in r.vehicles) == pytest.approx([-1.9, 1.5], abs=1e-6)
    assert sorted(v.arrival_reached_s - r.search_start_s for v in r.vehicles) == pytest.approx([143.5, 146.5])
    v1 = r.vehicle(1)
    assert v1.cross_track_median_m == pytest.approx(4.0, abs=0.05)


def test_lost_vehicle(case):
    scen, plan, ms = case
    tracks = {1: synthetic_track(ms[1], scen), 2: synthetic_track(ms[2], scen, lost_after_s=62.0)}
    r = build_report(plan, scen, ms, tracks)
    assert not r.completed
    assert r.vehicle(2).lost and not r.vehicle(1).lost
    assert r.arrival_spread_s is None
    assert r.flown_payoff_clock < r.planned_payoff
    # vehicle 2 looked at t = 0..60 s only (lost at 62 s): 13 looks on the clock
    assert len(r.vehicle(2).flown_cells) == 13


def test_single_slot_reached_semantics():
    tr = Track(1, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64),
               reached=np.array([[10.0, 5]]), current=np.array([[0.0, 3], [12.0, 7], [20.0, 9]]))
    done = tr.done_times(10)
    assert done[:3].tolist() == [0.0, 0.0, 0.0]  # MISSION_CURRENT 3 at t=0: 0..2 done
    assert done[3:6].tolist() == [10.0, 10.0, 10.0]  # REACHED 5 (single slot) completes 3, 4, 5
    assert done[6] == 12.0  # MISSION_CURRENT 7 at t=12 completes 6
    assert done[7] == 20.0 and done[8] == 20.0
    assert done[9] == np.inf


def test_fence_and_nofly_incursions(case):
    scen, plan, ms = case
    tr = synthetic_track(ms[1], scen)
    # push the middle of the flight 2 km north: outside the inclusion fence
    from missionplan.world.geodesy import LocalFrame

    fr = LocalFrame(scen.area.origin)
    xy = tr.xy(fr)
    mid = (tr.t_s > 150) & (tr.t_s < 170)
    xy[mid, 1] += 2000.0
    lat, lon = fr.to_geodetic(xy[:, 0], xy[:, 1])
    bad = Track(1, tr.t_s, lat, lon, tr.alt_m, tr.current_seq, tr.reached, tr.current)
    r = build_report(plan, scen, ms, {1: bad, 2: synthetic_track(ms[2], scen)})
    assert ms[1].fence, "the exporter builds a fence"
    assert r.vehicle(1).fence_incursions == 1
    assert r.vehicle(1).fence_incursion_s == pytest.approx(20.0, abs=0.3)
    assert r.vehicle(2).fence_incursions == 0


def test_json_and_figures(case, tmp_path):
    scen, plan, ms = case
    from sitl.gcs.report_figures import write_report_figures

    tracks = {vid: synthetic_track(vm, scen, stretch=1.05) for vid, vm in ms.items()}
    r = build_report(plan, scen, ms, tracks, timekeeping="none", uploads={1: {"ok": True}})
    path = r.save(tmp_path / "report.json")
    doc = json.loads(path.read_text())
    assert doc["format"] == "missionplan-flight-report"
    assert doc["summary"]["payoff_ratio_path"] == 1.0
    assert doc["vehicles"][0]["upload"] == {"ok": True}
    assert len(doc["vehicles"][0]["lateness"]["t_s"]) == len(doc["vehicles"][0]["lateness"]["late_s"]) > 100
    pngs = write_report_figures(r, scen, path)
    assert [p.name for p in pngs] == ["report-tracks.png", "report-lateness.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
