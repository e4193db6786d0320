"""MAVProxy (``mavproxy.py``) as an outside client: started without a console, its output read line by line.

``--target-system`` is given so that the ``--cmd`` commands, which MAVProxy runs
before the first HEARTBEAT, load into the vehicle's own item lists (without it
they go to system 0's and the vehicle's requests find nothing to send).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
STOP_TIMEOUT_S = 10.0


def available() -> bool:
    """Whether MAVProxy is installed (the ``test`` extra)."""
    return Path(MAVPROXY).is_file()


class MAVProxyRun:
    """``mavproxy.py --master MASTER --non-interactive --cmd "C1; C2; ..."`` in ``workdir``.

    ``lines`` holds its output; :meth:`wait_for` waits until texts have appeared.
    """

    def __init__(self, master: str, commands=(), workdir: str | Path = ".", target_system: int = 1,
                 modules: str = "wp,fence,rally"):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.argv = [sys.executable, MAVPROXY, f"--master={master}", "--non-interactive",
                     f"--target-system={target_system}", "--target-component=1",
                     f"--state-basedir={self.workdir}", f"--default-modules={modules}"]
        if commands:
            self.argv.append("--cmd=" + "; ".join(commands))
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._proc: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None

    def __enter__(self) -> "MAVProxyRun":
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self._proc = subprocess.Popen(self.argv, cwd=self.workdir, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True, env=env)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        for line in self._proc.stdout:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def seen(self, text: str) -> bool:
        return any(text in line for line in self.lines)

    def wait_for(self, *texts: str, timeout: float = 30.0) -> bool:
        """Wait until every text has appeared in a line (False on timeout or exit)."""
        end = time.monotonic() + timeout
        with self._changed:
            while not all(self.seen(t) for t in texts):
                left = end - time.monotonic()
                if left <= 0 or self._proc.poll() is not None:
                    return all(self.seen(t) for t in texts)
                self._changed.wait(min(left, 0.2))
        return True

    def __exit__(self, *exc) -> None:
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._reader.join(STOP_TIMEOUT_S)

    def output(self) -> str:
        return "\n".join(self.lines)
