"""Telemetry logs as pymavlink and MAVProxy write them (``.tlog``): every packet with its time."""

from __future__ import annotations

import os
import struct
import threading
import time
from pathlib import Path


class TlogWriter:
    """A pymavlink/MAVProxy telemetry log: per packet 8-byte big-endian µs Unix time + raw bytes.

    Written to ``.NAME.part`` beside the target and renamed into place by
    :meth:`close` (outputs are atomic: an interrupted run leaves the old file).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.part")
        self._fh = open(self._tmp, "wb")
        self._lock = threading.Lock()
        self.packets_ = 0

    def write(self, packet: bytes, t: float | None = None) -> None:
        """Append one raw MAVLink packet with its receive/send time (Unix seconds)."""
        stamp = struct.pack(">Q", int((time.time() if t is None else t) * 1e6))
        with self._lock:
            if self._fh is not None:
                self._fh.write(stamp + bytes(packet))
                self.packets_ += 1

    def close(self) -> Path:
        """Flush, fsync and rename into place; returns the final path."""
        with self._lock:
            if self._fh is None:
                return self.path
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None
            os.chmod(self._tmp, 0o644)
            os.replace(self._tmp, self.path)
        return self.path

