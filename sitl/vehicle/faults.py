"""Link faults injected per direction (issue 5 item 6): loss, duplication, reordering, latency.

A :class:`Faults` object is mutable on purpose: tests change it while the vehicle
runs (``vehicle.faults.loss_rx = 0.3``). Faults apply per UDP datagram, as in the
lossy-relay measurements of docs/ardupilot.md.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass, field

import numpy as np

REORDER_EXTRA_DELAY_S = 0.03  # a reordered datagram is held this much longer (wall seconds)


@dataclass
class Faults:
    """Fault rates per direction; ``rx`` = ground -> vehicle, ``tx`` = vehicle -> ground."""

    loss_rx: float = 0.0
    loss_tx: float = 0.0
    dup_rx: float = 0.0
    dup_tx: float = 0.0
    reorder_rx: float = 0.0
    reorder_tx: float = 0.0
    latency_ms_rx: float = 0.0
    latency_ms_tx: float = 0.0
    jitter_ms_rx: float = 0.0
    jitter_ms_tx: float = 0.0
    seed: int = 0
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed)

    def set_all(self, loss: float = 0.0, dup: float = 0.0, reorder: float = 0.0, latency_ms: float = 0.0,
                jitter_ms: float = 0.0) -> "Faults":
        """Same faults both ways."""
        self.loss_rx = self.loss_tx = loss
        self.dup_rx = self.dup_tx = dup
        self.reorder_rx = self.reorder_tx = reorder
        self.latency_ms_rx = self.latency_ms_tx = latency_ms
        self.jitter_ms_rx = self.jitter_ms_tx = jitter_ms
        return self

    def active(self, direction: str) -> bool:
        """Whether any fault is set for ``direction`` ('rx' or 'tx')."""
        return any(getattr(self, f"{k}_{direction}") for k in ("loss", "dup", "reorder", "latency_ms", "jitter_ms"))

    def schedule(self, direction: str, now: float) -> list[float]:
        """Delivery times (wall) of the copies of one datagram sent at ``now``: [] when lost."""
        if not self.active(direction):
            return [now]
        r = self.rng.random(4)
        if r[0] < getattr(self, f"loss_{direction}"):
            return []
        copies = 2 if r[1] < getattr(self, f"dup_{direction}") else 1
        base = getattr(self, f"latency_ms_{direction}") / 1000.0
        jit = getattr(self, f"jitter_ms_{direction}") / 1000.0
        out = []
        for i in range(copies):
            d = base + (jit * self.rng.random() if jit else 0.0)
            if i == 0 and r[2] < getattr(self, f"reorder_{direction}"):
                d += REORDER_EXTRA_DELAY_S
            out.append(now + d)
        return out


class DelayQueue:
    """Datagrams waiting for their delivery time (a heap; FIFO among equal times)."""

    def __init__(self):
        self._heap: list = []
        self._n = itertools.count()

    def push(self, t: float, item) -> None:
        """Queue ``item`` for delivery at wall time ``t``."""
        heapq.heappush(self._heap, (t, next(self._n), item))

    def pop_due(self, now: float) -> list:
        """Items due at ``now``, in delivery order."""
        out = []
        h = self._heap
        while h and h[0][0] <= now:
            out.append(heapq.heappop(h)[2])
        return out

    def next_time(self) -> float | None:
        """Wall time of the earliest queued item (None when empty)."""
        return self._heap[0][0] if self._heap else None

    def __len__(self) -> int:
        return len(self._heap)
