"""Launch ArduPilot SITL instances for missionplan's vehicles (issue 7, part 2).

Written against the facts in ``docs/ardupilot.md`` ("Running SITL"):

- one ``arducopter`` / ``arduplane`` process per vehicle, each in its own
  working directory (it writes ``eeprom.bin``, ``logs/``, ``terrain/``),
  with ``-I N`` (ports 5760+10N, 5762+10N, 5763+10N), ``--home
  LAT,LON,ALT,YAW``, ``--speedup``, ``--sysid``, ``--model``, ``-w``,
  ``--serial0 tcp:0`` (boot without waiting for a client) and ``--defaults
  BASE[,EXTRA]`` where EXTRA is a parameter file this module writes with the
  parameters the mission needs (speed limits, see :func:`mission_params`);
- SITL exits when its parent dies, so this process stays its parent; every
  instance runs in its own process group and :meth:`ArduPilotSITL.stop`
  sends SIGTERM, then SIGKILL, to each group (also from ``atexit``, the
  context manager and on KeyboardInterrupt);
- readiness is checked over MAVLink on SERIAL0, per instance: TCP connect,
  the first HEARTBEAT of the right system id, mission storage ready (a
  one-item upload probe that is no longer refused with NO_SPACE), and the EKF
  able to arm (SYS_STATUS pre-arm health bit plus EKF_STATUS_REPORT position
  flags, or a position fix when the vehicle sends no EKF report). The probe
  connection is closed afterwards (a TCP port takes one client at a time),
  and :attr:`ArduPilotSITL.connections` gives the addresses for the uploader
  and the monitor (``tcp:127.0.0.1:5760+10N``, or ``udpin:`` with
  ``link='udp'``). The probe also sets SERIAL0's message rates
  (:data:`TELEMETRY_RATES_HZ`), which ArduPilot keeps for later clients;
- :func:`add_sim_arguments` / :func:`run_sim` are ``missionplan sim
  --ardupilot [PATH] --defaults PARMFILE``; :meth:`ArduPilotSITL.from_missions`
  is what ``missionplan demo --sim ardupilot`` uses.

The logic is tested against ``tests/helpers/fake_arducopter.py``, which behaves as
the notes describe; ``tests/flight/test_ardupilot_flight.py`` and
``tests/flight/test_fly_ardupilot.py`` run on real SITL when ``$ARDUPILOT_SITL`` is
set. ``docs/ardupilot-sitl.md`` records the runs on ArduCopter V4.7.0-dev
SITL built from source (readiness times, uploads, flights), and why each
instance's clock rate is measured while waiting (:class:`SITLSpeedWarning`):
an instance that cannot keep ``--speedup`` keeps its own, slower clock.

Example::

    with ArduPilotSITL("arducopter", "copter.parm",
                       vehicles=[(1, -35.3632, 149.1652, 584.0, 0.0)], speedup=10) as sitl:
        sitl.wait_ready(timeout=120)
        conns = sitl.connections   # {1: 'tcp:127.0.0.1:5760'}
"""

from __future__ import annotations

import atexit
import math
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from missionplan.core.errors import InputError
from missionplan.core.fileio import atomic_write_text
from sitl.mavlink.protocol import CMD_NAV_WAYPOINT, FRAME_GLOBAL, MAV_TYPE_FIXED_WING, deg_to_int
from missionplan.export.mission import VehicleMission

# ------------------------------------------------------------------ constants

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

START_TIMEOUT_S = 30.0     # spawn -> first HEARTBEAT on SERIAL0
READY_TIMEOUT_S = 180.0    # wait_ready default: EKF takes ~40 s of sim time after boot
CONNECT_RETRY_S = 0.1      # between refused TCP connects while SITL boots
CONNECT_ATTEMPT_S = 1.0    # socket timeout of one connect attempt
STREAM_REQUEST_S = 3.0     # re-send the message-interval requests this often until SYS_STATUS flows
PROBE_INTERVAL_S = 0.5     # between mission-storage probes refused with NO_SPACE
PROBE_ACK_TIMEOUT_S = 2.0  # a probe with no answer is sent again after this
PREARM_INTERVAL_S = 1.0    # MAV_CMD_RUN_PREARM_CHECKS once a second (notes: retry arming once a second)
SPEEDUP_MIN_SPAN_S = 2.0   # achieved speedup: measured over at least this many wall seconds ...
SPEEDUP_MIN_SAMPLES = 8    # ... and from at least this many GLOBAL_POSITION_INTs
CLOCK_MEASURE_S = 2.5      # wait_ready reads on up to this long after ready to see each clock for that long
CLOCK_SAMPLES_KEEP = 2000  # (host, boot) samples of GLOBAL_POSITION_INT kept for that fit
SPEEDUP_WARN_FRACTION = 0.95  # warn below this fraction of --speedup: 2 % slower drifts 50 s over a 2,500 s flight
EKF_REPORT_GRACE_S = 10.0  # after this without EKF_STATUS_REPORT, a GPS position counts as the EKF being ready
TERM_GRACE_S = 5.0         # SIGTERM -> SIGKILL
PORT_RACE_RETRIES = 3      # first_instance='auto': relaunch on the next free ports after a lost bind race
KILL_WAIT_S = 3.0          # after SIGKILL
OUTPUT_TAIL_LINES = 12     # lines of SITL output quoted in errors
STATUSTEXT_KEEP = 20       # STATUSTEXTs kept per instance for diagnostics
GCS_SYSID, GCS_COMPID = 255, 190
HOME_YAW_MIN_M = 5.0       # homes_from_missions: ignore positions closer than this to home
_M_PER_DEG = 111_319.49    # metres per degree of latitude (for a bearing only)
AUTOPILOT_COMPID = 1

