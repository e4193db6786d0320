"""One simulated autopilot: UDP endpoint, message dispatch, timers, failsafes (issue 5 items 1-4, 6).

A :class:`SimVehicle` owns a UDP socket on 127.0.0.1 but no thread: a
:class:`~sitl.vehicle.fleet.SimFleet` drives every vehicle from one selector
loop (``on_readable`` for datagrams, ``service`` for physics, timers and
telemetry). Incoming datagrams go through the rx faults, then a parser per
peer address (so random bytes from one peer cannot corrupt another's
packets); outgoing packets are encoded once and sent to every peer heard from
(and to ``config.out_addresses``) through the tx faults. Commands are
:mod:`sitl.vehicle.commands`, telemetry :mod:`sitl.vehicle.telemetry`, the
mission protocol :mod:`sitl.vehicle.mission_server`.
"""

from __future__ import annotations

import socket
import threading
import time
import traceback

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.protocol import (AMSL_FRAMES, CMD_NAV_WAYPOINT, COMP_ID_AUTOPILOT, FRAME_GLOBAL, MAV_TYPE_GCS,
                                   MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY,
                                   TYPEMASK_POSITION_IGNORE, TYPEMASK_VELOCITY_IGNORE, TYPEMASK_Z_IGNORE, MissionItem,
                                   deg_to_int)
from sitl.mavlink.signing import VerifyingMAVLink, make_signing
from sitl.vehicle.commands import VehicleCommands
from sitl.vehicle.config import VehicleConfig
from sitl.vehicle.faults import DelayQueue, Faults
from sitl.vehicle.fence import breached, parse_fence
from sitl.vehicle.mission_server import MissionServer
from sitl.vehicle.navigator import Navigator
from sitl.vehicle.params import Params
from sitl.vehicle.telemetry import Telemetry

MAX_PEERS = 32
MAX_DATAGRAMS_PER_READ = 256
MAX_STEPS_PER_SERVICE = 400
FENCE_CHECK_S = 0.1
SEVERITY_CRITICAL, SEVERITY_INFO = mavlink.MAV_SEVERITY_CRITICAL, mavlink.MAV_SEVERITY_INFO
#: FS_GCS_ENABLE -> the mode the GCS failsafe switches to (ArduCopter; anything else: RTL)
GCS_FAILSAFE_MODES = {1: "RTL", 2: "AUTO", 5: "LAND", 7: "BRAKE"}


