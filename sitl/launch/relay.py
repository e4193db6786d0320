"""A lossy UDP relay between a ground station and a vehicle (issue 11 part 4).

Clients send to ``listen``; the relay forwards every datagram to ``to`` and
the answers back to the client that spoke last. Each direction has its own
:class:`Impairment`: loss probability, duplication probability, fixed delay
and uniform jitter (which reorders datagrams). ``up`` is client -> vehicle,
``down`` is vehicle -> client. One thread and one seeded RNG per direction, so a
given seed and traffic give the same drops.

    with UdpRelay("127.0.0.1:14561", "127.0.0.1:14560", up=Impairment(loss=0.3),
                  down=Impairment(loss=0.3), seed=1) as relay:
        ...  # connect to udpout:127.0.0.1:14561
        print(relay.stats_)

Command line: ``missionplan relay --listen A --to B --loss 0.3 [--dup P
--delay-ms MS --jitter-ms MS --seed N --duration S]`` (``--up-*``/``--down-*``
per direction).
"""

from __future__ import annotations

import heapq
import itertools
import random
import select
import socket
import threading
import time
from dataclasses import dataclass

from sitl.mavlink.fastpath import in_process_peer

POLL_S = 0.1  # select() wake-up to notice stop()
MAX_DATAGRAM = 65535
UDP_BUFFER_BYTES = 1 << 20


@dataclass(frozen=True)
class Impairment:
    """What one direction does to datagrams: loss and dup probabilities, delay + uniform [0, jitter] ms."""

    loss: float = 0.0
    dup: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0

    def __post_init__(self):
        for name in ("loss", "dup"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        for name in ("delay_ms", "jitter_ms"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")

    @property
    def immediate(self) -> bool:
        return self.delay_ms == 0 and self.jitter_ms == 0


def parse_address(text: str | int | tuple, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """'HOST:PORT', 'PORT', or a (host, port) tuple -> (host, port); loopback by default."""
    if isinstance(text, tuple):
        return (text[0], int(text[1]))
    s = str(text).strip()
    for prefix in ("udpin:", "udpout:", "udp:"):
        if s.startswith(prefix):
            s = s[len(prefix):].lstrip("/")
    host, sep, port = s.rpartition(":")
    if not sep:
        host, port = default_host, s
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"address {text!r}: port is not a number") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"address {text!r}: port out of range")
    return (host or default_host, p)


class UdpRelay:
    """Forward UDP datagrams between ``listen`` and ``to`` with per-direction impairments.

    Attributes: ``listen_address`` (after start; port 0 picks a free one),
    ``stats_`` {'up'|'down': {'in', 'dropped', 'duplicated', 'out'}}.
    """

    def __init__(self, listen, to, up: Impairment = Impairment(), down: Impairment = Impairment(),
                 seed: int | None = None):
        self.listen = parse_address(listen)
        self.to = parse_address(to)
        self.up, self.down = up, down
        self.seed = seed
        self._rng = {"up": random.Random(None if seed is None else seed * 2 + 1),
                     "down": random.Random(None if seed is None else seed * 2 + 2)}
        self.stats_ = {d: {"in": 0, "dropped": 0, "duplicated": 0, "out": 0} for d in ("up", "down")}
        self._client = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._heap: list = []
        self._tie = itertools.count()

    def _socket(self, bind):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            try:
                s.setsockopt(socket.SOL_SOCKET, opt, UDP_BUFFER_BYTES)
            except OSError:
                pass
        s.bind(bind)
        s.setblocking(False)
        return s

    def start(self) -> "UdpRelay":
        """Bind and start forwarding (returns self)."""
        self._a = self._socket(self.listen)
        self._b = self._socket((self.listen[0] if self.listen[0] != "0.0.0.0" else "127.0.0.1", 0))
        self.listen_address = self._a.getsockname()
        self._thread = threading.Thread(target=self._loop, name=f"relay {self.listen_address}", daemon=True)
        in_process_peer(+1)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop forwarding and close the sockets (datagrams still delayed are dropped)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
            in_process_peer(-1)
        for s in (getattr(self, "_a", None), getattr(self, "_b", None)):
            if s is not None:
                s.close()

    def __enter__(self) -> "UdpRelay":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def run(self, duration_s: float | None = None) -> None:
        """Block until ``duration_s`` passes (None: until KeyboardInterrupt), then stop."""
        try:
            if duration_s is None:
                while (t := self._thread) is not None and t.is_alive():
                    t.join(0.5)
            else:
                self._stop.wait(duration_s)
        finally:
            self.stop()

    # -- internals
    def _forward(self, direction: str, data: bytes, now: float) -> None:
        imp = self.up if direction == "up" else self.down
        rng = self._rng[direction]
        st = self.stats_[direction]
        st["in"] += 1
        if imp.loss and rng.random() < imp.loss:
            st["dropped"] += 1
            return
        copies = 1
        if imp.dup and rng.random() < imp.dup:
            copies = 2
            st["duplicated"] += 1
        for _ in range(copies):
            if imp.immediate:
                self._emit(direction, data)
            else:
                due = now + (imp.delay_ms + rng.uniform(0.0, imp.jitter_ms)) / 1000.0
                heapq.heappush(self._heap, (due, next(self._tie), direction, data))

    def _emit(self, direction: str, data: bytes) -> None:
        try:
            if direction == "up":
                self._b.sendto(data, self.to)
            elif self._client is not None:
                self._a.sendto(data, self._client)
            else:
                return
            self.stats_[direction]["out"] += 1
        except OSError:
            pass  # the peer is not there (ICMP refused): like a lost datagram

    def _loop(self) -> None:
        socks = [self._a, self._b]
        while not self._stop.is_set():
            now = time.monotonic()
            while self._heap and self._heap[0][0] <= now:
                _, _, d, data = heapq.heappop(self._heap)
                self._emit(d, data)
            timeout = POLL_S if not self._heap else max(0.0, min(POLL_S, self._heap[0][0] - now))
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            for s in ready:
                while True:
                    try:
                        data, addr = s.recvfrom(MAX_DATAGRAM)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break  # ICMP port unreachable reported on the socket
                    if s is self._a:
                        self._client = addr
                        self._forward("up", data, now)
                    else:
                        self._forward("down", data, now)