# MAVLink numbers used by the probe (kept here so this module reads alone)
_MAV_TYPE_GCS = 6
_MAV_AUTOPILOT_INVALID = 8
_ACK_ACCEPTED, _ACK_NO_SPACE = 0, 4
_MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
_EKF_ATTITUDE, _EKF_VEL_HORIZ, _EKF_POS_HORIZ_ABS = 1, 2, 16
_EKF_CONST_POS_MODE, _EKF_PRED_POS_HORIZ_ABS, _EKF_UNINITIALIZED = 128, 512, 1024
EKF_REQUIRED_FLAGS = _EKF_ATTITUDE | _EKF_VEL_HORIZ
EKF_POSITION_FLAGS = _EKF_POS_HORIZ_ABS | _EKF_PRED_POS_HORIZ_ABS  # either (ArduCopter's disarmed position check)
_CMD_SET_MESSAGE_INTERVAL, _CMD_RUN_PREARM_CHECKS = 511, 401
_MSG_SYS_STATUS, _MSG_GPS_RAW_INT, _MSG_GLOBAL_POSITION_INT, _MSG_MISSION_CURRENT = 1, 24, 33, 42
_MSG_EKF_STATUS_REPORT = 193
#: Message rates (Hz of sim time) the probe asks SERIAL0 for with SET_MESSAGE_INTERVAL. ArduPilot keeps them per
#: channel, not per TCP client, so the uploader and monitor that connect after the probe get this telemetry
#: without asking (SITL's SERIAL0 streams little by default; MAVProxy and QGC ask for streams themselves).
TELEMETRY_RATES_HZ = {_MSG_SYS_STATUS: 2.0, _MSG_EKF_STATUS_REPORT: 2.0, _MSG_GPS_RAW_INT: 1.0,
                      _MSG_GLOBAL_POSITION_INT: 4.0, _MSG_MISSION_CURRENT: 2.0}


# ------------------------------------------------------------------ errors


class SITLInputError(InputError):
    """The SITL binary or a parameter file is missing (bad input: CLI exit code 2)."""


class SITLError(RuntimeError):
    """SITL failed to start, exited early or did not become ready; names the instance and quotes its output."""


class SITLTimeoutError(SITLError):
    """An instance did not reach the next readiness stage in time."""


class SITLSpeedWarning(RuntimeWarning):
    """An instance's clock runs well below the requested speedup (see :attr:`ArduPilotSITL.warnings_`)."""


# ------------------------------------------------------------------ data


@dataclass(frozen=True)
class SITLHome:
    """Where one instance starts: ``--home LAT,LON,ALT,YAW`` (ALT metres AMSL, YAW compass deg, 0 = north)."""

    sysid: int
    lat: float
    lon: float
    alt_amsl_m: float
    yaw_deg: float = 0.0

    def arg(self) -> str:
        """The ``--home`` argument (notes: ``--home LAT,LON,ALT,YAW``)."""
        return f"{self.lat:.7f},{self.lon:.7f},{self.alt_amsl_m:.2f},{self.yaw_deg % 360.0:.1f}"


@dataclass(frozen=True)
class InstanceReadiness:
    """How one instance became ready (seconds since its launch); set by :meth:`ArduPilotSITL.wait_ready`."""

    sysid: int
    instance: int
    connection: str
    pid: int
    workdir: Path
    connected_s: float
    heartbeat_s: float
    storage_s: float
    ekf_s: float | None
    storage_refusals: int
    ready_text_seen: bool
    prearm_texts: tuple[str, ...] = ()
    statustexts: tuple[str, ...] = field(default=(), repr=False)
    #: vehicle-clock seconds per wall second seen while waiting (GLOBAL_POSITION_INT time_boot_ms), None if too short
    achieved_speedup: float | None = None


def compass_yaw_deg(heading_deg: float) -> float:
    """Plan heading (0 = east, CCW; spec "Headings") to compass yaw for ``--home`` (0 = north, CW)."""
    return (90.0 - float(heading_deg)) % 360.0


def mission_params(vehicle: str, speed_m_s: float | None) -> dict[str, float]:
    """Parameters that let the vehicle fly the planned cruise speed (notes: "Running SITL", last bullet).

    Copter: WPNAV_SPEED in cm/s; ANGLE_MAX raised above the stock 30 deg when
    the speed needs it (the stock quad tops out at about 10.3 m/s at 30 deg and
    flew 15 m/s at 45 deg: ``v ~ tan(angle)**0.685`` fitted to those two
    points, with 15 % margin, clamped to 30..70 deg). Plane: AIRSPEED_CRUISE
    in m/s, with AIRSPEED_MAX / AIRSPEED_MIN widened when the speed is outside
    the stock 9..22 m/s.
    """
    if speed_m_s is None:
        return {}
    v = float(speed_m_s)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"speed_m_s must be a positive number, got {speed_m_s!r}")
    if vehicle == "copter":
        params = {"WPNAV_SPEED": round(v * 100.0)}
        need = 1.15 * v
        if need > 10.3:
            tan_a = math.tan(math.radians(30.0)) * (need / 10.3) ** (1.0 / 0.685)
            angle = min(70.0, math.degrees(math.atan(tan_a)))
            params["ANGLE_MAX"] = int(math.ceil(angle)) * 100  # centidegrees, whole degrees
        return params
    if vehicle == "plane":
        params = {"AIRSPEED_CRUISE": round(v, 2)}
        if v > 22.0:
            params["AIRSPEED_MAX"] = round(v * 1.25, 1)
        if v < 9.0:
            params["AIRSPEED_MIN"] = round(max(v * 0.8, 1.0), 1)
        return params
    raise ValueError(f"vehicle must be one of {sorted(BINARY_NAMES)}, got {vehicle!r}")


def format_parm(params: Mapping[str, float]) -> str:
    """A parameter file as ``--defaults`` reads it: ``NAME VALUE`` per line."""
    lines = ["# written by missionplan (sitl/launch/ardupilot_sitl.py): parameters the mission needs"]
    for name, value in params.items():
        if not name or any(c.isspace() for c in name):
            raise ValueError(f"bad parameter name {name!r}")
        fval = float(value)
        lines.append(f"{name} {int(fval) if fval.is_integer() else repr(fval)}")
    return "\n".join(lines) + "\n"


def instance_ports(instance: int) -> tuple[int, ...]:
    """TCP ports of instance N: SERIAL0/1/2 at 5760/5762/5763 + 10N (notes: "Ports of instance N")."""
    base = BASE_PORT + PORT_STRIDE * int(instance)
    return tuple(base + off for off in SERIAL_OFFSETS)


def _port_free(port: int) -> bool:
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
        bad = [i for i in range(n, n + count) if not all(_port_free(p) for p in instance_ports(i))]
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


def homes_from_missions(missions: Iterable[VehicleMission]) -> list[SITLHome]:
    """One :class:`SITLHome` per mission: seq 0 (home, AMSL), yawed along the first leg flown.

    The yaw is the compass bearing from home to the first later position more
    than HOME_YAW_MIN_M away (the start cell, or the first leg when home is the start cell).
    """
    homes = []
    for vm in missions:
        h = vm.home
        yaw = 0.0
        coslat = math.cos(math.radians(h.lat))
        for it in vm.mission[1:]:
            if not it.is_nav or (it.x == 0 and it.y == 0):
                continue
            dn = (it.lat - h.lat) * _M_PER_DEG
            de = (it.lon - h.lon) * _M_PER_DEG * coslat
            if math.hypot(dn, de) > HOME_YAW_MIN_M:
                yaw = math.degrees(math.atan2(de, dn)) % 360.0
                break
        homes.append(SITLHome(int(vm.vehicle_id), h.lat, h.lon, float(h.z), yaw))
    return homes


