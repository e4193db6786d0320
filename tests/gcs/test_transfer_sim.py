"""Mission transfer against the simulated autopilot over real UDP, clean and through the lossy relay (issues 6, 11).

The vehicle behaves like ArduPilot (1 s re-request, 8 s cancel in wall time,
non-atomic uploads, INVALID_SEQUENCE non-terminal, ERROR after completion,
DENIED to downloads during an upload); every check reads the vehicle's
stored mission directly as well as through our own download.
"""

from __future__ import annotations

import math
import time

import pytest

from sitl.mavlink.protocol import CMD_NAV_WAYPOINT, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY, MissionItem
from missionplan.export.mission import VehicleMission
from sitl.mavlink.link import Link
from sitl.launch.relay import Impairment, UdpRelay
from sitl.gcs.transfer import MissionClient, TransferError
from sitl.gcs.verify import compare_items
from sitl.gcs.fleet_upload import FleetUploader
from sitl.vehicle import SimFleet, VehicleConfig
from helpers.sim_missions import LAT0, LON0, fence_items, mission, rally_items


@pytest.fixture
def fleet():
    cfg = VehicleConfig(atomic_upload=False)  # ArduPilot: failures leave a partial mission
    with SimFleet(3, base_port=0, speedup=1, seed=5, config=cfg) as f:
        time.sleep(0.15)  # storage ready (0.1 s)
        yield f


def held(vehicle) -> tuple[MissionItem, ...]:
    return tuple(vehicle.mission)


@pytest.mark.timeout(60)
def test_clean_upload_download_clear_mission_fence_rally(fleet):
    veh = fleet.vehicles[0]
    with Link(f"udpout:127.0.0.1:{veh.port}") as link:
        client = MissionClient(link.wait_vehicle(timeout=5))
        items = mission(120)
        rep = client.upload(items, verify=True)
        assert rep.attempts == 1 and rep.verified == "download" and rep.unasked_sends <= 6
        assert compare_items(items, held(veh)) == []
        client.upload(fence_items(), MISSION_TYPE_FENCE)
        client.upload(rally_items(), MISSION_TYPE_RALLY)
        assert compare_items(fence_items(), client.download(MISSION_TYPE_FENCE), MISSION_TYPE_FENCE) == []
        assert compare_items(rally_items(), client.download(MISSION_TYPE_RALLY), MISSION_TYPE_RALLY) == []
        client.clear()
        assert client.download() == ()
        assert len(client.download(MISSION_TYPE_FENCE)) == 4


@pytest.mark.timeout(60)
def test_concurrent_upload_to_three_vehicles_one_failing_names_vehicle_and_item(fleet):
    conns = {v.sysid: f"udpout:127.0.0.1:{v.port}" for v in fleet.vehicles}
    bad = list(mission(60, seed=2))
    bad[17] = MissionItem(CMD_NAV_WAYPOINT, 6, math.nan, 0, 0, 0, LAT0, LON0, 30.0)  # NaN param1
    missions = [VehicleMission(1, mission(150, seed=1), fence=fence_items()),
                VehicleMission(2, tuple(bad)),
                VehicleMission(3, mission(300, seed=3), rally=rally_items())]
    events = []
    t0 = time.monotonic()
    results = FleetUploader(conns, verify=True, retries=1, on_event=lambda v, t: events.append((v, t))).upload(missions)
    elapsed = time.monotonic() - t0
    ok = {r.vehicle_id: r for r in results}
    assert ok[1].ok and ok[3].ok and not ok[2].ok
    assert "item 17" in ok[2].error and "INVALID_PARAM1" in ok[2].error
    assert "vehicle now holds 17 items" in ok[2].error  # home + 16 stored before the bad one
    assert "vehicle 2: FAILED" in ok[2].summary()
    assert compare_items(missions[0].mission, held(fleet.vehicles[0])) == []
    assert compare_items(missions[2].mission, held(fleet.vehicles[2])) == []
    assert len(fleet.vehicles[0].fence) == 4 and len(fleet.vehicles[2].rally) == 1
    assert elapsed < 20


