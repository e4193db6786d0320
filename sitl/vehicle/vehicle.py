"""One simulated autopilot: UDP endpoint, message dispatch, commands, telemetry (issue 5 items 1-4, 6).

A :class:`SimVehicle` owns a UDP socket on 127.0.0.1 but no thread: a
:class:`~sitl.vehicle.fleet.SimFleet` drives every vehicle from one selector
loop (``on_readable`` for datagrams, ``service`` for physics, timers and
telemetry). Incoming datagrams go through the rx faults, then a parser per
peer address (so random bytes from one peer cannot corrupt another's
packets); outgoing packets are encoded once and sent to every peer heard from
(and to ``config.out_addresses``) through the tx faults.
"""

from __future__ import annotations

import math
import socket
import threading
import time
import traceback

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.protocol import FRAME_GLOBAL, FRAME_GLOBAL_INT, MAV_TYPE_FIXED_WING, MAV_TYPE_QUADROTOR, MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MissionItem, deg_to_int

from sitl.vehicle.config import VehicleConfig
from sitl.vehicle.faults import DelayQueue, Faults
from sitl.vehicle.fence import breached, parse_fence
from sitl.vehicle.mission_server import MissionServer
from sitl.vehicle.navigator import Navigator
from sitl.vehicle.params import Params
from sitl.vehicle.signing import VerifyingMAVLink, make_signing

# MAV_RESULT
RESULT_ACCEPTED, RESULT_TEMP_REJECTED, RESULT_DENIED, RESULT_UNSUPPORTED, RESULT_FAILED = 0, 1, 2, 3, 4
FORCE_ARM_MAGIC = 21196
COPTER_ARMABLE_MODES = frozenset({"STABILIZE", "ALT_HOLD", "LOITER", "GUIDED"})
AUTOPILOT_ARDUPILOTMEGA = 3
CAPABILITIES = (1 | 2 | 4 | 8 | 256 | 8192 | 16384 | 32768)  # MISSION_FLOAT/INT, PARAM_FLOAT, COMMAND_INT,
# SET_POSITION_TARGET_GLOBAL_INT, MAVLINK2, MISSION_FENCE, MISSION_RALLY
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0  # "V4.7.0-dev"
SENSORS = 1 | 2 | 4 | 8 | 32 | (1 << 21)  # gyro, accel, mag, baro, GPS, AHRS
SENSOR_GEOFENCE = 1 << 20
SENSOR_AHRS = 1 << 21
SENSOR_PREARM = 1 << 28
# params (0-based) that must be finite numbers for each command (NaN = "unused" elsewhere)
COMMAND_FINITE_PARAMS = {400: (0,), 176: (0, 1), 300: (0,), 224: (0,), 178: (0, 1), 22: (6,), 511: (0, 1),
                         512: (0,), 179: (0,), 192: (4, 5, 6)}
MAX_PEERS = 32
MAX_DATAGRAMS_PER_READ = 256
MAX_STEPS_PER_SERVICE = 400
FENCE_CHECK_S = 0.1
# default telemetry intervals (simulation seconds), ArduPilot-like stream rates
DEFAULT_INTERVALS = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "GPS_RAW_INT": 0.5, "GLOBAL_POSITION_INT": 0.1, "ATTITUDE": 0.1,
    "VFR_HUD": 0.25, "MISSION_CURRENT": 1.0, "HOME_POSITION": 5.0, "FENCE_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
    "SYSTEM_TIME": 1.0,
}
MSG_IDS = {"HEARTBEAT": 0, "SYS_STATUS": 1, "GPS_RAW_INT": 24, "ATTITUDE": 30, "GLOBAL_POSITION_INT": 33,
           "MISSION_CURRENT": 42, "VFR_HUD": 74, "AUTOPILOT_VERSION": 148, "FENCE_STATUS": 162,
           "HOME_POSITION": 242, "EXTENDED_SYS_STATE": 245, "SYSTEM_TIME": 2}
MSG_NAMES = {v: k for k, v in MSG_IDS.items()}


