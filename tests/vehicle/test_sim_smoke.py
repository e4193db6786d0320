"""Simulated autopilot: first end-to-end checks over real UDP (issue 5)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sitl.vehicle import SimFleet

from helpers.sim_client import SimClient
from helpers.sim_missions import HOME, square_mission



@pytest.mark.timeout(30)
def test_upload_download_arm_fly():
    with SimFleet(1, base_port=0, speedup=20) as fleet:
        v = fleet.vehicles[0]
        c = SimClient(v.port)
        try:
            c.hello()
            items = square_mission()
            assert c.upload(items) == 0
            back = c.download()
            assert back is not None and len(back) == len(items)
            assert [(b.x, b.y, b.command) for b in back[1:]] == [(i.x, i.y, i.command) for i in items[1:]]
            assert back[2].frame == 3  # GLOBAL_RELATIVE_ALT_INT returns as GLOBAL_RELATIVE_ALT
            assert c.set_mode(4) == 0
            assert c.arm() == 0
            assert c.command(300) == 0
            m = c.wait("MISSION_ITEM_REACHED", lambda m: m.seq == len(items) - 1, timeout=20)
            assert m is not None
            assert fleet.loop_errors == 0
        finally:
            c.close()


@pytest.mark.timeout(30)
def test_fixed_out_address_receives_telemetry_without_asking():
    import socket

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # like QGroundControl on 14550
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(5.0)
    try:
        from sitl.vehicle import VehicleConfig

        cfg = VehicleConfig(out_addresses=(gcs.getsockname(),))
        with SimFleet([cfg], base_port=0, speedup=5):
            data, _ = gcs.recvfrom(65535)
            assert data[0] == 0xFD  # MAVLink 2
    finally:
        gcs.close()


@pytest.mark.timeout(30)
def test_one_gcs_link_many_vehicles_routed_by_system_id():
    """A GCS on one udpin socket (vehicles send to it via out_addresses) reaches every vehicle by system id,
    whichever vehicle's port its packets land on (pymavlink's udpin answers the last sender)."""
    import socket

    from sitl.vehicle import VehicleConfig

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    gcs_port = probe.getsockname()[1]
    probe.close()
    cfg = VehicleConfig(out_addresses=(("127.0.0.1", gcs_port),))
    with SimFleet(3, base_port=0, speedup=10, config=cfg) as fleet:
        from helpers.sim_client import mavlink2_connection

        conn = mavlink2_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
        try:
            seen = set()
            end = time.monotonic() + 5
            while len(seen) < 3 and time.monotonic() < end:
                m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                if m is not None:
                    seen.add(m.get_srcSystem())
            assert seen == {1, 2, 3}
            for k in (1, 2, 3):  # replies go to whichever vehicle spoke last; routing delivers them
                conn.mav.param_request_read_send(k, 1, b"SYSID_THISMAV", -1)
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=3,
                                    condition=f"PARAM_VALUE.param_value == {k}")
                assert m is not None and m.get_srcSystem() == k
        finally:
            conn.close()
        assert fleet.loop_errors == 0


def test_start_stop_leaks_no_thread_or_socket():
    import os
    import threading

    def fds():
        return len(os.listdir("/proc/self/fd"))

    before_threads, before_fds = threading.active_count(), fds()
    for _ in range(3):
        with SimFleet(5, base_port=0, speedup=10) as fleet:
            assert len(set(fleet.ports)) == 5
    assert threading.active_count() == before_threads
    assert fds() == before_fds


def test_deterministic_for_a_seed():
    from sitl.vehicle import Faults
    from sitl.vehicle.offline import fly

    a, b = Faults(seed=7, loss_rx=0.3, dup_rx=0.1), Faults(seed=7, loss_rx=0.3, dup_rx=0.1)
    assert [len(a.schedule("rx", 0.0)) for _ in range(200)] == [len(b.schedule("rx", 0.0)) for _ in range(200)]
    items = square_mission(4)
    f1, f2 = fly(items, HOME), fly(items, HOME)
    assert f1.reached == f2.reached and (f1.lat == f2.lat).all()


@pytest.mark.timeout(60)
def test_manual_clock_flights_are_reproducible():
    """A manual clock runs only when advanced: the same commands give the same flight, step for step."""
    def run():
        with SimFleet(1, base_port=0, manual_clock=True) as fleet:
            v = fleet.vehicles[0]
            c = SimClient(v.port)
            try:
                c.mav.heartbeat_send(6, 8, 0, 0, 0)  # be heard, then let the vehicle boot and speak
                time.sleep(0.05)
                fleet.advance(1.0)
                c.hello()
                assert c.upload(square_mission(3)) == 0
                t_before = v.t
                assert c.set_mode(4) == 0 and c.arm() == 0 and c.command(300) == 0
                assert v.t == t_before  # the clock stood still while we talked
                track = []
                for _ in range(20):
                    fleet.advance(5.0)
                    track.append(v.position)
                return track, list(v.reached_log)
            finally:
                c.close()

    a, b = run(), run()
    # same track and the same items reached; positions may differ by decimetres when a datagram of the
    # upload lands in another physics step on a loaded machine
    assert np.allclose(np.array(a[0]), np.array(b[0]), atol=1e-5, rtol=0)  # 1e-5 deg: about 1 m
    assert [seq for _, seq in a[1]] == [seq for _, seq in b[1]]
    assert a[1][-1][1] >= 3  # it flew
