"""The transfer engines' decisions on scripted message sequences (issue 11, Show: unit tests).

Time is passed in explicitly, so every case is exact and instant.
"""

from __future__ import annotations

import math

import pytest

from sitl.mavlink.protocol import CMD_DO_CHANGE_SPEED, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, MissionItem
from sitl.gcs import transfer_engine as E
from sitl.gcs.transfer import TransferError
from sitl.gcs.transfer_engine import DownloadEngine, Turnaround, UploadEngine
from sitl.gcs.verify import compare_items
from sitl.mavlink import protocol as P


def fixed_rtt(s=0.01):
    t = Turnaround()
    for _ in range(20):
        t.add(s)
    return t


def run_clean(eng, n, t0=0.0, dt=0.001):
    acts = eng.start(t0)
    assert acts == [("count",)]
    t = t0
    for s in range(n):
        t += dt
        assert eng.on_request(s, t) == [("item", s)]
    return t


def test_clean_upload_is_plain_spec_exchange():
    eng = UploadEngine(5, fixed_rtt())
    t = run_clean(eng, 5)
    assert eng.phase == E.FINAL
    assert eng.on_ack(P.MISSION_ACCEPTED, t + 0.001) == []
    assert eng.outcome.kind == "accepted"
    assert eng.unasked_sends == 0 and eng.count_sends == 1


def test_lost_count_is_resent_quickly_then_never_again():
    eng = UploadEngine(3, fixed_rtt(0.01))
    eng.start(0.0)
    first = eng.deadline
    assert 0 < first <= 0.2  # a few turnarounds, not the spec's 1.5 s
    assert eng.on_timer(first - 1e-6) == []
    assert eng.on_timer(first) == [("count",)]
    second = eng.deadline
    assert second - first > first - 0.0  # backs off
    assert eng.on_request(0, second - 0.001) == [("item", 0)]
    # from now on no MISSION_COUNT (it would restart the vehicle's upload)
    acts = []
    t = second
    for _ in range(10):
        t = eng.deadline
        acts += eng.on_timer(t)
    assert ("count",) not in acts


def test_lost_request_sends_next_item_unasked():
    eng = UploadEngine(10, fixed_rtt(0.01))
    eng.start(0.0)
    eng.on_request(0, 0.01)
    eng.on_request(1, 0.02)  # item 1 answered; request 2 is lost
    dl = eng.deadline
    assert dl - 0.02 < 0.2
    acts = eng.on_timer(dl)
    assert acts == [("item", 1), ("item", 2)]  # the vehicle waits for 1 (lost item) or 2 (lost request)
    assert eng.unasked_sends == 2


def test_lost_item_is_served_again_on_re_request_and_invalid_sequence_is_noise():
    eng = UploadEngine(4, fixed_rtt())
    eng.start(0.0)
    for s, t in ((0, 0.01), (1, 0.02), (1, 1.02), (2, 1.03)):  # item 1 lost, re-requested after 1 s
        assert eng.on_request(s, t) == [("item", s)]
    eng.on_ack(P.MISSION_INVALID_SEQUENCE, 1.031)
    eng.on_ack(P.MISSION_INVALID_SEQUENCE, 1.032)
    assert eng.phase == E.ITEMS and eng.outcome is None
    eng.on_request(3, 1.04)
    eng.on_ack(P.MISSION_ACCEPTED, 1.05)
    assert eng.outcome.kind == "accepted" and eng.invalid_sequence_acks == 2


def test_duplicated_and_reordered_requests_are_all_served():
    eng = UploadEngine(5, fixed_rtt())
    eng.start(0.0)
    seqs = [0, 0, 2, 1, 1, 3, 2, 4, 4]
    out = [eng.on_request(s, 0.01 * (i + 1)) for i, s in enumerate(seqs)]
    assert out == [[("item", s)] for s in seqs]
    assert eng.highest == 4 and eng.phase == E.FINAL
    eng.on_ack(P.MISSION_ACCEPTED, 1.0)
    assert eng.outcome.kind == "accepted"