class _Events:
    """Navigator callbacks -> MAVLink messages."""

    def __init__(self, v: "SimVehicle"):
        self.v = v

    def reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED (single slot, notes: "In flight")."""
        self.v.reached_log.append((self.v.nav.t, seq))
        self.v.send(mavlink.MAVLink_mission_item_reached_message(seq))

    def text(self, msg: str, severity: int = 6) -> None:
        """STATUSTEXT."""
        self.v.statustext(msg, severity)

    def current(self, seq: int) -> None:
        """MISSION_CURRENT when the current item changes."""
        self.v.send(self.v._mission_current())

    def landed(self) -> None:
        """ArduPilot disarms after landing."""
        v = self.v
        if v.nav.armed:
            v.nav.disarm()
            v.statustext("Disarming motors", 6)


class SimVehicle:
    """A simulated ArduPilot-like autopilot on one UDP port (see the package docstring for conventions)."""

    def __init__(self, config: VehicleConfig | None = None, base_port: int = 14560, speedup: float = 1.0,
                 faults: Faults | None = None):
        self.config = config or VehicleConfig()
        cfg = self.config
        self.sysid = cfg.sysid
        self.compid = 1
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
                                    self._storage_ready, self._mission_changed)
        self.intervals = {MSG_IDS[k]: v for k, v in DEFAULT_INTERVALS.items()}
        self.next_due: dict[int, float] = {}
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
        self._wall0 = time.monotonic()
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat, "COMMAND_LONG": self._on_command_long, "COMMAND_INT": self._on_command_int,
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
            return self.server.items(2)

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

    def _storage_ready(self) -> bool:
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

    def statustext(self, text: str, severity: int = 6) -> None:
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
        self._telemetry()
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
        if not self._booted_text and self._storage_ready() and nav.t >= self.config.first_heartbeat_s:
            self._booted_text = True
            self.statustext("ArduPilot Ready", 6)
        if not self._ekf_text and self.ekf_ready() and nav.t >= self.config.first_heartbeat_s:
            self._ekf_text = True
            self.statustext("EKF3 IMU0 is using GPS", 6)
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
            self.statustext("Fence Breached", 2)
            self.fence_breached = True
            self.send(self._fence_status())
        elif not b and self.fence_breached:
            self.fence_breached = False
            self.statustext("Fence breach cleared", 6)
            self.send(self._fence_status())

    def _mission_changed(self, mission_type: int) -> None:
        if mission_type == MISSION_TYPE_MISSION:
            self.nav.set_items(self.server.items(MISSION_TYPE_MISSION))
        elif mission_type == MISSION_TYPE_FENCE:
            self.fence_zones, self.fence_error = parse_fence(self.server.items(MISSION_TYPE_FENCE))
            self.fence_breached = False

    # ---- telemetry --------------------------------------------------------------------
    def _telemetry(self) -> None:
        t = self.nav.t
        if t < self.config.first_heartbeat_s:
            return
        floor = self.speedup / max(self.config.telemetry_max_wall_hz, 1e-3)
        for mid, iv in self.intervals.items():
            if iv is None or iv <= 0:
                continue
            due = self.next_due.get(mid, 0.0)
            if t + 1e-9 < due:
                continue
            if mid == 162 and not self.fence_zones:
                continue
            self.next_due[mid] = max(due + max(iv, floor), t) if due else t + max(iv, floor)
            msg = self.build(mid)
            if msg is not None:
                self.send(msg)

    def build(self, mid: int):
        """The message with id ``mid`` for the current state (None when not available)."""
        name = MSG_NAMES.get(mid)
        fn = getattr(self, f"_{name.lower()}", None) if name else None
        return fn() if fn else None

    def _custom_mode(self) -> int:
        return self.nav.modes[self.nav.mode]

    def _heartbeat(self):
        nav = self.nav
        base = 1 | 16  # CUSTOM_MODE_ENABLED | STABILIZE_ENABLED
        if nav.mode in ("AUTO", "GUIDED", "RTL", "LAND", "LOITER"):
            base |= 8
        if nav.mode == "AUTO":
            base |= 4
        if nav.armed:
            base |= 128
        status = 1 if not self._storage_ready() else (4 if nav.armed else 3)
        vtype = MAV_TYPE_FIXED_WING if self.config.vehicle_type == "plane" else MAV_TYPE_QUADROTOR
        return mavlink.MAVLink_heartbeat_message(vtype, AUTOPILOT_ARDUPILOTMEGA, base, self._custom_mode(), status, 3)

    def _sys_status(self):
        present = SENSORS | SENSOR_PREARM | (SENSOR_GEOFENCE if self.fence_zones else 0)
        health = present
        if self.fence_breached:
            health &= ~SENSOR_GEOFENCE
        if not self.ekf_ready():
            health &= ~(SENSOR_AHRS | SENSOR_PREARM)
        if self._prearm_failure() is not None:
            health &= ~SENSOR_PREARM
        return mavlink.MAVLink_sys_status_message(present, present, health, 200, 12600, 1000, 90, 0, 0, 0, 0, 0, 0)

    def _pos_ints(self):
        s = self.nav.state
        if not self.ekf_ready():
            return 0, 0
        return deg_to_int(s.lat), deg_to_int(s.lon)

    def _global_position_int(self):
        s = self.nav.state
        lat, lon = self._pos_ints()
        return mavlink.MAVLink_global_position_int_message(
            int(self.nav.t * 1000) & 0xFFFFFFFF, lat, lon, int(round(s.alt * 1000)),
            int(round((s.alt - self.home[2]) * 1000)), int(round(s.vn * 100)), int(round(s.ve * 100)),
            int(round(-s.vz * 100)), int(round(s.yaw * 100)) % 36000)

    def _gps_raw_int(self):
        s = self.nav.state
        lat, lon = self._pos_ints()
        fix = 3 if self.ekf_ready() else 1
        cog = int(round(math.degrees(math.atan2(s.ve, s.vn)) * 100)) % 36000
        return mavlink.MAVLink_gps_raw_int_message(int(self.nav.t * 1e6), fix, lat, lon, int(round(s.alt * 1000)),
                                                   121, 200, int(round(s.groundspeed * 100)), cog, 10)

    def _attitude(self):
        s = self.nav.state
        roll = math.atan(s.turn_rate * math.pi / 180 * s.speed / 9.80665) if self.config.vehicle_type == "plane" \
            else 0.0
        pitch = -math.radians(min(30.0, s.accel * 4.0)) if self.config.vehicle_type == "copter" else 0.0
        yaw = math.radians(((s.yaw + 180.0) % 360.0) - 180.0)
        return mavlink.MAVLink_attitude_message(int(self.nav.t * 1000) & 0xFFFFFFFF, roll, pitch, yaw, 0, 0, 0)

    def _vfr_hud(self):
        s = self.nav.state
        gs = s.groundspeed
        return mavlink.MAVLink_vfr_hud_message(gs, gs, int(s.yaw) % 360, 50 if self.nav.armed else 0,
                                               s.alt, s.vz)

    def _home_position(self):
        if not self.ekf_ready():
            return None  # ArduPilot: no home before the EKF has a position ("AHRS: waiting for home")
        h = self.home
        return mavlink.MAVLink_home_position_message(deg_to_int(h[0]), deg_to_int(h[1]), int(round(h[2] * 1000)),
                                                     0, 0, 0, [1, 0, 0, 0], 0, 0, 0, int(self.nav.t * 1e6))

    def _mission_current(self):
        nav = self.nav
        return mavlink.MAVLink_mission_current_message(nav.current, nav.total, nav.mission_state,
                                                       1 if nav.mode == "AUTO" else 0)

    def _fence_status(self):
        return mavlink.MAVLink_fence_status_message(1 if self.fence_breached else 0, self.fence_breach_count,
                                                    3 if self.fence_breached else 0, self.fence_breach_time, 0)

    def _extended_sys_state(self):
        landed = 1 if self.nav.landed else 2
        return mavlink.MAVLink_extended_sys_state_message(0, landed)

    def _system_time(self):
        """SYSTEM_TIME: the simulated UTC (utc_start + sim time) that NAV_DELAY's time of day uses."""
        return mavlink.MAVLink_system_time_message(int(self.utc_now() * 1e6), int(self.nav.t * 1000) & 0xFFFFFFFF)

    def _autopilot_version(self):
        return mavlink.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                         [0] * 8, 0x1209, 0x5740, self.sysid)

    def _home_item(self) -> MissionItem:
        h = self.home
        return MissionItem(command=16, frame=FRAME_GLOBAL, x=deg_to_int(h[0]), y=deg_to_int(h[1]),
                           z=float(round(h[2], 2)))

    # ---- commands -----------------------------------------------------------------
    def _ack(self, msg, command: int, result: int) -> None:
        self.send(mavlink.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                      msg.get_srcComponent()))

    def _for_me(self, msg) -> bool:
        return msg.target_system in (0, self.sysid)

    def _on_command_long(self, msg) -> None:
        if not self._for_me(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        res = self._command(msg.command, p, frame=None, msg=msg)
        if res is not None:
            self._ack(msg, msg.command, res)

    def _on_command_int(self, msg) -> None:
        if not self._for_me(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        res = self._command(msg.command, p, frame=msg.frame, msg=msg)
        if res is not None:
            self._ack(msg, msg.command, res)

    def _prearm_failure(self) -> str | None:
        if not self.ekf_ready():
            return "Need Position Estimate"
        if self.config.require_mission_to_arm and len(self.mission) <= 1:
            return "No mission loaded"
        if self.fence_error:
            return self.fence_error
        return None

    def _set_mode(self, name: str) -> bool:
        return self.nav.set_mode(name, needs_mission_start=self.config.auto_needs_mission_start)

    def _command(self, cmd: int, p, frame, msg) -> int | None:
        """Execute one COMMAND_LONG/COMMAND_INT; the MAV_RESULT (None when already acknowledged)."""
        needs = COMMAND_FINITE_PARAMS.get(cmd, ())
        if any(not math.isfinite(p[i]) for i in needs):
            return RESULT_DENIED
        return self._command_checked(cmd, p, frame, msg)

    def _command_checked(self, cmd: int, p, frame, msg) -> int | None:
        nav = self.nav
        if cmd == 400:  # COMPONENT_ARM_DISARM
            if p[0] >= 0.5:
                if nav.armed:
                    return RESULT_ACCEPTED
                force = math.isfinite(p[1]) and int(p[1]) == FORCE_ARM_MAGIC
                if self.config.vehicle_type == "copter" and nav.mode not in COPTER_ARMABLE_MODES and not force:
                    self.statustext("Arm: Mode not armable", 3)  # ArduCopter: not in AUTO, RTL, LAND, BRAKE
                    return RESULT_FAILED
                why = self._prearm_failure() if not force else None
                if why:
                    self.statustext(f"PreArm: {why}", 3)
                    return RESULT_FAILED
                nav.arm()
                self.statustext("Arming motors", 6)
                return RESULT_ACCEPTED
            if not nav.armed:
                return RESULT_ACCEPTED
            if not nav.landed and not (math.isfinite(p[1]) and int(p[1]) == FORCE_ARM_MAGIC):
                return RESULT_FAILED
            nav.disarm()
            self.statustext("Disarming motors", 6)
            return RESULT_ACCEPTED
        if cmd == 176:  # DO_SET_MODE
            name = nav.mode_names.get(int(p[1])) if int(p[0]) & 1 else None
            if name is None:
                return RESULT_UNSUPPORTED
            return RESULT_ACCEPTED if self._set_mode(name) else RESULT_FAILED
        if cmd == 300:  # MISSION_START
            return RESULT_ACCEPTED if nav.start_mission(int(p[0])) else RESULT_FAILED
        if cmd == 224:  # DO_SET_MISSION_CURRENT
            return RESULT_ACCEPTED if nav.set_current(int(p[0])) else RESULT_FAILED
        if cmd == 178:  # DO_CHANGE_SPEED
            return RESULT_ACCEPTED if nav.speed_change(int(p[0]), p[1]) else RESULT_FAILED
        if cmd == 22:  # NAV_TAKEOFF
            return RESULT_ACCEPTED if nav.takeoff(float(p[6])) else RESULT_FAILED
        if cmd == 20:
            return RESULT_ACCEPTED if self._set_mode("RTL") else RESULT_FAILED
        if cmd == 21:
            return RESULT_ACCEPTED if self._set_mode("LAND") else RESULT_FAILED
        if cmd == 17:
            return RESULT_ACCEPTED if self._set_mode("LOITER") else RESULT_FAILED
        if cmd == 511:  # SET_MESSAGE_INTERVAL
            mid, us = int(p[0]), p[1]
            if mid not in MSG_NAMES or mid == 148:
                return RESULT_UNSUPPORTED
            self.intervals[mid] = None if us < 0 else (DEFAULT_INTERVALS.get(MSG_NAMES[mid], 1.0) if us == 0
                                                          else max(us / 1e6, 0.001))
            self.next_due.pop(mid, None)
            return RESULT_ACCEPTED
        if cmd == 512:  # REQUEST_MESSAGE
            out = self.build(int(p[0]))
            if out is None:
                return RESULT_UNSUPPORTED
            self._ack(msg, cmd, RESULT_ACCEPTED)
            self.send(out)
            return None
        if cmd == 520:  # REQUEST_AUTOPILOT_CAPABILITIES
            self._ack(msg, cmd, RESULT_ACCEPTED)
            self.send(self._autopilot_version())
            return None
        if cmd == 179:  # DO_SET_HOME
            if not nav.landed:
                return RESULT_FAILED
            if p[0] >= 0.5:
                s = nav.state
                self.home = (s.lat, s.lon, s.alt)
            else:
                lat, lon = (p[4] / 1e7, p[5] / 1e7) if frame is not None else (p[4], p[5])
                if not all(map(math.isfinite, (lat, lon, p[6]))) or abs(lat) > 90 or abs(lon) > 180 \
                        or not -1000.0 <= p[6] <= 10000.0:
                    return RESULT_DENIED
                self.home = (lat, lon, float(p[6]))
            nav.home = self.home
            self.send(self._home_position())
            return RESULT_ACCEPTED
        if cmd == 192:  # DO_REPOSITION (GUIDED go-to)
            if nav.mode != "GUIDED" and not self._set_mode("GUIDED"):
                return RESULT_FAILED
            lat, lon = (p[4] / 1e7, p[5] / 1e7) if frame is not None else (p[4], p[5])
            alt = p[6] if frame in (None, FRAME_GLOBAL, FRAME_GLOBAL_INT) and frame is not None \
                else self.home[2] + p[6]
            ok = nav.set_guided_target(lat, lon, alt, 0.0, 0.0, 0.0, True, False)
            return RESULT_ACCEPTED if ok else RESULT_FAILED
        return RESULT_UNSUPPORTED

    def _on_set_mode(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        name = self.nav.mode_names.get(int(msg.custom_mode))
        if name is not None:
            self._set_mode(name)

    def _on_mission_set_current(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        self.nav.set_current(msg.seq)
        self.send(self._mission_current())

    def _on_position_target(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        mask = msg.type_mask
        use_pos = not (mask & 0x7) == 0x7
        use_vel = not (mask & 0x38) == 0x38
        alt = msg.alt if msg.coordinate_frame in (FRAME_GLOBAL, FRAME_GLOBAL_INT) else self.home[2] + msg.alt
        if mask & 0x4:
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
        if msg.type == 6:  # MAV_TYPE_GCS
            self.last_gcs_heartbeat = self.nav.t
            if self.gcs_failsafe:
                self.gcs_failsafe = False
                self.statustext("GCS Failsafe Cleared", 6)

    def _check_gcs_failsafe(self) -> None:
        """FS_GCS_ENABLE / FS_GCS_TIMEOUT (ArduCopter's GCS failsafe; value 2 resumes the mission in AUTO)."""
        action = int(self.params.get("FS_GCS_ENABLE", 0.0) or 0)
        nav = self.nav
        if not action or self.last_gcs_heartbeat is None or self.gcs_failsafe or not nav.armed or nav.landed:
            return
        if nav.t - self.last_gcs_heartbeat <= self.params.get("FS_GCS_TIMEOUT", 5.0):
            return
        self.gcs_failsafe = True
        self.statustext("GCS Failsafe", 2)
        mode = {1: "RTL", 2: "AUTO", 5: "LAND", 7: "BRAKE"}.get(action, "RTL")
        if mode == "AUTO" and nav.mode == "AUTO":
            return
        if not self._set_mode(mode) and mode == "AUTO":
            self._set_mode("RTL")

    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self.send(mavlink.MAVLink_timesync_message(int(time.monotonic() * 1e9), msg.ts1))