# ------------------------------------------------------------------ readiness probe


class _Probe:
    """MAVLink readiness checks of one instance over its SERIAL0 TCP port (notes: "Running SITL").

    A non-blocking state machine: ``connect`` -> ``heartbeat`` -> ``storage``
    -> ``ekf`` -> ``ready``; :meth:`poll` advances it without blocking.
    """

    def __init__(self, home: SITLHome, port: int, t0: float, require_ekf: bool = True,
                 telemetry_rates: Mapping[int, float] | None = None):
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        self.m = mavlink2
        self.home, self.port, self.t0 = home, port, t0
        self.require_ekf = require_ekf
        rates = dict(TELEMETRY_RATES_HZ)
        rates.update(telemetry_rates or {})
        for needed in (_MSG_SYS_STATUS, _MSG_EKF_STATUS_REPORT, _MSG_GLOBAL_POSITION_INT):
            if rates.get(needed, 0) <= 0:
                rates[needed] = TELEMETRY_RATES_HZ[needed]  # the readiness checks read these
        self.telemetry_rates = rates
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        self.sock: socket.socket | None = None
        self.phase = "connect"
        self.next_connect = 0.0
        self.times: dict[str, float] = {}
        self.refusals = 0
        self.ready_text = False
        self.texts: list[str] = []
        self.prearm: list[str] = []
        self.probe_sent_at: float | None = None
        self.item_sent = False
        self.next_probe = 0.0
        self.next_streams = 0.0
        self.streams_at: float | None = None
        self.next_prearm = 0.0
        self.prearm_enabled = False
        self.prearm_healthy = False
        self.sys_status_seen = False
        self.ekf_flags: int | None = None
        self.position_fix = False
        self.last_ack: int | None = None
        self.clock: list[tuple[float, float]] = []  # (host s, vehicle boot s) since boot

    def clock_span(self) -> float:
        """Host seconds over which the vehicle clock has been seen since boot."""
        return self.clock[-1][0] - self.clock[0][0] if self.clock else 0.0

    def achieved_speedup(self) -> float | None:
        """Vehicle-clock seconds per host second between the first and the latest timestamped message."""
        if len(self.clock) < SPEEDUP_MIN_SAMPLES or self.clock_span() < SPEEDUP_MIN_SPAN_S:
            return None
        h, b = (list(x) for x in zip(*self.clock))
        hm, bm = sum(h) / len(h), sum(b) / len(b)  # least-squares slope: robust to one late receive
        return sum((x - hm) * (y - bm) for x, y in zip(h, b)) / sum((x - hm) ** 2 for x in h)

    # -- socket
    def fileno(self) -> int:
        """The socket's descriptor (for select)."""
        return self.sock.fileno()

    def _send(self, msg) -> None:
        try:
            self.sock.sendall(msg.pack(self.mav))
        except OSError:
            self._drop()

    def _drop(self) -> None:
        self.close()
        if self.phase != "ready":
            self.phase = "connect"

    def close(self) -> None:
        """Close the probe's connection (the stage reached is kept)."""
        if self.sock is not None:
            try:
                self.sock.close()
            except OSError:
                pass
        self.sock = None

    def _mark(self, stage: str, now: float) -> None:
        self.times.setdefault(stage, now - self.t0)

    def try_connect(self, now: float) -> bool:
        """One TCP connect attempt (refused while SITL boots); True once connected."""
        if self.sock is not None:
            return True
        if now < self.next_connect:
            return False
        try:
            s = socket.create_connection((HOST, self.port), timeout=CONNECT_ATTEMPT_S)
        except OSError:
            self.next_connect = now + CONNECT_RETRY_S
            return False
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        self.sock = s
        self.sys_status_seen = False  # stream requests are per connection: ask again
        self.phase = "heartbeat" if "heartbeat" not in self.times else self.phase_after_heartbeat()
        self._mark("connected", now)
        return True

    def phase_after_heartbeat(self) -> str:
        """The next stage still to check once the vehicle has been heard."""
        if "storage" not in self.times:
            return "storage"
        return "ekf" if self.require_ekf and "ekf" not in self.times else "ready"

    # -- one step
    def poll(self, now: float) -> None:
        """Read what arrived, react, send what is due."""
        if self.sock is None:
            self.try_connect(now)
            if self.sock is None:
                return
        while self.sock is not None:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop()
                return
            if not data:
                self._drop()
                return
            for msg in self.mav.parse_buffer(data) or []:
                self._handle(msg, now)
        if self.sock is None or self.phase in ("connect", "heartbeat", "ready"):
            return
        if now >= self.next_streams and not self.sys_status_seen:
            self._request_streams(now)
            self.next_streams = now + STREAM_REQUEST_S
        if self.phase == "storage":
            if self.probe_sent_at is None and now >= self.next_probe:
                self._send(self.m.MAVLink_mission_count_message(self.home.sysid, AUTOPILOT_COMPID, 1, 0))
                self.probe_sent_at, self.item_sent = now, False
            elif self.probe_sent_at is not None and now - self.probe_sent_at > PROBE_ACK_TIMEOUT_S:
                self.probe_sent_at, self.next_probe = None, now
        elif self.phase == "ekf":
            if self._ekf_ok(now):
                self._mark("ekf", now)
                self.phase = "ready"
            elif now >= self.next_prearm:
                self._send(self.m.MAVLink_command_long_message(self.home.sysid, AUTOPILOT_COMPID,
                                                               _CMD_RUN_PREARM_CHECKS, 0, 0, 0, 0, 0, 0, 0, 0))
                self.next_prearm = now + PREARM_INTERVAL_S

    def _request_streams(self, now: float) -> None:
        """SET_MESSAGE_INTERVAL for every message of ``telemetry_rates`` (resent until SYS_STATUS flows)."""
        if self.streams_at is None:
            self.streams_at = now
        for msg_id, hz in self.telemetry_rates.items():
            interval_us = 1e6 / hz if hz > 0 else -1.0
            self._send(self.m.MAVLink_command_long_message(self.home.sysid, AUTOPILOT_COMPID,
                                                           _CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us,
                                                           0, 0, 0, 0, 0))

    def _ekf_ok(self, now: float) -> bool:
        """EKF able to arm: pre-arm checks pass and the EKF has an absolute position (notes: "Arming is refused")."""
        if self.prearm_enabled and not self.prearm_healthy:
            return False  # ArduPilot: present always, enabled when any ARMING_CHECK is on, healthy when passing
        if self.ekf_flags is not None:
            f = self.ekf_flags
            return ((f & EKF_REQUIRED_FLAGS) == EKF_REQUIRED_FLAGS and bool(f & EKF_POSITION_FLAGS)
                    and not f & (_EKF_CONST_POS_MODE | _EKF_UNINITIALIZED))
        # no EKF_STATUS_REPORT at all (yet): a position fix counts once the grace period is over
        return self.position_fix and self.streams_at is not None and now - self.streams_at > EKF_REPORT_GRACE_S

    def _handle(self, msg, now: float) -> None:
        if msg.get_srcSystem() != self.home.sysid:
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == _MAV_TYPE_GCS or msg.autopilot == _MAV_AUTOPILOT_INVALID:
                return
            if self.phase == "heartbeat":
                self._mark("heartbeat", now)
                self.phase = self.phase_after_heartbeat()
                self._request_streams(now)
                self.next_streams = now + STREAM_REQUEST_S
        elif kind == "STATUSTEXT":
            text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self.texts = (self.texts + [text])[-STATUSTEXT_KEEP:]
            if "ArduPilot Ready" in text:
                self.ready_text = True
            if text.startswith("PreArm"):
                if text not in self.prearm:
                    self.prearm = (self.prearm + [text])[-5:]
        elif kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            if self.phase == "storage" and self.probe_sent_at is not None and msg.seq == 0 \
                    and getattr(msg, "mission_type", 0) == 0:
                self._send(self.m.MAVLink_mission_item_int_message(
                    self.home.sysid, AUTOPILOT_COMPID, 0, FRAME_GLOBAL, CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                    deg_to_int(self.home.lat), deg_to_int(self.home.lon), float(self.home.alt_amsl_m), 0))
                self.item_sent = True
        elif kind == "MISSION_ACK":
            if self.phase != "storage" or self.probe_sent_at is None or getattr(msg, "mission_type", 0) != 0:
                return
            self.last_ack = msg.type
            if msg.type == _ACK_ACCEPTED and self.item_sent:
                self._mark("storage", now)
                self.phase = self.phase_after_heartbeat()
                self.probe_sent_at = None
            elif msg.type == _ACK_ACCEPTED:
                return  # an ACCEPTED before our item: not ours
            else:
                if msg.type == _ACK_NO_SPACE:
                    self.refusals += 1
                self.probe_sent_at, self.next_probe = None, now + PROBE_INTERVAL_S
        elif kind == "SYS_STATUS":
            self.sys_status_seen = True
            self.prearm_enabled = bool(msg.onboard_control_sensors_enabled & _MAV_SYS_STATUS_PREARM_CHECK)
            self.prearm_healthy = bool(msg.onboard_control_sensors_health & _MAV_SYS_STATUS_PREARM_CHECK)
        elif kind == "EKF_STATUS_REPORT":
            self.ekf_flags = int(msg.flags)
        elif kind == "GLOBAL_POSITION_INT":
            b = msg.time_boot_ms / 1000.0
            if not self.clock or b < self.clock[-1][1]:  # the first, or a reboot: start over
                self.clock = [(now, b)]
            elif b > self.clock[-1][1]:
                self.clock.append((now, b))
                if len(self.clock) > CLOCK_SAMPLES_KEEP:
                    del self.clock[0]
            self.position_fix = self.position_fix or (msg.lat != 0 or msg.lon != 0)
        elif kind == "GPS_RAW_INT":
            pass

    def waiting_for(self) -> str:
        """What this instance still waits for, in words (for timeout errors)."""
        if self.phase == "connect":
            return f"a TCP connection on {HOST}:{self.port}"
        if self.phase == "heartbeat":
            return f"the first HEARTBEAT from system {self.home.sysid}"
        if self.phase == "storage":
            ack = f", last MISSION_ACK {self.last_ack}" if self.last_ack is not None else ""
            return f"mission storage (upload probe refused {self.refusals} times with NO_SPACE{ack})"
        if self.phase == "ekf":
            bits = []
            if not self.sys_status_seen:
                bits.append("no SYS_STATUS")
            elif self.prearm_enabled and not self.prearm_healthy:
                bits.append("pre-arm checks failing")
            if self.ekf_flags is not None:
                bits.append(f"EKF flags 0x{self.ekf_flags:x}")
            elif not self.position_fix:
                bits.append("no position fix")
            last = f"; last: {self.prearm[-1]!r}" if self.prearm else ""
            return f"the EKF to be able to arm ({', '.join(bits) or 'no report'}{last})"
        return "nothing"