def test_lost_final_ack_is_settled_by_probe_and_download_not_by_resending_last_item():
    eng = UploadEngine(3, fixed_rtt())
    run_clean(eng, 3)
    acts = eng.on_timer(eng.deadline)
    assert acts == [("list",)]  # probe, not ("item", 2)
    assert eng.phase == E.FINAL and eng.probes == 1
    eng.on_count(3, eng.deadline)  # the vehicle is out of its upload: it answers a download
    assert eng.outcome.kind == "settle"
    assert eng.sends[2] == 1


def test_probe_denied_in_final_means_last_item_lost_so_it_is_resent():
    eng = UploadEngine(3, fixed_rtt())
    run_clean(eng, 3)
    assert eng.on_timer(eng.deadline) == [("list",)]
    assert eng.on_ack(P.MISSION_DENIED, eng.deadline) == [("item", 2)]
    eng.on_ack(P.MISSION_ACCEPTED, eng.deadline)
    assert eng.outcome.kind == "accepted"


def test_unasked_run_grows_when_the_vehicle_may_be_further_ahead():
    eng = UploadEngine(20, fixed_rtt())
    eng.start(0.0)
    eng.on_request(0, 0.01)
    eng.on_request(1, 0.02)
    assert eng.on_timer(eng.deadline) == [("item", 1), ("item", 2)]
    # item 2 may have arrived and its request been lost: the vehicle may wait for 3
    assert eng.on_timer(eng.deadline) == [("item", s) for s in (1, 2, 3)]
    for _ in range(20):
        acts = eng.on_timer(eng.deadline)
    items = [a for a in acts if a[0] == "item"]
    assert len(items) == E.UNASKED_MAX_BURST and items[0] == ("item", 1)
    assert ("list",) in acts  # stalled for long: is the vehicle still receiving?
    eng.on_count(0, eng.deadline)  # no: it gave up silently (MAVSDK's server does)
    assert eng.outcome.kind == "failed" and "left the upload" in eng.outcome.message


def test_tail_run_carries_a_probe_and_denied_there_is_not_an_error():
    eng = UploadEngine(3, fixed_rtt())
    eng.start(0.0)
    eng.on_request(0, 0.01)
    eng.on_request(1, 0.02)
    assert eng.on_timer(eng.deadline) == [("item", 1), ("item", 2)]
    assert eng.phase == E.ITEMS
    assert eng.on_timer(eng.deadline) == [("item", 1), ("item", 2), ("list",)]
    assert eng.on_ack(P.MISSION_DENIED, eng.deadline) == []
    assert eng.outcome is None
    eng.on_ack(P.MISSION_ACCEPTED, eng.deadline)
    assert eng.outcome.kind == "accepted"


def test_error_after_last_item_resent_settles_by_download():
    eng = UploadEngine(2, fixed_rtt())
    eng.start(0.0)
    eng.on_request(0, 0.01)
    eng.on_request(1, 0.02)
    eng.on_request(1, 0.03)  # duplicated request: the last item goes twice
    eng.on_ack(P.MISSION_ERROR, 0.04)
    assert eng.outcome.kind == "settle"


@pytest.mark.parametrize("code", sorted(set(P.MISSION_RESULT_TEXT) - {0, 13}))
def test_every_mission_result_is_a_clear_message_naming_the_item(code):
    eng = UploadEngine(6, fixed_rtt())
    eng.start(0.0)
    for s in range(4):
        eng.on_request(s, 0.01 * (s + 1))
    if code == P.MISSION_DENIED:
        assert eng.probes == 0  # DENIED answers a probe only when one is out; here it is the vehicle's refusal
    eng.on_ack(code, 0.1)
    assert eng.outcome.kind == "failed"
    assert eng.outcome.seq == 3
    name = P.MISSION_RESULT_TEXT[code][0]
    assert eng.outcome.message.startswith("item 3: " + name)
    err = TransferError(eng.outcome.message, vehicle_id=7, seq=3, result=code, held_items=4)
    assert str(err).startswith("vehicle 7: mission transfer failed: item 3: " + name)
    assert str(err).endswith("vehicle now holds 4 items")


