"""The receive thread's short poll after an answered request (sitl.mavlink.fastpath.SPIN_S, issue 6: clean-link speed).

It must run only where it pays: exactly one transfer answering requests in the
process, no vehicle simulator or relay answering from a thread of this process,
and an idle CPU; a vehicle slower than the poll stops it after a few misses.
Uploads go to ``missionplan sim`` in its own process, as in tools/bench_upload.py.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

import sitl.mavlink.fastpath as fastpath
from sitl.mavlink.fastpath import Polling
from sitl.mavlink.link import Link
from sitl.launch.relay import UdpRelay
from sitl.gcs.transfer import MissionClient
from sitl.vehicle import SimFleet
from helpers.sim_missions import free_base_port
from helpers.sim_missions import mission

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def sim_port():
    base = free_base_port(1)
    proc = subprocess.Popen([sys.executable, "-m", "missionplan", "sim", "--vehicles", "1", "--base-port", str(base)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert f"127.0.0.1:{base + 1}" in proc.stdout.readline()
        yield base + 1
    finally:
        proc.terminate()
        proc.wait(10)


def _upload(port, n=60):
    with Link(f"udpout:127.0.0.1:{port}") as link:
        client = MissionClient(link.wait_vehicle(timeout=10))
        rep = client.upload(mission(n), verify=True)
        return link, rep


def test_polls_on_an_idle_machine_and_the_upload_verifies(sim_port, monkeypatch):
    monkeypatch.setattr(Polling, "cpu_free", staticmethod(lambda: True))
    link, rep = _upload(sim_port)
    assert rep.verified
    # one per answered request while the credit lasts (each miss costs SPIN_MISS_COST of SPIN_CREDIT)
    assert link.polls_ >= fastpath.SPIN_CREDIT // fastpath.SPIN_MISS_COST
    assert Polling.responders == 0  # every responder removed when its transfer ended


def test_no_poll_on_a_busy_machine(sim_port, monkeypatch):
    monkeypatch.setattr(Polling, "cpu_free", staticmethod(lambda: False))
    link, rep = _upload(sim_port)
    assert rep.verified and link.polls_ == 0


def test_no_poll_while_an_in_process_simulator_or_relay_runs(sim_port, monkeypatch):
    monkeypatch.setattr(Polling, "cpu_free", staticmethod(lambda: True))
    with SimFleet(1, base_port=0):
        assert Polling.peers == 1
        link, rep = _upload(sim_port)
        assert rep.verified and link.polls_ == 0
    with UdpRelay(("127.0.0.1", 0), ("127.0.0.1", sim_port)):
        assert Polling.peers == 1
    assert Polling.peers == 0


def test_a_slow_vehicle_stops_the_polls(sim_port, monkeypatch):
    monkeypatch.setattr(Polling, "cpu_free", staticmethod(lambda: True))
    monkeypatch.setattr(fastpath, "SPIN_S", 1e-9)  # every poll misses
    link, rep = _upload(sim_port)
    assert rep.verified
    # four misses end it (a poll may still find a request that is already there: credit back)
    assert fastpath.SPIN_CREDIT // fastpath.SPIN_MISS_COST <= link.polls_ < 20, link.polls_


def test_a_closed_link_releases_its_responder():
    """A link closed while a responder is set must not keep counting as an answering transfer
    (it did: every later upload in the process then saw two responders and never polled)."""
    before = Polling.responders
    link = Link("udpin:127.0.0.1:0", heartbeat_interval_s=None).open()
    link.set_responder(5, 0, lambda seq, ts: True)
    assert Polling.responders == before + 1
    link.close()
    assert Polling.responders == before
