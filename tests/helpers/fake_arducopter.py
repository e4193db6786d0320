#!/usr/bin/env python3
"""A stand-in for ArduPilot's ``arducopter`` SITL binary, for the bridge's tests (issue 7, part 2).

It takes the same command line and behaves as ``docs/ardupilot.md``
("Running SITL", "Mission protocol") describes ArduCopter SITL, in MAVLink 2
over TCP (and ``--serialN udpclient:HOST:PORT``):

- ``-I N`` binds SERIAL0/1/2 on TCP 5760/5762/5763 + 10N (0.0.0.0, one client
  at a time, re-listens after a disconnect); ``--serial0 tcp:0:wait`` (the
  default) blocks boot until a client connects, ``tcp:0`` does not;
- aborts when a ``--defaults`` file is missing; reads the parameters of all
  of them (later files win) and answers PARAM_REQUEST_READ;
- writes ``eeprom.bin`` (and ``logs/``) into its working directory; ``-w`` wipes it;
- first HEARTBEAT about 1 s after boot (a client connecting at once sees it
  ~1 s after connecting, as the notes observed), then 1 Hz (sim time); other
  telemetry only as requested (SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM),
  at sim-time rates, kept per serial port across clients (ArduPilot's channels);
- mission storage not ready for the first ~2 s (sim time): MISSION_COUNT > 0
  gets MISSION_ACK NO_SPACE and STATUSTEXT "Only 0 items are supported";
  then STATUSTEXT "ArduPilot Ready";
- arming refused with "PreArm: Need Position Estimate" until the EKF is ready
  (~40 s sim time); SYS_STATUS's pre-arm bit turns healthy earlier (at half
  that time, as ArduCopter's attitude-only checks do), EKF_STATUS_REPORT
  gets the absolute-position flags only when the EKF is ready;
- mission upload (MISSION_REQUEST, 1 s re-requests, 8 s timeout, on the sim
  clock as SITL's; 650-item limit, seq 0 replaced by home), download (frame
  6 -> 3, loiter/land direction and cross-track params as AP_Mission's
  flags), for mission, fence and rally types, and a simple
  flight: GUIDED, arm, MISSION_START -> AUTO, fly the NAV items at
  WPNAV_SPEED (DO_CHANGE_SPEED items and commands apply; LOITER_TIME and
  NAV_DELAY hold, LOITER_UNLIM stays), MISSION_CURRENT / MISSION_ITEM_REACHED
  (one slot: a NAV item and the DO items after it report only the last seq),
  GUIDED position targets, RTL lands and disarms; fence and rally items are
  stored (not enforced); PARAM_SET / PARAM_REQUEST_READ;
- ``--model plane`` gives ArduPlane's numbers (MAV_TYPE_FIXED_WING, its mode
  numbers, 655 items, AIRSPEED_CRUISE); the flight stays a point mass;
- exits when its parent dies (polls getppid), like SITL.

Knobs for tests (environment): FAKE_SITL_HEARTBEAT_S (wall s from boot to the
first heartbeat, 1.0; boot is the start, or the first connection with
``tcp:0:wait``; the vehicle is silent and deaf before it; later clients get
the next 1 Hz heartbeat), FAKE_SITL_STORAGE_S (sim s from boot to mission storage
ready, 2.0), FAKE_SITL_EKF_S (sim s to EKF ready, 40), FAKE_SITL_EXIT_AFTER_S
(exit with FAKE_SITL_EXIT_CODE, default 1, after that many wall seconds),
FAKE_SITL_IGNORE_SIGTERM=1, FAKE_SITL_NO_EKF_REPORT=1 (never send EKF_STATUS_REPORT),
FAKE_SITL_CLOCK_FACTOR (the clock runs at this fraction of ``--speedup``, 1: a machine too slow for it).
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import socket
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

M = mavlink2
BASE_PORT = 5760
MAX_ITEMS = 650
RE_REQUEST_S = 1.003
UPLOAD_TIMEOUT_S = 8.0
LOOP_S = 0.01
MIN_WALL_INTERVAL_S = 0.005
EARTH_R = 6378137.0
COPTER_MODES = {"STABILIZE": 0, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9}
PLANE_MODES = {"STABILIZE": 2, "AUTO": 10, "GUIDED": 15, "LOITER": 12, "RTL": 11, "LAND": 12}  # no LAND mode
PLANE_MAX_ITEMS = 655  # notes: plane SITL stores 655
PREARM_BIT = M.MAV_SYS_STATUS_PREARM_CHECK
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_AHRS)
EKF_READY_FLAGS = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512
EKF_ATTITUDE_ONLY = 1 | 4 | 32 | 128  # attitude, vertical velocity / position, constant-position mode


def env_float(name: str, default: float) -> float:
    try:
        return float(os.environ.get(name, default))
    except ValueError:
        return default


def log(*parts) -> None:
    print(*parts, flush=True)


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="arducopter", add_help=True)
    ap.add_argument("-I", "--instance", type=int, default=0)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--home", default="-35.363261,149.165230,584,353")
    ap.add_argument("--model", default="+")
    ap.add_argument("--defaults", default=None)
    ap.add_argument("--sysid", type=int, default=None)
    ap.add_argument("-w", "--wipe", action="store_true")
    ap.add_argument("-S", "--synthetic-clock", action="store_true")
    for i in range(10):
        ap.add_argument(f"--serial{i}", default=None)
    fixed, it = [], iter(argv)
    for a in it:  # getopt takes "--home -35.3,149.1,..."; argparse would read the value as an option
        fixed.append(f"{a}={next(it, '')}" if a in ("--home", "--defaults") else a)
    return ap.parse_args(fixed)


def read_parm(path: Path) -> dict[str, float]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        bits = line.replace(",", " ").split()
        if len(bits) >= 2:
            out[bits[0]] = float(bits[1])
    return out



def stored_params(command: int, params: tuple) -> tuple:
    """params 1-4 as AP_Mission returns them (``mission_cmd_to_mavlink_int``, seen on ArduCopter SITL V4.7.0-dev):
    LOITER_TURNS/TIME/TO_ALT param4 a 0/1 flag (> 0), LOITER_TIME param3 and LAND param4 a direction (-1 if < 0,
    else 1; a NaN LAND param4 keeps 1)."""
    p1, p2, p3, p4 = params
    if command in (18, 19, 31):
        p4 = 1.0 if p4 > 0 else 0.0
    if command == 19:
        p3 = -1.0 if p3 < 0 else 1.0
    elif command == 21:
        p4 = -1.0 if (p4 < 0 and not math.isnan(p4)) else 1.0
    return p1, p2, p3, p4

class Link:
    """One MAVLink endpoint: a TCP listener (one client at a time) or a UDP client."""

    def __init__(self, name: str, spec: str, instance: int, sysid: int):
        self.name, self.spec = name, spec
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.client: socket.socket | None = None
        self.listener: socket.socket | None = None
        self.udp: socket.socket | None = None
        self.connected_at: float | None = None
        self.intervals: dict[int, float] = {}
        self.next_send: dict[int, float] = {}
        kind, _, rest = spec.partition(":")
        self.wait = False
        if kind == "tcp":
            bits = rest.split(":")
            port = BASE_PORT + int(bits[0] or 0) + 10 * instance
            self.wait = "wait" in bits[1:]
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind(("0.0.0.0", port))
            self.listener.listen(1)
            self.port = port
            log(f"bind port {port} for {name}")  # SITL's own words (AP_HAL_SITL/UARTDriver.cpp)
            log(f"{name} on TCP port {port}")
        elif kind == "udpclient":
            host, _, port = rest.rpartition(":")
            self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.udp.connect((host, int(port)))
            self.port = int(port)
            self.connected_at = time.monotonic()
            log(f"{name} on UDP client {host}:{port}")
        else:
            raise SystemExit(f"unsupported serial device {spec!r} for {name}")

    def sockets(self):
        return [s for s in (self.listener if self.client is None else None, self.client, self.udp) if s is not None]

    def write(self, data: bytes) -> None:  # called by MAVLink.send
        try:
            if self.client is not None:
                self.client.sendall(data)
            elif self.udp is not None:
                self.udp.send(data)
        except OSError:
            if self.client is not None:
                self.drop()

    def drop(self) -> None:
        log(f"Closed connection on {self.name}")
        try:
            self.client.close()
        except OSError:
            pass
        self.client, self.connected_at = None, None
        # message intervals stay: ArduPilot keeps them per channel, not per client

    def accept(self, now: float) -> None:
        conn, addr = self.listener.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(2.0)
        self.client, self.connected_at = conn, now
        log(f"New connection on {self.name}")

    def read(self, sock) -> list:
        try:
            data = sock.recv(65536)
        except (BlockingIOError, socket.timeout):
            return []
        except OSError:
            data = b""
        if not data:
            if sock is self.client:
                self.drop()
            return []
        return self.mav.parse_buffer(data) or []

    @property
    def active(self) -> bool:
        return self.client is not None or self.udp is not None


class Vehicle:
    """The autopilot's state: boot stages, parameters, mission storage, arming and a point-mass flight."""

    def __init__(self, args, params: dict[str, float]):
        self.args, self.params = args, params
        self.sysid = int(args.sysid or params.get("SYSID_THISMAV", 1))
        lat, lon, alt, yaw = (float(x) for x in args.home.split(","))
        self.home = (lat, lon, alt)
        self.yaw = yaw
        # FAKE_SITL_CLOCK_FACTOR: the clock runs at this fraction of --speedup (SITL on a machine too slow for it)
        self.speedup = max(args.speedup * float(os.environ.get("FAKE_SITL_CLOCK_FACTOR", "1")), 1e-3)
        self.set_boot(time.monotonic())
        self.storage_s = env_float("FAKE_SITL_STORAGE_S", 2.0)
        self.ekf_s = env_float("FAKE_SITL_EKF_S", 40.0)
        self.storage_ready = False
        self.stores: dict[int, list] = {0: [], 1: [], 2: []}  # mission (seq 0 = home), fence, rally
        self.guided = None  # GUIDED target (lat, lon, alt rel)
        self.hold_until = None  # sim time a LOITER_TIME / NAV_DELAY ends
        self.upload = None  # dict(link, count, items, next_seq, last_rx, last_req)
        self.armed = False
        self.plane = args.model == "plane"  # --model plane: arduplane-like numbers (modes, type, limits)
        self.modes = PLANE_MODES if self.plane else COPTER_MODES
        self.max_items = PLANE_MAX_ITEMS if self.plane else MAX_ITEMS
        self.mode = self.modes["STABILIZE"]
        self.pos = [lat, lon, 0.0]  # lat, lon, alt relative to home (m)
        self.speed = (params.get("AIRSPEED_CRUISE", 15.0) if self.plane
                      else params.get("WPNAV_SPEED", 1000.0) / 100.0)
        self.current = 0
        self.target = None
        self.last_sim = 0.0
        self.links: list[Link] = []

    def set_boot(self, now: float) -> None:
        """Boot: sim time starts; silent for FAKE_SITL_HEARTBEAT_S wall seconds, then the first heartbeat."""
        self.boot = now
        self.alive_at = self.next_hb = now + env_float("FAKE_SITL_HEARTBEAT_S", 1.0)

    @property
    def mission(self) -> list:
        return self.stores[0]

    def set_current(self, seq: int, now: float) -> None:
        if 0 <= seq < len(self.mission):
            self.current, self.hold_until = seq, None
            self.send_all(M.MAVLINK_MSG_ID_MISSION_CURRENT, now)

    def sim_t(self, now: float) -> float:
        return (now - self.boot) * self.speedup

    def ekf_ready(self, now: float) -> bool:
        return self.sim_t(now) >= self.ekf_s

    # ---------------------------------------------------------- sending
    def statustext(self, text: str, severity: int = 6, link: Link | None = None) -> None:
        log(f"GCS: {text}")
        for ln in ([link] if link else self.links):
            if ln.active:
                ln.mav.statustext_send(severity, text.encode()[:50])

    def heartbeat(self, link: Link) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        kind = M.MAV_TYPE_FIXED_WING if self.plane else M.MAV_TYPE_QUADROTOR
        link.mav.heartbeat_send(kind, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, status)

    def telemetry(self, link: Link, msg_id: int, now: float) -> None:
        sim = self.sim_t(now)
        ekf = self.ekf_ready(now)
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            # as ArduPilot's GCS::update_sensor_status_flags: pre-arm bit always present, enabled when any
            # ARMING_CHECK is on, healthy when armed or the (mode-independent) checks pass
            checks = self.params.get("ARMING_CHECK", 1) != 0
            enabled = SENSORS | (PREARM_BIT if checks else 0)
            health = SENSORS | (PREARM_BIT if checks and (self.armed or sim >= self.ekf_s / 2) else 0)
            link.mav.sys_status_send(SENSORS | PREARM_BIT, enabled, health, 100, 12600, 0, 100,
                                     0, 0, 0, 0, 0, 0)
        elif msg_id == M.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            if os.environ.get("FAKE_SITL_NO_EKF_REPORT"):
                return
            flags = EKF_READY_FLAGS if ekf else (1024 if sim < self.ekf_s / 4 else EKF_ATTITUDE_ONLY)
            link.mav.ekf_status_report_send(flags, 0.1, 0.1, 0.1, 0.1, 0.1)
        elif msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon = (self.pos[0], self.pos[1]) if ekf else (0.0, 0.0)
            link.mav.global_position_int_send(int(sim * 1000) & 0xFFFFFFFF, round(lat * 1e7), round(lon * 1e7),
                                              round((self.home[2] + self.pos[2]) * 1000), round(self.pos[2] * 1000),
                                              0, 0, 0, round(self.yaw * 100) % 36000)
        elif msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            fix = 3 if sim >= self.ekf_s / 2 else 0
            link.mav.gps_raw_int_send(int(sim * 1e6), fix, round(self.pos[0] * 1e7) if fix else 0,
                                      round(self.pos[1] * 1e7) if fix else 0, 0, 100, 100, 0, 0, 10 if fix else 0)
        elif msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            link.mav.mission_current_send(self.current)

    # ---------------------------------------------------------- receiving
    def handle(self, link: Link, msg, now: float) -> None:
        kind = msg.get_type()
        tgt = getattr(msg, "target_system", self.sysid)
        if tgt not in (0, self.sysid):
            return
        if kind == "COMMAND_LONG":
            self.command(link, msg, now)
        elif kind == "REQUEST_DATA_STREAM":
            rate = msg.req_message_rate if msg.start_stop else 0
            for mid in (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                        M.MAVLINK_MSG_ID_MISSION_CURRENT):
                self.set_interval(link, mid, 1.0 / rate if rate > 0 else 0.0, now)
        elif kind == "SET_MODE":
            self.mode, self.guided = msg.custom_mode, None
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()
            if name in self.params:
                link.mav.param_value_send(name.encode(), self.params[name], M.MAV_PARAM_TYPE_REAL32,
                                          len(self.params), sorted(self.params).index(name))
        elif getattr(msg, "mission_type", 0) not in self.stores:
            return  # MAV_MISSION_TYPE_ALL etc.: not modelled
        elif kind == "MISSION_COUNT":
            self.mission_count(link, msg, now)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self.mission_item(link, msg, now)
        elif kind in ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST") and self.upload is not None:
            # someone is uploading: downloads are DENIED (MissionItemProtocol.cpp)
            link.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_DENIED,
                                      msg.mission_type)
        elif kind == "MISSION_REQUEST_LIST":
            mt = msg.mission_type
            link.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), len(self.stores[mt]), mt)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self.send_item(link, msg, kind == "MISSION_REQUEST_INT")
        elif kind == "MISSION_CLEAR_ALL":
            self.stores[msg.mission_type] = []
            link.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)
        elif kind == "MISSION_SET_CURRENT":
            self.set_current(msg.seq, now)
        elif kind == "PARAM_SET":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()
            self.params[name] = float(msg.param_value)
            if name == ("AIRSPEED_CRUISE" if self.plane else "WPNAV_SPEED"):
                self.speed = self.params[name] if self.plane else self.params[name] / 100.0
            link.mav.param_value_send(name.encode(), self.params[name], M.MAV_PARAM_TYPE_REAL32,
                                      len(self.params), sorted(self.params).index(name))
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            if self.mode == self.modes["GUIDED"]:
                self.guided = (msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt)

    def set_interval(self, link: Link, msg_id: int, interval_s: float, now: float) -> None:
        if interval_s <= 0:
            link.intervals.pop(msg_id, None)
        else:
            link.intervals[msg_id] = interval_s
            link.next_send[msg_id] = now

    def ack(self, link: Link, msg, result: int) -> None:
        link.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def command(self, link: Link, msg, now: float) -> None:
        c = msg.command
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.set_interval(link, int(msg.param1), msg.param2 / 1e6 if msg.param2 > 0 else 0.0, now)
            self.ack(link, msg, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_RUN_PREARM_CHECKS:
            self.ack(link, msg, M.MAV_RESULT_ACCEPTED)
            if not self.ekf_ready(now):
                self.statustext("PreArm: Need Position Estimate", 2)
        elif c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1:
                if not self.ekf_ready(now):
                    self.statustext("PreArm: Need Position Estimate", 2)
                    self.ack(link, msg, M.MAV_RESULT_FAILED)
                    return
                self.armed = True
                self.statustext("Arming motors", 6)
            else:
                self.armed = False
            self.ack(link, msg, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_DO_SET_MODE:
            self.mode, self.guided = int(msg.param2), None
            self.ack(link, msg, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_MISSION_START:
            if msg.param1 != 0 or msg.param2 != 0:
                self.ack(link, msg, M.MAV_RESULT_DENIED)  # first/last item not supported (ArduCopter)
                return
            if not self.armed or len(self.mission) < 2:
                self.ack(link, msg, M.MAV_RESULT_FAILED)
                return
            self.mode, self.current, self.target = self.modes["AUTO"], 1, None
            self.ack(link, msg, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.mode = self.modes["RTL"]
            self.ack(link, msg, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_DO_CHANGE_SPEED:
            if not msg.param2 > 0:
                self.ack(link, msg, M.MAV_RESULT_DENIED)  # ArduCopter: target speed must be > 0
                return
            self.speed = float(msg.param2)
            self.ack(link, msg, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            self.set_current(int(msg.param1), now)
            self.ack(link, msg, M.MAV_RESULT_ACCEPTED)
        else:
            self.ack(link, msg, M.MAV_RESULT_UNSUPPORTED)

    # ---------------------------------------------------------- mission protocol
    def mission_count(self, link: Link, msg, now: float) -> None:
        src, mt = (msg.get_srcSystem(), msg.get_srcComponent()), getattr(msg, "mission_type", 0)
        if self.upload is not None and self.upload["src"] != src:
            link.mav.mission_ack_send(*src, M.MAV_MISSION_DENIED, mt)
            return
        limit = self.max_items if self.storage_ready else 0
        if msg.count > limit:
            self.statustext(f"Only {limit} items are supported", 4, link)
            link.mav.mission_ack_send(*src, M.MAV_MISSION_NO_SPACE, mt)
            self.upload = None
            return
        self.stores[mt] = []  # MISSION_COUNT truncates at once (notes)
        if msg.count == 0:
            link.mav.mission_ack_send(*src, M.MAV_MISSION_ACCEPTED, mt)
            self.upload = None
            return
        sim = self.sim_t(now)
        self.upload = dict(link=link, src=src, type=mt, count=msg.count, items=[], last_rx=sim, last_req=sim)
        link.mav.mission_request_send(*src, 0, mt)

    def mission_item(self, link: Link, msg, now: float) -> None:
        src, mt = (msg.get_srcSystem(), msg.get_srcComponent()), getattr(msg, "mission_type", 0)
        up = self.upload
        if up is None:
            link.mav.mission_ack_send(*src, M.MAV_MISSION_ERROR, mt)
            return
        if src != up["src"] or mt != up["type"]:
            link.mav.mission_ack_send(*src, M.MAV_MISSION_DENIED, mt)
            return
        if msg.seq != len(up["items"]):
            link.mav.mission_ack_send(*src, M.MAV_MISSION_INVALID_SEQUENCE, mt)
            return
        if msg.get_type() == "MISSION_ITEM":
            self.statustext("got MISSION_ITEM; GCS should send MISSION_ITEM_INT", 4, link)
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        else:
            x, y = msg.x, msg.y
        if math.isnan(msg.param1):
            link.mav.mission_ack_send(*src, M.MAV_MISSION_INVALID_PARAM1, mt)
            self.upload = None
            return
        frame = {6: 3, 5: 0, 2: 0}.get(msg.frame, msg.frame)
        z = math.floor(msg.z * 100) / 100.0
        params = (msg.param1, 0.0, 0.0, 0.0) if msg.command == M.MAV_CMD_NAV_WAYPOINT else \
            stored_params(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4))
        up["items"].append(dict(command=msg.command, frame=frame, params=params, x=x, y=y, z=z,
                                autocontinue=msg.autocontinue))
        self.stores[mt] = list(up["items"])  # stored as they arrive (uploads are not atomic)
        up["last_rx"] = up["last_req"] = self.sim_t(now)
        if len(up["items"]) == up["count"]:
            if mt == 0:
                self.statustext("Flight plan received", 6, link)
            link.mav.mission_ack_send(*src, M.MAV_MISSION_ACCEPTED, mt)
            self.upload = None
        else:
            link.mav.mission_request_send(*src, len(up["items"]), mt)

    def send_item(self, link: Link, msg, as_int: bool) -> None:
        src, mt = (msg.get_srcSystem(), msg.get_srcComponent()), getattr(msg, "mission_type", 0)
        store = self.stores[mt]
        if msg.seq >= len(store):
            link.mav.mission_count_send(*src, len(store), mt)
            link.mav.mission_ack_send(*src, M.MAV_MISSION_INVALID_SEQUENCE, mt)
            return
        if msg.seq == 0 and mt == 0:
            it = dict(command=16, frame=0, params=(0, 0, 0, 0), x=round(self.home[0] * 1e7),
                      y=round(self.home[1] * 1e7), z=self.home[2], autocontinue=1)
        else:
            it = store[msg.seq]
        cur = int(mt == 0 and msg.seq == self.current)
        if as_int:
            link.mav.mission_item_int_send(*src, msg.seq, it["frame"], it["command"], cur,
                                           it["autocontinue"], *it["params"], it["x"], it["y"], it["z"], mt)
        else:
            link.mav.mission_item_send(*src, msg.seq, it["frame"], it["command"], cur,
                                       it["autocontinue"], *it["params"], it["x"] / 1e7, it["y"] / 1e7, it["z"], mt)

    def upload_timers(self, now: float) -> None:
        up = self.upload
        if up is None:
            return
        sim = self.sim_t(now)  # SITL's protocol timers run on its (sped-up) clock
        if sim - up["last_rx"] > UPLOAD_TIMEOUT_S:
            self.statustext("Mission upload timeout", 4, up["link"])
            up["link"].mav.mission_ack_send(*up["src"], M.MAV_MISSION_OPERATION_CANCELLED, up["type"])
            self.upload = None
        elif sim - up["last_req"] > RE_REQUEST_S:
            up["link"].mav.mission_request_send(*up["src"], len(up["items"]), up["type"])
            up["last_req"] = sim

    # ---------------------------------------------------------- flight
    def fly(self, now: float) -> None:
        """Point-mass flight in sim time: AUTO runs the NAV items, GUIDED flies to its target, RTL lands."""
        sim = self.sim_t(now)
        dt, self.last_sim = sim - self.last_sim, sim
        if not self.armed or dt <= 0:
            return
        if self.mode == self.modes["RTL"]:
            self.move_to(self.home[0], self.home[1], max(self.pos[2], 15.0), self.speed, dt)
            if self.dist_to(self.home[0], self.home[1]) < 0.5:
                self.pos[2] = max(0.0, self.pos[2] - 1.5 * dt)
                if self.pos[2] <= 0.0:
                    self.armed, self.mode = False, self.modes["LAND"]
                    self.statustext("Disarming motors", 6)
            return
        if self.mode == self.modes["GUIDED"] and self.guided is not None:
            self.move_to(*self.guided, self.speed, dt)
            return
        if self.mode != self.modes["AUTO"]:
            return
        nav = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND,
               M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_DELAY)
        skipped = self.run_do_items(nav)
        if skipped is not None:
            self.reached(skipped)
        if self.current >= len(self.mission):
            self.mode = self.modes["LOITER"]
            return
        it = self.mission[self.current]
        c, p1 = it["command"], it["params"][0]
        alt = it["z"] - self.home[2] if it["frame"] == 0 else it["z"]  # frame 0: AMSL
        done = False
        if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.mode = self.modes["RTL"]
            return
        if c == M.MAV_CMD_NAV_TAKEOFF:
            self.pos[2] = min(alt, self.pos[2] + 2.5 * dt)
            done = self.pos[2] >= alt - 0.01
        elif c == M.MAV_CMD_NAV_LAND:
            self.pos[2] = max(0.0, self.pos[2] - 1.5 * dt)
            done = self.pos[2] <= 0.0
            if done:
                self.armed = False
        elif c == M.MAV_CMD_NAV_DELAY:
            if self.hold_until is None:
                self.hold_until = sim + max(p1, 0.0)
            done = sim >= self.hold_until
        else:
            lat = it["x"] / 1e7 if it["x"] else self.pos[0]
            lon = it["y"] / 1e7 if it["y"] else self.pos[1]
            self.move_to(lat, lon, alt if (it["x"] or it["z"]) else self.pos[2], self.speed, dt)
            there = self.dist_to(lat, lon) < 0.5
            if c == M.MAV_CMD_NAV_LOITER_TIME and there:
                if self.hold_until is None:
                    self.hold_until = sim + max(p1, 0.0)
                done = sim >= self.hold_until
            elif c == M.MAV_CMD_NAV_WAYPOINT:
                done = there
        if done:
            last = self.current
            self.current, self.hold_until = self.current + 1, None
            last = self.run_do_items(nav, last)
            self.reached(last)  # one slot: only the last item finished in this loop is reported (notes)
            self.send_all(M.MAVLINK_MSG_ID_MISSION_CURRENT, now)

    def run_do_items(self, nav, last=None):
        """Run the DO items from ``current`` on (they never become current, notes); returns the last seq run."""
        while self.current < len(self.mission) and self.mission[self.current]["command"] not in nav:
            it = self.mission[self.current]
            if it["command"] == M.MAV_CMD_DO_CHANGE_SPEED and it["params"][1] > 0:
                self.speed = it["params"][1]
            last, self.current = self.current, self.current + 1
        return last

    def dist_to(self, lat: float, lon: float) -> float:
        dn = math.radians(lat - self.pos[0]) * EARTH_R
        de = math.radians(lon - self.pos[1]) * EARTH_R * math.cos(math.radians(self.pos[0]))
        return math.hypot(dn, de)

    def move_to(self, lat: float, lon: float, alt: float, speed: float, dt: float) -> None:
        dn = math.radians(lat - self.pos[0]) * EARTH_R
        de = math.radians(lon - self.pos[1]) * EARTH_R * math.cos(math.radians(self.pos[0]))
        d = math.hypot(dn, de)
        step = min(d, speed * dt)
        if d > 1e-9:
            self.pos[0] += math.degrees(dn / d * step / EARTH_R)
            self.pos[1] += math.degrees(de / d * step / (EARTH_R * math.cos(math.radians(self.pos[0]))))
            self.yaw = math.degrees(math.atan2(de, dn)) % 360.0
        dz = alt - self.pos[2]
        self.pos[2] += max(-2.5 * dt, min(2.5 * dt, dz))

    def reached(self, seq: int) -> None:
        for ln in self.links:
            if ln.active:
                ln.mav.mission_item_reached_send(seq)

    def send_all(self, msg_id: int, now: float) -> None:
        for ln in self.links:
            if ln.active and msg_id in ln.intervals:
                self.telemetry(ln, msg_id, now)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    parent = os.getppid()
    if os.environ.get("FAKE_SITL_IGNORE_SIGTERM"):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    log(f"Starting sketch '{'ArduPlane' if args.model == 'plane' else 'ArduCopter'}'")
    log(f"Setting SIM_SPEEDUP={args.speedup:g}")
    params: dict[str, float] = {}
    for f in (args.defaults.split(",") if args.defaults else []):
        p = Path(f)
        if not p.is_file():
            log(f"Failed to load defaults from {f}")
            log("AP_HAL::panic: PANIC: failed to load defaults")
            return 1
        params.update(read_parm(p))
    log(f"Loaded defaults from {args.defaults}")
    if args.model not in ("+", "quad", "x", "plane"):
        log(f"Vehicle model ({args.model}) not found")
        return 1
    eeprom = Path("eeprom.bin")
    if args.wipe or not eeprom.exists():
        eeprom.write_bytes(bytes(16384))
    Path("logs").mkdir(exist_ok=True)
    vehicle = Vehicle(args, params)
    serials = {0: args.serial0 or "tcp:0:wait", 1: args.serial1 or "tcp:2", 2: args.serial2 or "tcp:3"}
    for i in range(3, 10):
        if getattr(args, f"serial{i}"):
            serials[i] = getattr(args, f"serial{i}")
    try:
        vehicle.links = [Link(f"SERIAL{i}", spec, args.instance, vehicle.sysid) for i, spec in sorted(serials.items())]
    except OSError as exc:
        log(f"bind failed: {exc}")
        return 1
    exit_after = os.environ.get("FAKE_SITL_EXIT_AFTER_S")
    t_start = time.monotonic()
    wait_link = vehicle.links[0] if vehicle.links[0].wait else None
    if wait_link is not None:
        log("Waiting for connection ....")
    booted = wait_link is None
    if booted:
        vehicle.set_boot(time.monotonic())
    while True:
        now = time.monotonic()
        if os.getppid() != parent:
            log("Parent process exited; exiting")
            return 0
        if exit_after is not None and now - t_start >= float(exit_after):
            log("AP_HAL::panic: PANIC: simulated failure (FAKE_SITL_EXIT_AFTER_S)")
            return int(os.environ.get("FAKE_SITL_EXIT_CODE", "1"))
        socks = {s: ln for ln in vehicle.links for s in ln.sockets()}
        readable, _, _ = select.select(list(socks), [], [], LOOP_S)
        now = time.monotonic()
        for s in readable:
            ln = socks[s]
            if s is ln.listener:
                ln.accept(now)
                if not booted:
                    booted = True
                    vehicle.set_boot(now)
                continue
            for msg in ln.read(s):
                if booted and now >= vehicle.alive_at:  # nothing is answered while it boots
                    vehicle.handle(ln, msg, now)
        if not booted or now < vehicle.alive_at:
            continue
        if not vehicle.storage_ready and vehicle.sim_t(now) >= vehicle.storage_s:
            vehicle.storage_ready = True
            vehicle.statustext("ArduPilot Ready", 6)
        vehicle.upload_timers(now)
        vehicle.fly(now)
        beat = now >= vehicle.next_hb
        if beat:
            vehicle.next_hb = max(vehicle.next_hb + 1.0 / vehicle.speedup, now)  # 1 Hz of sim time
        for ln in vehicle.links:
            if not ln.active or ln.connected_at is None:
                continue
            if beat:
                vehicle.heartbeat(ln)
            for mid, iv in list(ln.intervals.items()):
                if now >= ln.next_send.get(mid, 0.0):
                    vehicle.telemetry(ln, mid, now)
                    ln.next_send[mid] = now + max(iv / vehicle.speedup, MIN_WALL_INTERVAL_S)  # iv: sim seconds

if __name__ == "__main__":
    sys.exit(main())