def test_no_space_to_count_names_the_count():
    eng = UploadEngine(700, fixed_rtt())
    eng.start(0.0)
    eng.on_ack(P.MISSION_NO_SPACE, 0.01)
    assert eng.outcome.kind == "failed" and "MISSION_COUNT 700" in eng.outcome.message
    assert "NO_SPACE" in eng.outcome.message


def test_stale_accepted_before_last_item_is_ignored():
    eng = UploadEngine(3, fixed_rtt())
    eng.start(0.0)
    eng.on_ack(P.MISSION_ACCEPTED, 0.001)
    assert eng.outcome is None
    eng.on_request(0, 0.002)
    eng.on_ack(P.MISSION_ACCEPTED, 0.003)
    assert eng.outcome is None


def test_silence_ends_in_bounded_time():
    eng = UploadEngine(3, fixed_rtt())
    eng.start(0.0)
    t = 0.0
    sends = 0
    while eng.outcome is None:
        t = eng.deadline
        sends += len(eng.on_timer(t))
        assert t < E.NO_PROGRESS_TIMEOUT_S + 2 * E.RESEND_MAX_S
    assert eng.outcome.kind == "failed" and "MISSION_COUNT" in eng.outcome.message
    assert sends < 60


def test_empty_upload_accepts_ack_to_count():
    eng = UploadEngine(0)
    eng.start(0.0)
    eng.on_ack(0, 0.01)
    assert eng.outcome.kind == "accepted"


def test_turnaround_estimate_from_clean_exchanges_and_unasked_runs():
    rtt = Turnaround(0.05)
    eng = UploadEngine(4, rtt)
    eng.start(0.0)
    eng.on_request(0, 0.004)
    eng.on_request(1, 0.008)
    assert rtt.srtt == pytest.approx(0.004, rel=0.2)
    t = eng.deadline
    eng.on_timer(t)  # 1 and 2 resent unasked
    eng.on_request(2, t + 0.003)  # turnaround of that run
    assert rtt.samples == 3 and rtt.srtt == pytest.approx(0.004, rel=0.3)
    assert rtt.stall_rate > 0


def test_go_ahead_on_a_lossy_link_only():
    clean = UploadEngine(10, fixed_rtt())
    clean.start(0.0)
    assert clean.on_request(0, 0.01) == [("item", 0)]
    lossy_rtt = fixed_rtt()
    lossy_rtt.stall_rate = 0.3
    lossy = UploadEngine(10, lossy_rtt)
    lossy.start(0.0)
    assert lossy.on_request(0, 0.01) == [("item", s) for s in range(0, 1 + E.GO_AHEAD_ITEMS)]
    # the next request gets its item again (spec: serve every request) and one new one ahead
    assert lossy.on_request(1, 0.02) == [("item", 1), ("item", 1 + E.GO_AHEAD_ITEMS)]


# ------------------------------------------------------------------ download engine

def item(seq):
    return MissionItem(CMD_NAV_WAYPOINT, 3, 0, 0, 0, 0, 473977420 + seq, 85455940, 10.0)


def test_download_is_pipelined_and_acked():
    eng = DownloadEngine(fixed_rtt(), window=4)
    assert eng.start(0.0) == [("list",)]
    acts = eng.on_count(10, 0.01)
    assert acts == [("request", s) for s in range(4)]
    got = []
    t = 0.01
    for s in range(10):
        t += 0.001
        got += eng.on_item(s, item(s), t)
    assert got[-1] == ("ack",) and eng.done and eng.error is None
    assert [a for a in got if a[0] == "request"] == [("request", s) for s in range(4, 10)]


def test_download_re_requests_lost_items_and_ignores_duplicates():
    eng = DownloadEngine(fixed_rtt(), window=3)
    eng.start(0.0)
    eng.on_count(4, 0.01)  # asks 0, 1, 2
    eng.on_item(0, item(0), 0.011)  # asks 3
    eng.on_item(2, item(2), 0.012)
    eng.on_item(2, item(2), 0.013)  # duplicate
    acts = eng.on_timer(eng.deadline)
    assert sorted(acts) == [("request", 1), ("request", 3)]
    eng.on_item(1, item(1), eng.deadline)
    assert eng.on_item(3, item(3), eng.deadline) == [("ack",)]
    assert [eng.items[i] for i in range(4)] == [item(i) for i in range(4)]


