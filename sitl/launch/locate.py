"""Where ArduPilot SITL is and which ports its instances take (notes: "Running SITL", ``docs/ardupilot.md``).

- the ``arducopter`` / ``arduplane`` binary: given, else ``$ARDUPILOT_SITL``, else on PATH
  (:func:`resolve_binary`);
- the base parameter file(s) for ``--defaults``: given, else ``$ARDUPILOT_DEFAULTS``, else
  ArduPilot's shipped file next to a binary in ``build/sitl/bin`` (:func:`resolve_defaults`);
- instance N (``-I N``) listens on TCP 5760+10N (SERIAL0), 5762+10N and 5763+10N
  (:func:`instance_ports`); :func:`find_free_instances` finds a block of instances whose
  ports are all free.
"""

from __future__ import annotations

import os
import shutil
import socket
from pathlib import Path
from typing import Sequence

from sitl.launch.errors import SITLError, SITLInputError

BINARY_ENV = "ARDUPILOT_SITL"
DEFAULTS_ENV = "ARDUPILOT_DEFAULTS"
BINARY_NAMES = {"copter": "arducopter", "plane": "arduplane"}
MODELS = {"copter": "+", "plane": "plane"}
#: where ArduPilot ships the default parameter files, relative to the source tree
SHIPPED_DEFAULTS = {"copter": "Tools/autotest/default_params/copter.parm",
                    "plane": "Tools/autotest/models/plane.parm"}

BASE_PORT = 5760           # SERIAL0 of instance 0 (notes: 5760+10N)
PORT_STRIDE = 10           # -I N adds 10*N to every port
SERIAL_OFFSETS = (0, 2, 3)  # SERIAL0, SERIAL1, SERIAL2 TCP ports relative to 5760+10N
MAX_INSTANCE = (65535 - BASE_PORT - max(SERIAL_OFFSETS)) // PORT_STRIDE
UDP_BASE_PORT = 14552      # --serial1 udpclient:127.0.0.1:14552+10*k when link='udp'
HOST = "127.0.0.1"


def instance_ports(instance: int) -> tuple[int, ...]:
    """TCP ports of instance N: SERIAL0/1/2 at 5760/5762/5763 + 10N (notes: "Ports of instance N")."""
    base = BASE_PORT + PORT_STRIDE * int(instance)
    return tuple(base + off for off in SERIAL_OFFSETS)


def port_free(port: int) -> bool:
    """Whether TCP ``port`` can be bound on every interface now (SITL binds 0.0.0.0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("0.0.0.0", port))  # SITL's listeners bind 0.0.0.0 (notes)
        except OSError:
            return False
    return True


def find_free_instances(count: int, start: int = 0) -> int:
    """First instance number N >= start such that the TCP ports of N .. N+count-1 are all free."""
    n = int(start)
    while n + count - 1 <= MAX_INSTANCE:
        bad = [i for i in range(n, n + count) if not all(port_free(p) for p in instance_ports(i))]
        if not bad:
            return n
        n = bad[-1] + 1
    raise SITLError(f"no block of {count} free SITL instance numbers from -I {start} (ports {BASE_PORT}+10N)")


def resolve_binary(binary: str | os.PathLike | None, vehicle: str = "copter") -> Path:
    """The SITL executable: the given path or name, else ``$ARDUPILOT_SITL``, else ``arducopter``/``arduplane`` on PATH.

    Raises :class:`SITLInputError` listing everything looked for.
    """
    looked: list[str] = []
    candidates: list[tuple[str, str]] = []
    if binary not in (None, ""):
        candidates.append(("--ardupilot", str(binary)))
    elif os.environ.get(BINARY_ENV):
        candidates.append((f"${BINARY_ENV}", os.environ[BINARY_ENV]))
    else:
        looked.append(f"--ardupilot not given, ${BINARY_ENV} not set")
        candidates.append(("PATH", BINARY_NAMES[vehicle]))
    for source, cand in candidates:
        p = Path(cand).expanduser()
        if os.sep in cand or p.exists():
            if p.is_file() and os.access(p, os.X_OK):
                return p.resolve()
            why = "not executable" if p.is_file() else "no such file"
            looked.append(f"{source}={cand} ({why})")
        else:
            found = shutil.which(cand)
            if found:
                return Path(found).resolve()
            looked.append(f"{cand!r} on PATH (not found)")
    field = candidates[0][0] if candidates[0][0] != "PATH" else "--ardupilot"
    raise SITLInputError(None, field,
                         f"ArduPilot SITL binary not found: looked for {'; '.join(looked)}. Build it with "
                         f"'./waf configure --board sitl && ./waf {BINARY_NAMES[vehicle].replace('ardu', '')}' "
                         f"and pass --ardupilot build/sitl/bin/{BINARY_NAMES[vehicle]} or set ${BINARY_ENV}")


def resolve_defaults(defaults: str | os.PathLike | Sequence[str | os.PathLike] | None, binary: Path | None = None,
                     vehicle: str = "copter") -> tuple[Path, ...]:
    """The ``--defaults`` parameter file(s): given, else ``$ARDUPILOT_DEFAULTS``, else ArduPilot's shipped file
    next to a binary in ``build/sitl/bin``. Raises :class:`SITLInputError` naming what was looked for
    (SITL aborts when a defaults file is missing, notes "Running SITL")."""
    source = "--defaults"
    if defaults in (None, "") and os.environ.get(DEFAULTS_ENV):
        defaults, source = os.environ[DEFAULTS_ENV], f"${DEFAULTS_ENV}"
    if defaults in (None, ""):
        looked = [f"--defaults not given, ${DEFAULTS_ENV} not set"]
        if binary is not None:
            guess = binary.parent.parent.parent.parent / SHIPPED_DEFAULTS[vehicle]
            if guess.is_file():
                return (guess.resolve(),)
            looked.append(f"{guess} (not found)")
        raise SITLInputError(None, "defaults", f"ArduPilot parameter file not found: looked for {'; '.join(looked)}. "
                             f"Pass --defaults with ArduPilot's {SHIPPED_DEFAULTS[vehicle]}")
    items = defaults.split(",") if isinstance(defaults, str) else (
        [defaults] if isinstance(defaults, os.PathLike) else list(defaults))
    out = []
    for item in items:
        p = Path(item).expanduser()
        if not p.is_file():
            raise SITLInputError(str(p), source, "ArduPilot parameter file not found (SITL aborts without it)")
        out.append(p.resolve())
    return tuple(out)