class _Events:
    """Navigator callbacks -> MAVLink messages."""

    def __init__(self, v: "SimVehicle"):
        self.v = v

    def reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED (single slot, notes: "In flight")."""
        self.v.reached_log.append((self.v.nav.t, seq))
        self.v.send(mavlink.MAVLink_mission_item_reached_message(seq))

    def text(self, msg: str, severity: int) -> None:
        """STATUSTEXT."""
        self.v.statustext(msg, severity)

    def current(self, seq: int) -> None:
        """MISSION_CURRENT when the current item changes."""
        self.v.send(self.v.telemetry.mission_current())

    def landed(self) -> None:
        """ArduPilot disarms after landing."""
        v = self.v
        if v.nav.armed:
            v.nav.disarm()
            v.statustext("Disarming motors", SEVERITY_INFO)


class SimVehicle:
    """A simulated ArduPilot-like autopilot on one UDP port (see the package docstring for conventions)."""

    def __init__(self, config: VehicleConfig | None = None, base_port: int = 14560, speedup: float = 1.0,
                 faults: Faults | None = None):
        self.config = config or VehicleConfig()
        cfg = self.config
        self.sysid = cfg.sysid
        self.compid = COMP_ID_AUTOPILOT
        self.speedup = float(speedup)
        self.faults = faults or Faults(seed=cfg.seed)
        self.lock = threading.RLock()
        port = cfg.port if cfg.port is not None else (0 if base_port == 0 else base_port + cfg.sysid)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        try:
            self.sock.bind(("127.0.0.1", port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.signing = make_signing(cfg.signing_key) if cfg.signing_key else None
        self.mav = self._codec()  # the sender (sequence numbers, outgoing signatures)
        self.parsers: dict = {}
        self.peers: dict = {}  # addr -> last heard (wall)
        self.rx_queue = DelayQueue()
        self.tx_queue = DelayQueue()
        self.params = Params(cfg.vehicle_type, cfg.params, cfg.sysid)
        self.home = tuple(cfg.home)
        self.utc0 = cfg.utc_start if cfg.utc_start is not None else time.time()
        self.nav = Navigator(cfg.vehicle_type, self.params, self.home, _Events(self), clock_utc=self.utc_now)
        self.server = MissionServer(cfg, self.send, self.statustext, self._home_item, self._protocol_now,
                                    self.storage_ready, self._mission_changed)
        self.telemetry = Telemetry(self)
        self.commands = VehicleCommands(self)
        self.alive = True
        self.closed = False
        self.stats = {"rx_datagrams": 0, "rx_messages": 0, "rx_bad": 0, "rx_dropped": 0, "tx_messages": 0,
                      "tx_dropped": 0, "errors": 0}
        self.reached_log: list[tuple[float, int]] = []
        self.last_error: str | None = None
        self.router = None  # the fleet's: router(msg, addr, now) -> True when another vehicle took msg
        self.last_gcs_heartbeat: float | None = None  # sim time of the last GCS HEARTBEAT
        self.gcs_failsafe = False
        self.fence_zones, self.fence_error = [], None
        self.fence_breached = False
        self.fence_breach_count = 0
        self.fence_breach_time = 0
        self._t_fence = 0.0
        self._booted_text = False
        self._ekf_text = False
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat, "COMMAND_LONG": self.commands.on_command_long,
            "COMMAND_INT": self.commands.on_command_int,
            "SET_MODE": self._on_set_mode, "MISSION_SET_CURRENT": self._on_mission_set_current,
            "PARAM_REQUEST_LIST": self._on_param_list, "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set, "SET_POSITION_TARGET_GLOBAL_INT": self._on_position_target,
            "TIMESYNC": self._on_timesync, "REQUEST_DATA_STREAM": lambda m: None,
        }

    # ---- public API -----------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time (s since boot)."""
        return self.nav.t

    @property
    def mission(self) -> tuple[MissionItem, ...]:
        """Stored mission as a download returns it (home at seq 0)."""
        with self.lock:
            return self.server.items(MISSION_TYPE_MISSION)

    @property
    def fence(self) -> tuple[MissionItem, ...]:
        """Stored fence items."""
        with self.lock:
            return self.server.items(MISSION_TYPE_FENCE)

    @property
    def rally(self) -> tuple[MissionItem, ...]:
        """Stored rally items."""
        with self.lock:
            return self.server.items(MISSION_TYPE_RALLY)

    @property
    def state(self):
        """Kinematic state (lat, lon, alt AMSL, vn, ve, vz, yaw); read-only by convention."""
        return self.nav.state

    @property
    def position(self) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL)."""
        s = self.nav.state
        return (s.lat, s.lon, s.alt)

    @property
    def mode(self) -> str:
        """Flight mode name (ArduPilot's, e.g. "AUTO", "GUIDED")."""
        return self.nav.mode

    @property
    def armed(self) -> bool:
        """Whether the motors are armed."""
        return self.nav.armed

    def load_mission(self, items) -> None:
        """Store a mission directly (seq 0 = home, ignored), as if uploaded."""
        with self.lock:
            self.server.set_items(MISSION_TYPE_MISSION, list(items)[1:])

    def kill(self) -> None:
        """Stop answering and sending (vehicle lost); the airframe keeps flying its mode."""
        self.alive = False

    def revive(self) -> None:
        """Resume answering and sending after :meth:`kill`."""
        self.alive = True

    def utc_now(self) -> float:
        """Simulated UNIX time (utc_start + sim time)."""
        return self.utc0 + self.nav.t

    def close(self) -> None:
        """Close the socket (the fleet does this on stop)."""
        if not self.closed:
            self.closed = True
            self.sock.close()

    # ---- codec / IO -------------------------------------------------------------
    def _codec(self):
        m = VerifyingMAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        m.robust_parsing = True
        if self.signing is not None:
            m.signing = self.signing
        return m

    def _protocol_now(self) -> float:
        return self.sim_now() if self.config.protocol_clock == "sim" else time.monotonic()

    def sim_now(self) -> float:
        """Continuous simulation time (the fleet installs its clock; physics time otherwise)."""
        return self.nav.t

    def storage_ready(self) -> bool:
        """Whether the mission storage is ready (``storage_ready_s`` after boot)."""
        return self.nav.t >= self.config.storage_ready_s

    def ekf_ready(self) -> bool:
        """Whether the simulated EKF has a position (``ekf_ready_s`` after boot)."""
        return self.nav.t >= self.config.ekf_ready_s

    def on_readable(self, now: float) -> None:
        """Read every waiting datagram (called by the fleet's selector loop)."""
        for _ in range(MAX_DATAGRAMS_PER_READ):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.stats["rx_datagrams"] += 1
            if not self.alive:
                continue
            times = self.faults.schedule("rx", now)
            if not times:
                self.stats["rx_dropped"] += 1
            for t in times:
                if t <= now:
                    self._deliver(data, addr, now)
                else:
                    self.rx_queue.push(t, (data, addr))

    def _deliver(self, data: bytes, addr, now: float) -> None:
        parser = self.parsers.get(addr)
        if parser is None:
            if len(self.parsers) >= MAX_PEERS:
                oldest = min(self.peers, key=self.peers.get) if self.peers else next(iter(self.parsers))
                self.parsers.pop(oldest, None)
                self.peers.pop(oldest, None)
            parser = self.parsers[addr] = self._codec()
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - malformed input must never stop the vehicle
            self.stats["rx_bad"] += 1
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.stats["rx_bad"] += 1
                continue
            self.peers[addr] = now  # a valid packet: this address hears everything from now on
            self.stats["rx_messages"] += 1
            target = getattr(msg, "target_system", 0)
            if target not in (0, self.sysid) and self.router is not None and self.router(msg, addr, now):
                continue  # for another vehicle of the fleet (one GCS link, many system ids)
            try:
                self.handle(msg)
            except Exception:  # noqa: BLE001 - counted and kept for diagnosis, never fatal
                self.stats["errors"] += 1
                self.last_error = traceback.format_exc()

    def routed(self, msg, addr, now: float) -> None:
        """A message that reached another vehicle's port but is addressed to this one (MAVLink routing)."""
        if not self.alive:
            return
        self.peers[addr] = now
        try:
            self.handle(msg)
        except Exception:  # noqa: BLE001
            self.stats["errors"] += 1
            self.last_error = traceback.format_exc()

    def handle(self, msg) -> None:
        """Dispatch one decoded message."""
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
            return  # our own echo
        if self.server.handle(msg):
            return
        h = self._handlers.get(msg.get_type())
        if h is not None:
            h(msg)

    def send(self, msg) -> None:
        """Encode once and send to every peer and fixed out address (through the tx faults)."""
        if msg is None or not self.alive or self.closed or self.nav.t < self.config.first_heartbeat_s:
            return
        if not self.peers and not self.config.out_addresses:
            return
        try:
            buf = msg.pack(self.mav)
        except Exception:  # noqa: BLE001 - a value out of its field's range is a bug: counted, kept
            self.stats["errors"] += 1
            self.last_error = traceback.format_exc()
            return
        self.stats["tx_messages"] += 1
        now = time.monotonic()
        dests = list(self.peers) + list(self.config.out_addresses)
        for addr in dests:
            for t in self.faults.schedule("tx", now):
                if t <= now:
                    self._sendto(buf, addr)
                else:
                    self.tx_queue.push(t, (buf, addr))

    def _sendto(self, buf: bytes, addr) -> None:
        try:
            self.sock.sendto(buf, addr)
        except OSError:
            self.stats["tx_dropped"] += 1

    def statustext(self, text: str, severity: int = SEVERITY_INFO) -> None:
        """Send a STATUSTEXT (MAV_SEVERITY ``severity``, at most 50 characters)."""
        self.send(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def next_wakeup(self) -> float | None:
        """Earliest wall time a delayed datagram is due."""
        ts = [t for t in (self.rx_queue.next_time(), self.tx_queue.next_time()) if t is not None]
        d = self.server.next_deadline()
        if d is not None:
            if self.config.protocol_clock == "sim":
                d = time.monotonic() + (d - self.sim_now()) / self.speedup
            ts.append(d)
        return min(ts) if ts else None

    # ---- periodic work ------------------------------------------------------------
    def service(self, now: float, sim_target: float) -> None:
        """Delayed datagrams, physics up to ``sim_target``, protocol timers, telemetry, peer expiry."""
        for data, addr in self.rx_queue.pop_due(now):
            self._deliver(data, addr, now)
        dt = self.config.physics_dt_s
        steps = 0
        while self.nav.t + dt <= sim_target + 1e-9 and steps < MAX_STEPS_PER_SERVICE:
            self._step(dt)
            steps += 1
        self.server.update()
        self.telemetry.service()
        for buf, addr in self.tx_queue.pop_due(now):
            if self.alive:
                self._sendto(buf, addr)
        if self.peers:
            old = [a for a, t in self.peers.items() if now - t > self.config.peer_timeout_s]
            for a in old:
                self.peers.pop(a, None)
                self.parsers.pop(a, None)

    def _step(self, dt: float) -> None:
        nav = self.nav
        nav.step(dt)
        if not self._booted_text and self.storage_ready() and nav.t >= self.config.first_heartbeat_s:
            self._booted_text = True
            self.statustext("ArduPilot Ready", SEVERITY_INFO)
        if not self._ekf_text and self.ekf_ready() and nav.t >= self.config.first_heartbeat_s:
            self._ekf_text = True
            self.statustext("EKF3 IMU0 is using GPS", SEVERITY_INFO)
        if nav.t - self._t_fence >= FENCE_CHECK_S:
            self._t_fence = nav.t
            if self.fence_zones:
                self._check_fence()
            self._check_gcs_failsafe()

    def _check_fence(self) -> None:
        if not self.params.get("FENCE_ENABLE", 1.0):
            return
        s = self.nav.state
        b = breached(self.fence_zones, s.lat, s.lon) and not self.nav.landed
        if b and not self.fence_breached:
            self.fence_breach_count += 1
            self.fence_breach_time = int(self.nav.t * 1000)
            self.statustext("Fence Breached", SEVERITY_CRITICAL)
            self.fence_breached = True
            self.send(self.telemetry.fence_status())
        elif not b and self.fence_breached:
            self.fence_breached = False
            self.statustext("Fence breach cleared", SEVERITY_INFO)
            self.send(self.telemetry.fence_status())

    def _mission_changed(self, mission_type: int) -> None:
        if mission_type == MISSION_TYPE_MISSION:
            self.nav.set_items(self.server.items(MISSION_TYPE_MISSION))
        elif mission_type == MISSION_TYPE_FENCE:
            self.fence_zones, self.fence_error = parse_fence(self.server.items(MISSION_TYPE_FENCE))
            self.fence_breached = False

    def _home_item(self) -> MissionItem:
        h = self.home
        return MissionItem(command=CMD_NAV_WAYPOINT, frame=FRAME_GLOBAL, x=deg_to_int(h[0]), y=deg_to_int(h[1]),
                           z=float(round(h[2], 2)))

    def prearm_failure(self) -> str | None:
        """Why the vehicle may not arm now (ArduPilot's "PreArm: ..." reason), None when it may."""
        if not self.ekf_ready():
            return "Need Position Estimate"
        if self.config.require_mission_to_arm and len(self.mission) <= 1:
            return "No mission loaded"
        if self.fence_error:
            return self.fence_error
        return None

    def set_mode(self, name: str) -> bool:
        """Switch to the flight mode ``name`` (ArduPilot's name); False when refused."""
        return self.nav.set_mode(name, needs_mission_start=self.config.auto_needs_mission_start)

    # ---- other messages -------------------------------------------------------------
    def _on_set_mode(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        name = self.nav.mode_names.get(int(msg.custom_mode))
        if name is not None:
            self.set_mode(name)

    def _on_mission_set_current(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        self.nav.set_current(msg.seq)
        self.send(self.telemetry.mission_current())

    def _on_position_target(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        mask = msg.type_mask
        use_pos = not (mask & TYPEMASK_POSITION_IGNORE) == TYPEMASK_POSITION_IGNORE
        use_vel = not (mask & TYPEMASK_VELOCITY_IGNORE) == TYPEMASK_VELOCITY_IGNORE
        alt = msg.alt if msg.coordinate_frame in AMSL_FRAMES else self.home[2] + msg.alt
        if mask & TYPEMASK_Z_IGNORE:
            alt = self.nav.state.alt
        self.nav.set_guided_target(msg.lat_int / 1e7, msg.lon_int / 1e7, alt, msg.vx, msg.vy, -msg.vz,
                                   use_pos, use_vel)

    def _param_value(self, name: str):
        return mavlink.MAVLink_param_value_message(name.encode(), self.params[name], self.params.type_of(name),
                                                   len(self.params), self.params.index(name))

    def _on_param_list(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        for name in self.params.names():
            self.send(self._param_value(name))

    def _on_param_read(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        names = self.params.names()
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self.send(self._param_value(names[msg.param_index]))
        elif pid in names:
            self.send(self._param_value(pid))

    def _on_param_set(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if pid in self.params.names():
            self.params.set(pid, msg.param_value)
            self.send(self._param_value(pid))  # ArduPilot answers PARAM_SET with PARAM_VALUE

    def _on_heartbeat(self, msg) -> None:
        if msg.type == MAV_TYPE_GCS:
            self.last_gcs_heartbeat = self.nav.t
            if self.gcs_failsafe:
                self.gcs_failsafe = False
                self.statustext("GCS Failsafe Cleared", SEVERITY_INFO)

    def _check_gcs_failsafe(self) -> None:
        """FS_GCS_ENABLE / FS_GCS_TIMEOUT (ArduCopter's GCS failsafe; value 2 resumes the mission in AUTO)."""
        action = int(self.params.get("FS_GCS_ENABLE", 0.0) or 0)
        nav = self.nav
        if not action or self.last_gcs_heartbeat is None or self.gcs_failsafe or not nav.armed or nav.landed:
            return
        if nav.t - self.last_gcs_heartbeat <= self.params.get("FS_GCS_TIMEOUT", 5.0):
            return
        self.gcs_failsafe = True
        self.statustext("GCS Failsafe", SEVERITY_CRITICAL)
        mode = GCS_FAILSAFE_MODES.get(action, "RTL")
        if mode == "AUTO" and nav.mode == "AUTO":
            return
        if not self.set_mode(mode) and mode == "AUTO":
            self.set_mode("RTL")

    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self.send(mavlink.MAVLink_timesync_message(int(time.monotonic() * 1e9), msg.ts1))