# ------------------------------------------------------------------ the launcher


@dataclass
class _Instance:
    home: SITLHome
    index: int
    instance: int
    workdir: Path
    argv: list[str]
    proc: subprocess.Popen | None = None
    log_path: Path | None = None
    log_file: object = None
    t0: float = 0.0
    probe: _Probe | None = None


class ArduPilotSITL:
    """One ArduPilot SITL process per vehicle, started, checked for readiness and torn down (issue 7, part 2).

    Parameters
    ----------
    binary : path or name of ``arducopter``/``arduplane`` (None: ``$ARDUPILOT_SITL``, then PATH).
    defaults : the base parameter file(s) for ``--defaults`` (None: ``$ARDUPILOT_DEFAULTS``, then ArduPilot's
        shipped file next to a ``build/sitl/bin`` binary).
    vehicles : :class:`SITLHome` or tuples ``(sysid, lat, lon, alt_amsl_m, yaw_deg)``;
        the k-th runs as ``-I first_instance+k``.
    speedup : ``--speedup``.
    vehicle : 'copter' (``--model +``) or 'plane' (``--model plane``).
    workdir : parent of the per-instance working directories (None: a temporary directory removed on stop).
    extra_params : parameters for every instance (override those from ``speed_m_s``).
    vehicle_params : {sysid: parameters} for single instances (override both; e.g. a mission's ``nav_params``).
    speed_m_s : planned cruise speed; adds :func:`mission_params`.
    first_instance : instance number of the first vehicle, or 'auto' for the first free block of ports.
    link : 'tcp' (``tcp:127.0.0.1:5760+10N``) or 'udp' (``--serial1 udpclient:127.0.0.1:P``, connection ``udpin:...``).
    udp_ports : UDP ports for link='udp' (default 14552+10k).
    wipe : pass ``-w`` (wipe eeprom; the storage probe uploads a one-item mission, harmless on a wiped vehicle).
    extra_args : more SITL arguments; env : more environment variables for the processes.
    telemetry_rates : {MAVLink message id: Hz} added to :data:`TELEMETRY_RATES_HZ` (what SERIAL0 streams to the
        clients that connect after the readiness probe).
    measure_clock_s : :meth:`wait_ready` watches each vehicle clock for this many wall seconds (reading on up
        to that long after the instance is ready) to measure its rate; 0: only while waiting anyway.

    Attributes (after :meth:`start` / :meth:`wait_ready`)
    -------------------------------------------------------
    instances_ : {sysid: instance number};  pids_ : {sysid: pid};  workdirs_ : {sysid: Path};
    readiness_ : {sysid: InstanceReadiness};  connections : {sysid: connection string};
    warnings_ : texts of :class:`SITLSpeedWarning` (instances whose clock ran below ``speedup``), also warned.
    """

    def __init__(self, binary=None, defaults=None, vehicles: Sequence[SITLHome | tuple] = (), speedup: float = 1.0,
                 vehicle: str = "copter", workdir: str | os.PathLike | None = None,
                 extra_params: Mapping[str, float] | None = None, speed_m_s: float | None = None,
                 vehicle_params: Mapping[int, Mapping[str, float]] | None = None,
                 first_instance: int | str = 0, link: str = "tcp", udp_ports: Sequence[int] | None = None,
                 wipe: bool = True, extra_args: Sequence[str] = (), env: Mapping[str, str] | None = None,
                 telemetry_rates: Mapping[int, float] | None = None, measure_clock_s: float = CLOCK_MEASURE_S):
        if vehicle not in BINARY_NAMES:
            raise ValueError(f"vehicle must be one of {sorted(BINARY_NAMES)}, got {vehicle!r}")
        if link not in ("tcp", "udp"):
            raise ValueError(f"link must be 'tcp' or 'udp', got {link!r}")
        homes = [v if isinstance(v, SITLHome) else SITLHome(*v) for v in vehicles]
        if not homes:
            raise ValueError("vehicles: at least one vehicle is needed")
        ids = [h.sysid for h in homes]
        if len(set(ids)) != len(ids) or not all(1 <= int(i) <= 255 for i in ids):
            raise ValueError(f"vehicles: system ids must be distinct and in 1..255, got {ids}")
        if not (math.isfinite(float(speedup)) and float(speedup) > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup!r}")
        if udp_ports is not None and len(udp_ports) != len(homes):
            raise ValueError(f"udp_ports: need {len(homes)} ports, got {len(udp_ports)}")
        self.binary, self.defaults, self.vehicles = binary, defaults, tuple(homes)
        self.speedup, self.vehicle, self.workdir = float(speedup), vehicle, workdir
        self.extra_params = dict(extra_params or {})
        self.vehicle_params = {int(k): dict(v) for k, v in (vehicle_params or {}).items()}
        unknown = sorted(set(self.vehicle_params) - set(ids))
        if unknown:
            raise ValueError(f"vehicle_params: no vehicle with system id {unknown}")
        self.speed_m_s, self.first_instance, self.link = speed_m_s, first_instance, link
        self.udp_ports = tuple(udp_ports) if udp_ports is not None else None
        self.wipe, self.extra_args, self.env = wipe, tuple(extra_args), dict(env or {})
        self.telemetry_rates = dict(telemetry_rates or {})
        self.measure_clock_s = float(measure_clock_s)
        self._instances: list[_Instance] = []
        self._tmpdir: Path | None = None
        self._started = False
        self._atexit_registered = False
        self.warnings_: list[str] = []

    # -- construction helpers
    @classmethod
    def from_missions(cls, missions: Sequence[VehicleMission], binary=None, defaults=None, **kwargs) -> "ArduPilotSITL":
        """Instances for exported missions: home = seq 0, sysid = vehicle id, type and cruise speed from the mission,
        each mission's recommended ``meta['nav_params']`` (mission builder) as that instance's parameters, and
        ``first_instance='auto'`` unless given (free ports; read :attr:`connections`)."""
        missions = list(missions)
        if not missions:
            raise ValueError("missions: at least one is needed")
        kinds = {("plane" if m.vehicle_type in ("plane", "fixed_wing", MAV_TYPE_FIXED_WING) else "copter")
                 for m in missions}
        if len(kinds) != 1:
            raise ValueError(f"missions mix vehicle types {sorted(kinds)}; launch one ArduPilotSITL per type")
        kwargs.setdefault("vehicle", kinds.pop())
        kwargs.setdefault("first_instance", "auto")  # a mission run does not care which ports: take free ones
        kwargs.setdefault("speed_m_s", max(float(m.cruise_speed_m_s) for m in missions))
        nav = {int(m.vehicle_id): dict(m.meta.get("nav_params") or {}) for m in missions if m.meta.get("nav_params")}
        if nav and "vehicle_params" not in kwargs:
            kwargs["vehicle_params"] = nav
        return cls(binary, defaults, homes_from_missions(missions), **kwargs)

    # -- the command line
    def _resolve(self) -> tuple[Path, tuple[Path, ...]]:
        binary = resolve_binary(self.binary, self.vehicle)
        return binary, resolve_defaults(self.defaults, binary, self.vehicle)

    def params(self, sysid: int | None = None) -> dict[str, float]:
        """The parameters written to instance ``sysid``'s ``missionplan.parm`` (loaded after the base file):
        :func:`mission_params` of ``speed_m_s``, then ``extra_params``, then ``vehicle_params[sysid]``."""
        params = mission_params(self.vehicle, self.speed_m_s)
        params.update(self.extra_params)
        params.update(self.vehicle_params.get(sysid, {}))
        return params

    def command(self, k: int, binary: Path, defaults: Sequence[Path], instance: int,
                extra_parm: Path | None) -> list[str]:
        """argv of the k-th vehicle (notes: "Running SITL": options)."""
        home = self.vehicles[k]
        parm = ",".join(str(p) for p in (*defaults, *([extra_parm] if extra_parm else [])))
        argv = [str(binary), "-I", str(instance), "--model", MODELS[self.vehicle],
                "--speedup", f"{self.speedup:g}", "--home", home.arg(), "--sysid", str(home.sysid),
                "--defaults", parm, "--serial0", "tcp:0"]
        if self.link == "udp":
            argv += ["--serial1", f"udpclient:{HOST}:{self._udp_port(k)}"]
        if self.wipe:
            argv.append("-w")
        return argv + list(self.extra_args)

    def _udp_port(self, k: int) -> int:
        return self.udp_ports[k] if self.udp_ports is not None else UDP_BASE_PORT + PORT_STRIDE * k

    # -- lifecycle
    def start(self, timeout: float = START_TIMEOUT_S) -> "ArduPilotSITL":
        """Launch every instance and wait until each answers on SERIAL0 with a HEARTBEAT of its system id.

        Raises :class:`SITLInputError` (binary / parameter file missing), :class:`SITLError` (exited early, port
        taken) or :class:`SITLTimeoutError`; on any failure everything already started is torn down.
        """
        if self._started:
            return self
        binary, defaults = self._resolve()
        n = len(self.vehicles)
        first = find_free_instances(n) if self.first_instance == "auto" else int(self.first_instance)
        if first < 0 or first + n - 1 > MAX_INSTANCE:
            raise ValueError(f"first_instance {first}: instances must lie in 0..{MAX_INSTANCE}")
        for i in range(first, first + n):
            busy = [p for p in instance_ports(i) if not _port_free(p)]
            if busy:
                raise SITLError(f"SITL instance -I {i}: TCP port(s) {busy} already in use (another SITL running? "
                                f"pick another first instance, or 'auto')")
        if self.workdir is None:
            self._tmpdir = Path(tempfile.mkdtemp(prefix="missionplan-sitl-"))
            root = self._tmpdir
        else:
            root = Path(self.workdir)
            root.mkdir(parents=True, exist_ok=True)
        self._started = True
        if not self._atexit_registered:
            atexit.register(self.stop)
            self._atexit_registered = True
        deadline = time.monotonic() + float(timeout)
        try:
            for attempt in range(PORT_RACE_RETRIES + 1):
                try:
                    self._launch(first, binary, defaults, root)
                    self._run_probes(deadline, until="heartbeat", require_ekf=True)
                    return self
                except SITLError:
                    # 'auto': another process may have taken a port between our check and SITL's bind
                    if self.first_instance != "auto" or attempt == PORT_RACE_RETRIES or not self._lost_port_race():
                        raise
                    _terminate(self._instances)
                    self._instances = []
                    first = find_free_instances(n, start=first + n)
        except BaseException as exc:  # the error quotes sitl.log: keep it (not after Ctrl-C)
            self.stop(keep_workdir=not isinstance(exc, KeyboardInterrupt))
            raise
        return self

    def _launch(self, first: int, binary: Path, defaults: Sequence[Path], root: Path) -> None:
        """Spawn every instance, the k-th as ``-I first+k`` in ``root/sysid<id>``."""
        for k, home in enumerate(self.vehicles):
            wd = (root / f"sysid{home.sysid}").resolve()
            wd.mkdir(parents=True, exist_ok=True)
            extra, params = None, self.params(home.sysid)
            if params:
                extra = wd / "missionplan.parm"
                atomic_write_text(extra, format_parm(params))
            inst = _Instance(home, k, first + k, wd, self.command(k, binary, defaults, first + k, extra))
            self._spawn(inst)
            self._instances.append(inst)

    def _lost_port_race(self) -> bool:
        """An instance exited because a port was taken ("bind failed", AP_HAL_SITL/UARTDriver.cpp)."""
        for inst in self._instances:
            if inst.proc.poll() is not None:
                try:
                    if "bind failed" in inst.log_path.read_text(errors="replace"):
                        return True
                except OSError:
                    pass
        return False

    def _spawn(self, inst: _Instance) -> None:
        inst.log_path = inst.workdir / "sitl.log"
        inst.log_file = open(inst.log_path, "wb")
        env = dict(os.environ)
        env.update(self.env)
        try:
            inst.proc = subprocess.Popen(inst.argv, cwd=inst.workdir, stdin=subprocess.DEVNULL, stdout=inst.log_file,
                                         stderr=subprocess.STDOUT, env=env, start_new_session=True)
        except OSError as exc:
            inst.log_file.close()
            raise SITLError(f"cannot run {inst.argv[0]}: {exc}") from None
        inst.t0 = time.monotonic()
        inst.probe = _Probe(inst.home, instance_ports(inst.instance)[0], inst.t0,
                            telemetry_rates=self.telemetry_rates)

    def wait_ready(self, timeout: float = READY_TIMEOUT_S, require_ekf: bool = True) -> dict[int, InstanceReadiness]:
        """Wait until every instance is ready: HEARTBEAT, mission storage, and (``require_ekf``) EKF able to arm.

        Closes the probe connections (one TCP client per port) and returns :attr:`readiness_`.
        Raises :class:`SITLError` when an instance exits, :class:`SITLTimeoutError` naming the stage it is stuck in.
        """
        if not self._started:
            self.start()
        try:
            self._run_probes(time.monotonic() + float(timeout), until="ready", require_ekf=require_ekf)
        except BaseException as exc:  # the error quotes sitl.log: keep it (not after Ctrl-C)
            self.stop(keep_workdir=not isinstance(exc, KeyboardInterrupt))
            raise
        self.readiness_ = {}
        for inst in self._instances:
            p = inst.probe
            p.close()
            self.readiness_[inst.home.sysid] = InstanceReadiness(
                inst.home.sysid, inst.instance, self._connection(inst), inst.proc.pid, inst.workdir,
                p.times["connected"], p.times["heartbeat"], p.times["storage"], p.times.get("ekf"),
                p.refusals, p.ready_text, tuple(p.prearm), tuple(p.texts), p.achieved_speedup())
        self.warnings_ = self._speed_warnings()
        for text in self.warnings_:
            warnings.warn(text, SITLSpeedWarning, stacklevel=2)
        return self.readiness_

    def _speed_warnings(self) -> list[str]:
        """Instances whose clock ran well below ``--speedup`` while waiting (the machine cannot sustain it)."""
        slow = {sid: r.achieved_speedup for sid, r in self.readiness_.items()
                if r.achieved_speedup is not None and r.achieved_speedup < SPEEDUP_WARN_FRACTION * self.speedup}
        if not slow:
            return []
        got = ", ".join(f"sysid {sid} {v:.1f}x" for sid, v in sorted(slow.items()))
        return [f"ArduPilot SITL runs slower than --speedup {self.speedup:g} ({got}): each instance then keeps "
                f"its own clock, the vehicles' clocks drift apart and time keeping and the report's timing "
                f"suffer; use a lower speedup"]

    def _run_probes(self, deadline: float, until: str, require_ekf: bool) -> None:
        pending = list(self._instances)
        ready_at: dict[int, float] = {}
        for inst in pending:
            inst.probe.require_ekf = require_ekf
            p = inst.probe
            if p.phase == "ready" and require_ekf and "ekf" not in p.times and p.sock is None:
                inst.probe.phase = "connect"  # asked for more than last time: reconnect
        while True:
            now = time.monotonic()
            for inst in pending:
                self._check_alive(inst)
                inst.probe.poll(now)
            if until == "heartbeat":  # identity: something answers on the port *and* it is our system id
                pending = [i for i in pending if "heartbeat" not in i.probe.times]
            else:
                for i in pending:
                    if i.probe.phase == "ready":
                        ready_at.setdefault(id(i), now)
                # ready, but its clock seen for too short a time to tell its rate: read on a little (bounded)
                pending = [i for i in pending if i.probe.phase != "ready" or (
                    i.probe.sock is not None and i.probe.clock_span() < self.measure_clock_s
                    and now - ready_at[id(i)] < self.measure_clock_s)]
            if not pending or all(id(i) in ready_at for i in pending) and now > deadline:
                return
            if now > deadline:
                inst = pending[0]
                stuck = "; ".join(f"sysid {i.home.sysid} (-I {i.instance}) waits for {i.probe.waiting_for()}"
                                  for i in pending)
                raise SITLTimeoutError(f"ArduPilot SITL not {'started' if until == 'heartbeat' else 'ready'} "
                                       f"after {now - inst.t0:.1f} s: {stuck}{self._tail(inst)}")
            socks = [i.probe for i in pending if i.probe.sock is not None]
            if socks:
                select.select(socks, [], [], 0.05)
            else:
                time.sleep(min(0.05, CONNECT_RETRY_S))

    def check_alive(self) -> None:
        """Raise :class:`SITLError` (naming the instance, quoting its output) if any instance has exited."""
        for inst in self._instances:
            self._check_alive(inst)

    def _check_alive(self, inst: _Instance) -> None:
        rc = inst.proc.poll()
        if rc is not None:
            raise SITLError(f"ArduPilot SITL for sysid {inst.home.sysid} (-I {inst.instance}) exited with code "
                            f"{rc} after {time.monotonic() - inst.t0:.1f} s; command: {' '.join(inst.argv)}"
                            f"{self._tail(inst)}")

    def _tail(self, inst: _Instance) -> str:
        try:
            lines = inst.log_path.read_text(errors="replace").splitlines()[-OUTPUT_TAIL_LINES:]
        except OSError:
            lines = []
        body = "\n  ".join(lines) if lines else "(no output)"
        return f"\n  last output of {inst.log_path}:\n  {body}"

    def _connection(self, inst: _Instance) -> str:
        if self.link == "udp":
            return f"udpin:{HOST}:{self._udp_port(inst.index)}"
        return f"tcp:{HOST}:{instance_ports(inst.instance)[0]}"

    @property
    def connections(self) -> dict[int, str]:
        """{sysid: 'tcp:127.0.0.1:5760+10N'} (or 'udpin:127.0.0.1:P'); closes the probe connections so they are free."""
        for inst in self._instances:
            inst.probe.close()
        return {inst.home.sysid: self._connection(inst) for inst in self._instances}

    @property
    def instances_(self) -> dict[int, int]:
        """{sysid: SITL instance number N} (``-I N``; ports 5760+10N)."""
        return {i.home.sysid: i.instance for i in self._instances}

    @property
    def pids_(self) -> dict[int, int]:
        """{sysid: pid} of the running instances (each the leader of its own process group)."""
        return {i.home.sysid: i.proc.pid for i in self._instances if i.proc is not None}

    @property
    def workdirs_(self) -> dict[int, Path]:
        """{sysid: working directory} (eeprom.bin, logs/, sitl.log, missionplan.parm)."""
        return {i.home.sysid: i.workdir for i in self._instances}

    def alive(self) -> dict[int, bool]:
        """Whether each instance's process is still running."""
        return {i.home.sysid: i.proc is not None and i.proc.poll() is None for i in self._instances}

    def output(self, sysid: int) -> str:
        """Everything instance ``sysid`` printed so far."""
        inst = next(i for i in self._instances if i.home.sysid == sysid)
        return inst.log_path.read_text(errors="replace")

    def stop(self, keep_workdir: bool = False) -> None:
        """Tear every instance down: SIGTERM to its process group, SIGKILL after TERM_GRACE_S; idempotent.

        A temporary working directory is removed unless ``keep_workdir`` (kept after a failed start)."""
        insts, self._instances = self._instances, []
        _terminate(insts)
        self._started = False
        if self._atexit_registered:
            atexit.unregister(self.stop)
            self._atexit_registered = False
        if self._tmpdir is not None and not keep_workdir:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
        self._tmpdir = None
        self._keep = insts  # for diagnostics after stop (pids, workdirs)

    def __enter__(self) -> "ArduPilotSITL":
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stop(keep_workdir=exc_type is not None and not issubclass(exc_type, KeyboardInterrupt))

    def __del__(self):  # last resort; stop() is idempotent
        try:
            if self._instances:
                self.stop()
        except Exception:
            pass


