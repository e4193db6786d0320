"""FlightMonitor fed real pymavlink messages by hand: progress, single-slot REACHED, heartbeat loss, tlog replay."""

from __future__ import annotations

import io

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from helpers.flight_helpers import small_case
from missionplan.world.geodesy import LocalFrame
from sitl.gcs.monitor import FlightMonitor, LiveView, tracks_from_tlog
from sitl.gcs.schedule import SearchSchedule


@pytest.fixture(scope="module")
def case():
    return small_case()


def _codec(sysid: int):
    mav = mavlink.MAVLink(None, sysid, 1)
    return mav


def _decoded(mav, msg):
    """Pack with the sender's codec and parse back (real wire bytes, real message objects)."""
    buf = msg.pack(mav)
    rx = mavlink.MAVLink(None, 255, 190)
    return rx.parse_buffer(buf)[0]


def _feed_flight(mon, vm, frame, sysid=1, host0=1000.0, rate=10.0, stretch=1.0, until_s=None):
    """Simulated telemetry of ``vm``'s search on the plan's clock: heartbeats, positions, current, reached."""
    mav = _codec(sysid)
    sc = SearchSchedule.from_mission(vm, frame)
    t0 = 50.0
    end = t0 + sc.t_s[-1] * stretch + 3.0 if until_s is None else until_s
    last_cur = None
    done_j = 0
    for b in np.arange(0.0, end, 1.0 / rate):
        host = host0 + b / rate  # a simulator at speedup 10
        if abs(b - round(b)) < 1e-9:
            mon.handle(_decoded(mav, mav.heartbeat_encode(2, 3, 128 | 1, 3, 4, 3)), sysid, host)
        tau = np.clip((b - t0) / stretch, -10.0, sc.t_s[-1] + 1)
        xy = sc.planned_position(tau) if b >= t0 else sc.xy_m[0]
        lat, lon = frame.to_geodetic(np.array(xy[0]), np.array(xy[1]))
        mon.handle(_decoded(mav, mav.global_position_int_encode(int(b * 1000), int(round(float(lat) * 1e7)),
                                                                 int(round(float(lon) * 1e7)), 614000, 30000,
                                                                 0, 0, 0, 0)), sysid, host)
        j = int(np.searchsorted(sc.t_s, tau, side="right")) if b >= t0 else 0
        while done_j < min(j, len(sc.seqs)):
            # single slot: report only the last of the items finished in this "loop"
            done_j = min(j, len(sc.seqs))
            mon.handle(_decoded(mav, mav.mission_item_reached_encode(int(sc.seqs[done_j - 1]))), sysid, host)
        cur = int(sc.seqs[j]) if j < len(sc.seqs) else int(sc.seqs[-1]) + 1
        if cur != last_cur:
            mon.handle(_decoded(mav, mav.mission_current_encode(cur, len(vm.mission), 2, 0)), sysid, host)
            last_cur = cur
    return host0 + end / rate


def test_progress_lateness_and_search_done(case):
    scen, plan, ms = case
    frame = LocalFrame(scen.area.origin)
    vm = ms[1]
    mon = FlightMonitor({1: vm}, frame)
    host = _feed_flight(mon, vm, frame, stretch=1.1, until_s=50.0 + 80.0)
    st = mon.status(1, host)
    assert st.mode == "AUTO" and st.armed and not st.lost
    assert mon.search_start(1) == pytest.approx(50.0, abs=0.11)
    # 80 s into a 10 % slow flight: 80 - 80 / 1.1 = 7.3 s late
    assert st.lateness_s == pytest.approx(80 - 80 / 1.1, abs=0.3)
    assert st.time_to_arrival_s == pytest.approx(145 - 80 + st.lateness_s, abs=0.3)
    assert not mon.search_done(1)
    view = LiveView(mon, stream=io.StringIO())
    line = view.lines(host)[0]
    assert "late   +7." in line and "AUTO armed" in line


def test_tracks_and_heartbeat_loss(case):
    scen, plan, ms = case
    frame = LocalFrame(scen.area.origin)
    lost = []
    mon = FlightMonitor(ms, frame, on_lost=[lost.append])
    end1 = _feed_flight(mon, ms[1], frame, sysid=1)
    _feed_flight(mon, ms[2], frame, sysid=2, until_s=100.0)  # vehicle 2 goes silent at 100 s
    assert mon.search_done(1) and not mon.search_done(2)
    assert mon.check_lost(end1) == [2]  # 10 host s x speedup 10 without a heartbeat
    assert mon.check_lost(end1 + 0.5) == [] and lost == [2]  # fired once; vehicle 1 is fine
    tracks = mon.tracks()
    assert tracks[2].lost_at_s == pytest.approx(99.0, abs=1.0)
    assert tracks[1].lost_at_s is None
    done = tracks[1].done_times(len(ms[1].mission))
    first, last = ms[1].search_seq
    assert done[first] == pytest.approx(50.0, abs=0.11)
    assert done[last] == pytest.approx(50.0 + 145.0, abs=0.11)


def test_tlog_replays_into_the_same_tracks(case, tmp_path):
    scen, plan, ms = case
    frame = LocalFrame(scen.area.origin)
    path = tmp_path / "f.tlog"
    mon = FlightMonitor({1: ms[1]}, frame, tlog=path)
    _feed_flight(mon, ms[1], frame, sysid=1)
    assert not path.exists()  # written beside and renamed on close
    assert mon.close() == path and path.stat().st_size > 1000
    live = mon.tracks()[1]
    again = tracks_from_tlog(path, {1: ms[1]}, frame)[1]
    assert np.allclose(live.t_s, again.t_s) and np.allclose(live.lat, again.lat)
    assert np.array_equal(live.current_seq, again.current_seq)
    assert np.allclose(live.reached, again.reached, atol=1e-3)


def test_vehicles_booted_apart_are_judged_on_one_clock(case):
    """Separate autopilots (SITL processes, a real fleet) boot at different moments: vehicle 2 here booted
    2 host s (20 s of its clock) before vehicle 1 and started its search 20 s earlier in real time, though
    both started at boot time 50 s. On one flight clock the plan's zero lies between the two starts, so
    vehicle 1 is 10 s behind and vehicle 2 10 s ahead (each vehicle's own clock would call both on time)."""
    scen, plan, ms = case
    frame = LocalFrame(scen.area.origin)
    vm1, vm2 = ms[1], ms[2]
    mon = FlightMonitor({1: vm1, 2: vm2}, frame)
    host = _feed_flight(mon, vm1, frame, sysid=1, host0=1000.0, until_s=130.0)
    assert _feed_flight(mon, vm2, frame, sysid=2, host0=998.0, until_s=150.0) == pytest.approx(host)
    assert mon.fleet_offsets(host)[2] - mon.fleet_offsets(host)[1] == pytest.approx(20.0, abs=0.2)
    s1, s2 = mon.status(1, host), mon.status(2, host)
    assert s1.search_t_s == pytest.approx(90.0, abs=0.3) and s2.search_t_s == pytest.approx(90.0, abs=0.3)
    assert s1.lateness_s == pytest.approx(10.0, abs=1.0)
    assert s2.lateness_s == pytest.approx(-10.0, abs=1.0)
    assert mon.fleet_time(2, host) == pytest.approx(mon.fleet_time(1, host), abs=0.3)