@pytest.mark.timeout(120)
def test_200_items_under_30_percent_loss_each_way_50_times_in_a_row():
    """50 uploads + verifications, 10 in a row on each of 5 vehicles at once, each through its own relay."""
    from concurrent.futures import ThreadPoolExecutor

    imp = Impairment(loss=0.3)
    with SimFleet(5, base_port=0, seed=7, config=VehicleConfig(atomic_upload=False)) as f:
        time.sleep(0.15)
        relays = [UdpRelay(("127.0.0.1", 0), ("127.0.0.1", v.port), up=imp, down=imp, seed=11 + k).start()
                  for k, v in enumerate(f.vehicles)]
        try:
            def row(k):
                veh, relay = f.vehicles[k], relays[k]
                times = []
                with Link(f"udpout:127.0.0.1:{relay.listen_address[1]}") as link:
                    client = MissionClient(link.wait_vehicle(timeout=10), retries=2)
                    for r in range(10):
                        items = mission(200, seed=100 * k + r)  # a new mission each time: no stale pass
                        t = time.monotonic()
                        rep = client.upload(items, verify=True)
                        times.append(time.monotonic() - t)
                        assert rep.verified in ("download", "settled")
                        assert compare_items(items, held(veh)) == [], f"vehicle {k + 1} run {r}"
                return times

            with ThreadPoolExecutor(5) as pool:
                times = sorted(sum(pool.map(row, range(5)), []))
        finally:
            for r in relays:
                r.stop()
    assert len(times) == 50
    assert all(r.stats_["up"]["dropped"] > 500 and r.stats_["down"]["dropped"] > 500 for r in relays)
    assert times[25] < 5.0  # generous: the machine is shared (issue 11 target: < 15 s at 30 %)


@pytest.mark.timeout(60)
def test_download_and_verify_under_loss_dup_and_jitter(fleet):
    veh = fleet.vehicles[1]
    items = mission(201, seed=9)
    veh.load_mission(items)
    imp = Impairment(loss=0.3, dup=0.1, jitter_ms=20)
    with UdpRelay(("127.0.0.1", 0), ("127.0.0.1", veh.port), up=imp, down=imp, seed=4) as relay:
        with Link(f"udpout:127.0.0.1:{relay.listen_address[1]}") as link:
            client = MissionClient(link.wait_vehicle(timeout=10))
            assert compare_items(items, client.download()) == []
            items2 = mission(41, seed=10)
            rep = client.upload(items2, verify=True)
            assert compare_items(items2, held(veh)) == [] and rep.verified in ("download", "settled")
    assert relay.stats_["up"]["duplicated"] > 0


def _fail(client, items, **kw):
    with pytest.raises(TransferError) as ei:
        client.upload(items, **kw)
    return ei.value


@pytest.mark.timeout(60)
def test_each_mission_result_error_surfaces_as_its_message(fleet):
    veh = fleet.vehicles[2]
    base = list(mission(30))
    cases = [
        (5, MissionItem(CMD_NAV_WAYPOINT, 6, math.nan, x=LAT0, y=LON0, z=30.0), "MAV_MISSION_INVALID_PARAM1"),
        (6, MissionItem(CMD_NAV_WAYPOINT, 1, x=LAT0, y=LON0, z=30.0), "MAV_MISSION_UNSUPPORTED_FRAME"),
        (7, MissionItem(31999, 2), "MAV_MISSION_UNSUPPORTED"),
        (8, MissionItem(CMD_NAV_WAYPOINT, 6, x=95 * 10**7, y=LON0, z=30.0), "MAV_MISSION_INVALID_PARAM5_X"),
        (9, MissionItem(CMD_NAV_WAYPOINT, 6, x=LAT0, y=-190 * 10**7, z=30.0), "MAV_MISSION_INVALID_PARAM6_Y"),
        (10, MissionItem(CMD_NAV_WAYPOINT, 6, x=LAT0, y=LON0, z=math.inf), "MAV_MISSION_INVALID_PARAM7"),
        (11, MissionItem(177, 2, 500, 1), "MAV_MISSION_ERROR"),  # DO_JUMP to a seq that does not exist
    ]
    with Link(f"udpout:127.0.0.1:{veh.port}") as link:
        client = MissionClient(link.wait_vehicle(timeout=5), retries=0)
        for seq, item, name in cases:
            items = list(base)
            items[seq] = item
            err = _fail(client, items)
            assert f"vehicle {veh.sysid}: mission transfer failed: item {seq}: {name} (" in str(err), str(err)
            assert err.seq == seq and err.held_items == seq  # non-atomic: home + items 1..seq-1
        err = _fail(client, mission(700))
        assert "MISSION_COUNT 700: MAV_MISSION_NO_SPACE" in str(err) and "Only 650 items are supported" in str(err)
        # DENIED: another ground station is mid-upload
        with Link(f"udpout:127.0.0.1:{veh.port}", source_system=254) as other:
            ov = other.wait_vehicle(timeout=5)
            ov.send(ov.mav.mission_count_encode(veh.sysid, 1, 50, 0))
            time.sleep(0.2)
            err = _fail(client, mission(40))
            assert "MISSION_COUNT 40: MAV_MISSION_DENIED" in str(err)


