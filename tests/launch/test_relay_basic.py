"""The lossy UDP relay (issue 11 part 4): loss, duplication, delay, jitter, per direction, seeded; its CLI."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from sitl.launch.relay import Impairment, UdpRelay, parse_address

pytestmark = pytest.mark.timeout(30)


def udp():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    return s


def drain(sock, quiet_s=0.3):
    got = []
    sock.settimeout(quiet_s)
    while True:
        try:
            got.append((sock.recv(65535), time.monotonic()))
        except (socket.timeout, TimeoutError):
            return got


class Sink:
    """Reads a socket in a thread while the test sends (so its buffer never overflows)."""

    def __init__(self, sock):
        import threading

        self.got = []
        self.t = threading.Thread(target=lambda: self.got.extend(drain(sock, 0.5)), daemon=True)
        self.t.start()

    def result(self):
        self.t.join(10)
        return self.got


def pump(relay, client, n):
    """Send n numbered datagrams, paced so that no socket buffer overflows (that would be loss we did not ask for)."""
    addr = relay.listen_address
    for i in range(n):
        client.sendto(i.to_bytes(4, "big"), addr)
        if i % 50 == 49:
            time.sleep(0.005)


def test_parse_address():
    assert parse_address("14550") == ("127.0.0.1", 14550)
    assert parse_address("0.0.0.0:14550") == ("0.0.0.0", 14550)
    assert parse_address("udpout:127.0.0.1:5") == ("127.0.0.1", 5)
    with pytest.raises(ValueError):
        parse_address("host:port")
    with pytest.raises(ValueError):
        Impairment(loss=1.5)


def test_loss_rate_and_seeded_pattern():
    patterns = []
    for _ in range(2):
        vehicle, client = udp(), udp()
        with UdpRelay(("127.0.0.1", 0), vehicle.getsockname(), up=Impairment(loss=0.3), seed=42) as relay:
            sink = Sink(vehicle)
            pump(relay, client, 2000)
            got = sink.result()
        patterns.append([int.from_bytes(d, "big") for d, _ in got])
        assert 1250 < len(got) < 1550  # 1400 expected; binomial sd 20
        assert relay.stats_["up"]["in"] == 2000 and relay.stats_["up"]["dropped"] == 2000 - len(got)
        vehicle.close(), client.close()
    assert patterns[0] == patterns[1]  # same seed, same drops


def test_duplication_delay_and_jitter_reorders():
    vehicle, client = udp(), udp()
    with UdpRelay(("127.0.0.1", 0), vehicle.getsockname(), up=Impairment(dup=0.5, delay_ms=40, jitter_ms=30),
                  seed=1) as relay:
        t0 = time.monotonic()
        sink = Sink(vehicle)
        pump(relay, client, 400)
        got = sink.result()
    seqs = [int.from_bytes(d, "big") for d, _ in got]
    assert 540 < len(seqs) < 660  # 600 expected
    assert min(t for _, t in got) - t0 >= 0.035
    assert seqs != sorted(seqs)  # jitter reorders
    assert set(seqs) == set(range(400))
    vehicle.close(), client.close()


def test_per_direction_and_answers_go_back_to_the_client():
    vehicle, client = udp(), udp()
    with UdpRelay(("127.0.0.1", 0), vehicle.getsockname(), up=Impairment(), down=Impairment(loss=1.0)) as relay:
        pump(relay, client, 10)
        got = drain(vehicle)
        assert len(got) == 10
        # the vehicle answers whoever talked to it: the relay's upstream socket
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        vehicle.settimeout(0.5)
        client.sendto(b"x", relay.listen_address)
        _, relay_up = vehicle.recvfrom(100)
        vehicle.sendto(b"reply", relay_up)
        assert drain(client) == []  # down loss 1.0
        relay.down = Impairment()
        vehicle.sendto(b"reply", relay_up)
        assert [d for d, _ in drain(client)] == [b"reply"]
        peer.close()
    vehicle.close(), client.close()


def test_relay_cli_runs_for_duration_and_reports(tmp_path):
    vehicle = udp()
    port = vehicle.getsockname()[1]
    proc = subprocess.run([sys.executable, "-m", "missionplan", "relay", "--listen", "127.0.0.1:0", "--to", str(port),
                           "--loss", "0.3", "--down-loss", "0.1", "--jitter-ms", "5", "--seed", "3",
                           "--duration", "0.5"], capture_output=True, text=True, timeout=20)
    assert proc.returncode == 0, proc.stderr
    assert "loss=0.3" in proc.stderr and "loss=0.1" in proc.stderr and "up  : 0 in" in proc.stderr
    bad = subprocess.run([sys.executable, "-m", "missionplan", "relay", "--listen", "0", "--to", str(port),
                          "--loss", "1.5"], capture_output=True, text=True, timeout=20)
    assert bad.returncode == 2 and "loss must be a probability" in bad.stderr and "Traceback" not in bad.stderr
    vehicle.close()
