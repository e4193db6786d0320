"""Launch ArduPilot SITL instances for missionplan's vehicles and tear them down (issue 7, part 2).

Written against the facts in ``docs/ardupilot.md`` ("Running SITL"):

- one ``arducopter`` / ``arduplane`` process per vehicle (:mod:`sitl.launch.locate` finds the
  binary and the base parameter file), each in its own working directory (it writes
  ``eeprom.bin``, ``logs/``, ``terrain/``), with ``-I N`` (ports 5760+10N, 5762+10N,
  5763+10N), ``--home LAT,LON,ALT,YAW``, ``--speedup``, ``--sysid``, ``--model``, ``-w``,
  ``--serial0 tcp:0`` (boot without waiting for a client) and ``--defaults BASE[,EXTRA]``
  where EXTRA is a parameter file written with the parameters the mission needs
  (:mod:`sitl.launch.parameters`);
- SITL exits when its parent dies, so this process stays its parent; every
  instance runs in its own process group and :meth:`ArduPilotSITL.stop`
  sends SIGTERM, then SIGKILL, to each group (also from ``atexit``, the
  context manager and on KeyboardInterrupt);
- readiness is checked over MAVLink on SERIAL0, per instance (:mod:`sitl.launch.readiness`:
  HEARTBEAT, mission storage, EKF able to arm). The probe connection is closed afterwards
  (a TCP port takes one client at a time), and :attr:`ArduPilotSITL.connections` gives the
  addresses for the uploader and the monitor (``tcp:127.0.0.1:5760+10N``, or ``udpin:``
  with ``link='udp'``). The probe also sets SERIAL0's message rates
  (:data:`sitl.launch.readiness.READINESS_STREAMS_HZ`), which ArduPilot keeps for later clients;
- ``missionplan sim --ardupilot [PATH] --defaults PARMFILE`` (:mod:`missionplan.cli.sim`) and
  ``missionplan demo --sim ardupilot`` (:meth:`ArduPilotSITL.from_missions`) use it.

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
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from missionplan.core.fileio import atomic_write_text
from missionplan.export.mission import VehicleMission
from sitl.mavlink.protocol import MAV_TYPE_FIXED_WING

from sitl.launch.errors import SITLError, SITLSpeedWarning, SITLTimeoutError
from sitl.launch.locate import (BINARY_NAMES, HOST, MAX_INSTANCE, MODELS, PORT_STRIDE, UDP_BASE_PORT,
                                find_free_instances, instance_ports, port_free, resolve_binary, resolve_defaults)
from sitl.launch.parameters import SITLHome, format_parm, homes_from_missions, mission_params
from sitl.launch.readiness import CONNECT_RETRY_S, InstanceReadiness, ReadinessProbe

START_TIMEOUT_S = 30.0     # spawn -> first HEARTBEAT on SERIAL0
READY_TIMEOUT_S = 180.0    # wait_ready default: EKF takes ~40 s of sim time after boot
CLOCK_MEASURE_S = 2.5      # wait_ready reads on up to this long after ready to see each clock for that long
SPEEDUP_WARN_FRACTION = 0.95  # warn below this fraction of --speedup: 2 % slower drifts 50 s over a 2,500 s flight
TERM_GRACE_S = 5.0         # SIGTERM -> SIGKILL
PORT_RACE_RETRIES = 3      # first_instance='auto': relaunch on the next free ports after a lost bind race
KILL_WAIT_S = 3.0          # after SIGKILL
OUTPUT_TAIL_LINES = 12     # lines of SITL output quoted in errors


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
    probe: ReadinessProbe | None = None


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
    telemetry_rates : {MAVLink message id: Hz} added to :data:`~sitl.launch.readiness.READINESS_STREAMS_HZ`
        (what SERIAL0 streams to the clients that connect after the readiness probe).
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
            busy = [p for p in instance_ports(i) if not port_free(p)]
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
        inst.probe = ReadinessProbe(inst.home, instance_ports(inst.instance)[0], inst.t0,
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