@pytest.mark.timeout(30)
def test_operation_cancelled_by_the_vehicle_surfaces_with_the_item():
    with SimFleet(1, base_port=0, config=VehicleConfig(upload_cancel_s=0.5, atomic_upload=False)) as f:
        time.sleep(0.15)
        veh = f.vehicles[0]
        with Link(f"udpout:127.0.0.1:{veh.port}") as link:
            v = link.wait_vehicle(timeout=5)

            def cut(m):  # the uplink dies after item 20 is asked for, and comes back once the vehicle gave up
                if m.get_type() == "MISSION_REQUEST" and m.seq == 20:
                    veh.faults.loss_rx = 1.0
                elif m.get_type() == "MISSION_ACK" and m.type == 15:
                    veh.faults.loss_rx = 0.0

            v.subscribe(cut, ("MISSION_REQUEST", "MISSION_ACK"))
            err = _fail(MissionClient(v, retries=0), mission(60))
            assert "item 20" in str(err) and "MAV_MISSION_OPERATION_CANCELLED" in str(err), str(err)
            assert "Mission upload timeout" in str(err)
            assert str(err).endswith("vehicle now holds 20 items (a partial mission: the first 20 of the 60 items sent)")


@pytest.mark.timeout(60)
def test_failed_upload_says_what_the_vehicle_now_holds_after_retries(fleet):
    veh = fleet.vehicles[0]
    with Link(f"udpout:127.0.0.1:{veh.port}") as link:
        client = MissionClient(link.wait_vehicle(timeout=5), retries=2)
        client.upload(mission(30))  # MISSION_COUNT truncates; new items overwrite as they arrive
        items = list(mission(80))
        items[40] = MissionItem(177, 2, 999, 1)  # ERROR (bad DO_JUMP): retried, as ERROR may be transient
        t0 = time.monotonic()
        err = _fail(client, items)
        assert err.attempts == 3 and "(after 3 attempts)" in str(err)
        assert str(err).endswith("vehicle now holds 40 items (a partial mission: the first 40 of the 80 items sent)")
        assert len(held(veh)) == 40
        assert time.monotonic() - t0 < 5


@pytest.mark.timeout(60)
@pytest.mark.parametrize("loss", [0.0, 0.2])
def test_pipelined_upload_to_an_ardupilot_vehicle_is_intact(loss):
    """``pipeline=True`` (upload --pipeline): items ahead of the requests, each taken in order; clean, no
    INVALID_SEQUENCE at all; under loss the engine's recovery still gets every item there."""
    imp = Impairment(loss=loss)
    with SimFleet(1, base_port=0, seed=5, config=VehicleConfig(atomic_upload=False)) as f:
        veh = f.vehicles[0]
        with UdpRelay(("127.0.0.1", 0), ("127.0.0.1", veh.port), up=imp, down=imp, seed=3) as relay:
            with Link(f"udpout:127.0.0.1:{relay.listen_address[1]}") as link:
                client = MissionClient(link.wait_vehicle(timeout=10), pipeline=True)
                for r in range(3):
                    items = mission(200, seed=r)
                    rep = client.upload(items, verify=True)
                    assert compare_items(items, held(veh)) == []
                    if loss == 0:  # (the first attempt may meet the NO_SPACE of a vehicle just booted)
                        assert rep.invalid_sequence_acks == 0 and rep.unasked_sends == 0
                        assert rep.attempts == 1 or r == 0