def _terminate(insts: Sequence[_Instance]) -> None:
    """Close the probes, SIGTERM every instance's process group, SIGKILL what is left after TERM_GRACE_S, reap."""
    for inst in insts:
        if inst.probe is not None:
            inst.probe.close()
    _signal_groups([i.proc for i in insts if i.proc is not None], signal.SIGTERM)
    deadline = time.monotonic() + TERM_GRACE_S
    for inst in insts:
        if inst.proc is not None:
            try:
                inst.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    _signal_groups([i.proc for i in insts if i.proc is not None], signal.SIGKILL)
    for inst in insts:
        if inst.proc is not None:
            try:
                inst.proc.wait(timeout=KILL_WAIT_S)
            except subprocess.TimeoutExpired:
                pass
        if inst.log_file is not None:
            inst.log_file.close()


def _signal_groups(procs: Sequence[subprocess.Popen], sig: int) -> None:
    """Send ``sig`` to each process's group (each instance runs in its own session; a group may outlive its leader)."""
    for proc in procs:
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


# ------------------------------------------------------------------ `missionplan sim --ardupilot`

#: `missionplan sim` options that only the built-in simulator has (their "off" values)
_BUILTIN_ONLY = {"loss": 0.0, "dup": 0.0, "reorder": 0.0, "latency_ms": 0.0, "jitter_ms": 0.0,
                 "signing_key": None, "ardupilot_like": False}