def test_download_lost_list_and_denied_retry():
    eng = DownloadEngine(fixed_rtt())
    eng.start(0.0)
    assert eng.on_timer(eng.deadline) == [("list",)]
    eng.on_ack(P.MISSION_DENIED, 0.1)
    assert eng.deadline == pytest.approx(0.1 + E.DENIED_RETRY_S)
    assert eng.on_timer(eng.deadline) == [("list",)]
    assert eng.on_count(0, 0.5) == [("ack",)] and eng.done and eng.items == {}


# ------------------------------------------------------------------ compare

def test_compare_allows_ardupilot_storage_changes():
    sent = [MissionItem(16, 0, 0, 0, 0, 0, 1, 2, 100.0),  # home: replaced
            MissionItem(CMD_NAV_TAKEOFF, 6, 0, 0, 0, 0, 473977420, 85455940, 30.0),
            MissionItem(CMD_NAV_WAYPOINT, 6, 0, 2.0, 0, math.nan, 473977421, 85455941, 123.456),
            MissionItem(CMD_DO_CHANGE_SPEED, 2, 1, 12.5, -1, 0, 473977421, 85455941, 5.0)]
    got = [MissionItem(16, 0, 0, 0, 0, 0, 473000000, 85000000, 512.0),
           MissionItem(CMD_NAV_TAKEOFF, 3, 0, 0, 0, 0, 473977420, 85455940, 30.0),
           MissionItem(CMD_NAV_WAYPOINT, 3, 0, 0, 0, 0, 473977421, 85455941, 123.45),
           MissionItem(CMD_DO_CHANGE_SPEED, 0, 1, 12.5, -1, 0, 0, 0, 0.0)]
    assert compare_items(sent, got) == []
    assert compare_items(sent, got, vehicle_type="plane") != []  # plane keeps waypoint params


def test_compare_reports_real_differences():
    a = [MissionItem(16), MissionItem(16, 6, x=10, y=10, z=10.0), MissionItem(22, 6, z=5.0)]
    b = [MissionItem(16), MissionItem(16, 3, x=13, y=10, z=10.5), MissionItem(16, 3, z=5.0)]
    d = compare_items(a, b)
    assert any("item 1: x,y" in s for s in d) and any("item 1: z" in s for s in d)
    assert any("item 2: command" in s for s in d)
    assert compare_items(a, b[:2]) == ["vehicle holds 2 items, 3 were sent"]


def test_pipelined_upload_keeps_items_in_flight_and_sends_each_once():
    """ArduPilot pipelining (PIPELINE_ITEMS): each new request pulls the item that many ahead; an item
    already in flight is not sent again when its own request comes; an item error names that item."""
    eng = UploadEngine(10, fixed_rtt(), pipeline=3)
    eng.start(0.0)
    assert eng.on_request(0, 0.001) == [("item", 0), ("item", 1), ("item", 2), ("item", 3)]
    assert eng.on_request(1, 0.002, answered=True) == [("item", 4)]  # 1 was in flight: booked, not resent
    assert eng.on_request(2, 0.003) == [("item", 5)]
    assert eng.on_request(2, 0.004) == [("item", 2)]  # a repeated request: the vehicle lost it, resend
    assert eng.sends[:6] == [1, 1, 2, 1, 1, 1] and eng.go_ahead_sends == 5
    assert not eng.can_defer()  # bookings send items: never deferred
    assert eng.on_ack(P.MISSION_ERROR, 0.005) == []
    assert eng.outcome.seq == 2 and eng.outcome.message.startswith("item 2:")


def test_no_pipelining_unless_asked():
    eng = UploadEngine(10, fixed_rtt())
    eng.start(0.0)
    assert eng.on_request(0, 0.001) == [("item", 0)]
    assert eng.go_ahead_sends == 0