def add_sim_arguments(parser) -> None:
    """The ``missionplan sim`` options of the ArduPilot SITL path (issue 7.2)."""
    g = parser.add_argument_group("ArduPilot SITL (instead of the built-in simulator)")
    g.add_argument("--ardupilot", nargs="?", const="", default=None, metavar="PATH",
                   help=f"run ArduPilot SITL: the arducopter/arduplane binary (default ${BINARY_ENV}, then PATH)")
    g.add_argument("--defaults", default=None, metavar="PARMFILE",
                   help=f"SITL parameter file(s), comma-separated (default ${DEFAULTS_ENV}, then ArduPilot's "
                        f"{SHIPPED_DEFAULTS['copter']} next to build/sitl/bin)")
    g.add_argument("--first-instance", default="0", metavar="N|auto",
                   help="SITL instance (-I) of the first vehicle; ports 5760+10N (default 0; auto: first free)")
    g.add_argument("--sitl-workdir", default=None, metavar="DIR",
                   help="keep the instances' working directories (eeprom.bin, logs, sitl.log) under DIR")
    g.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="extra SITL parameter for every instance; repeatable")
    g.add_argument("--ready-timeout", type=float, default=READY_TIMEOUT_S, metavar="S",
                   help=f"wait at most S wall seconds for the instances to be ready (default {READY_TIMEOUT_S:g})")


def _sim_options(args, homes) -> dict:
    """ArduPilotSITL keyword arguments from parsed ``missionplan sim`` options; InputError on bad ones."""
    for name, off in _BUILTIN_ONLY.items():
        if getattr(args, name, off) != off:
            raise InputError(None, f"--{name.replace('_', '-')}", "only for the built-in simulator, not with "
                             "--ardupilot (use 'missionplan relay' for a lossy link)")
    params = {}
    for text in args.param:
        name, sep, value = text.partition("=")
        try:
            params[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise InputError(None, "--param", f"expected NAME=VALUE, got {text!r}")
    first = args.first_instance
    if first != "auto":
        try:
            first = int(first)
        except ValueError:
            raise InputError(None, "--first-instance", f"expected a number or 'auto', got {first!r}") from None
        if not 0 <= first <= MAX_INSTANCE - len(homes) + 1:
            raise InputError(None, "--first-instance", f"must be within 0..{MAX_INSTANCE - len(homes) + 1}")
    outs = list(getattr(args, "out", []) or [])
    if len(outs) > 2:
        raise InputError(None, "--out", "at most 2 with --ardupilot (SITL's SERIAL1 and SERIAL2)")
    extra_args = []
    for k, out in enumerate(outs, start=1):
        host, _, port = out.rpartition(":")
        if not port.isdigit():
            raise InputError(None, "--out", f"expected HOST:PORT, got {out!r}")
        extra_args += [f"--serial{k}", f"udpclient:{host or HOST}:{int(port)}"]
    speed, yaws = None, {}
    if getattr(args, "scenario", None):
        from missionplan.core.scenario import load_scenario

        sc = load_scenario(args.scenario)
        speed = sc.flight.speed_m_s
        yaws = {v.id: compass_yaw_deg(v.start_heading_deg) for v in sc.vehicles if v.start_heading_deg is not None}
    vehicles = [SITLHome(int(sid), float(h[0]), float(h[1]), float(h[2]), yaws.get(int(sid), 0.0))
                for sid, h in homes]
    return dict(binary=args.ardupilot or None, defaults=args.defaults, vehicles=vehicles, speedup=args.speedup,
                vehicle=getattr(args, "vehicle_type", "copter"), workdir=args.sitl_workdir, extra_params=params,
                speed_m_s=speed, first_instance=first, extra_args=extra_args)


def run_sim(args, homes: Sequence[tuple[int, tuple[float, float, float]]], out=print) -> int:
    """``missionplan sim --ardupilot``: launch one SITL per vehicle, wait until ready, print the connections,
    run until Ctrl-C or ``--duration``, tear down. ``homes``: (sysid, (lat, lon, alt AMSL)) per vehicle."""
    from missionplan.core.errors import CommandError

    kwargs = _sim_options(args, homes)
    sitl = ArduPilotSITL(**kwargs)
    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _interrupt)  # SIGTERM tears down like Ctrl-C
    serving = False  # True once the instances are ready and announced: an interrupt then is the normal end
    try:
        with sitl:
            t0 = time.monotonic()
            out(f"launched {len(sitl.vehicles)} ArduPilot SITL instance(s) from -I {min(sitl.instances_.values())}; "
                f"waiting until ready (mission storage, EKF) ...", flush=True)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SITLSpeedWarning)  # printed below as one line
                ready = sitl.wait_ready(timeout=args.ready_timeout)
            out(f"ready after {time.monotonic() - t0:.1f} s", flush=True)
            for text in sitl.warnings_:
                out(f"warning: {text}", file=sys.stderr, flush=True)
            for sid, url in sitl.connections.items():
                r = ready[sid]
                port = url.rsplit(":", 1)[1]
                clock = "" if r.achieved_speedup is None else f", clock {r.achieved_speedup:.1f}x"
                out(f"vehicle {sid} ({sitl.vehicle}, -I {r.instance}, pid {r.pid}{clock}): connect with {url}  "
                    f"(MAVProxy: --master={url}; QGroundControl: TCP link 127.0.0.1 port {port})  "
                    f"workdir {r.workdir}", flush=True)
            serving = True
            out(f"speedup {sitl.speedup:g}; Ctrl-C to stop", flush=True)
            end = None if getattr(args, "duration", None) is None else time.monotonic() + args.duration
            while end is None or time.monotonic() < end:
                sitl.check_alive()
                time.sleep(0.2 if end is None else max(0.0, min(0.2, end - time.monotonic())))
    except KeyboardInterrupt:
        out("stopping" if serving else "interrupted before the instances were ready", file=sys.stderr)
        if not serving:
            raise  # the CLI reports it (exit code 130); the instances are already torn down
    except SITLError as exc:
        raise CommandError(str(exc)) from None
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    out("all SITL instances stopped", flush=True)
    return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt
