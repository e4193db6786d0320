"""Is an ArduPilot SITL instance ready? MAVLink checks over its SERIAL0 TCP port (notes: "Running SITL").

Per instance, in order: TCP connect, the first HEARTBEAT of the right system id, mission
storage ready (a one-item upload probe that is no longer refused with NO_SPACE), and the EKF
able to arm (SYS_STATUS pre-arm health bit plus EKF_STATUS_REPORT position flags, or a
position fix when the vehicle sends no EKF report). While it waits, the probe asks SERIAL0
for :data:`READINESS_STREAMS_HZ` and measures the instance's clock rate from
GLOBAL_POSITION_INT (an instance that cannot keep ``--speedup`` keeps its own, slower clock).
MAVLink numbers are pymavlink's (``pymavlink.dialects.v20.ardupilotmega``).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mavlink.link import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from sitl.mavlink.protocol import CMD_NAV_WAYPOINT, FRAME_GLOBAL, MISSION_TYPE_MISSION, deg_to_int

from sitl.launch.locate import HOST
from sitl.launch.parameters import SITLHome

CONNECT_RETRY_S = 0.1      # between refused TCP connects while SITL boots
CONNECT_ATTEMPT_S = 1.0    # socket timeout of one connect attempt
STREAM_REQUEST_S = 3.0     # re-send the message-interval requests this often until SYS_STATUS flows
PROBE_INTERVAL_S = 0.5     # between mission-storage probes refused with NO_SPACE
PROBE_ACK_TIMEOUT_S = 2.0  # a probe with no answer is sent again after this
PREARM_INTERVAL_S = 1.0    # MAV_CMD_RUN_PREARM_CHECKS once a second (notes: retry arming once a second)
SPEEDUP_MIN_SPAN_S = 2.0   # achieved speedup: measured over at least this many wall seconds ...
SPEEDUP_MIN_SAMPLES = 8    # ... and from at least this many GLOBAL_POSITION_INTs
CLOCK_SAMPLES_KEEP = 2000  # (host, boot) samples of GLOBAL_POSITION_INT kept for that fit
EKF_REPORT_GRACE_S = 10.0  # after this without EKF_STATUS_REPORT, a GPS position counts as the EKF being ready
STATUSTEXT_KEEP = 20       # STATUSTEXTs kept per instance for diagnostics
AUTOPILOT_COMPID = mavlink2.MAV_COMP_ID_AUTOPILOT1

EKF_REQUIRED_FLAGS = mavlink2.EKF_ATTITUDE | mavlink2.EKF_VELOCITY_HORIZ
#: either of these (ArduCopter's disarmed position check)
EKF_POSITION_FLAGS = mavlink2.EKF_POS_HORIZ_ABS | mavlink2.EKF_PRED_POS_HORIZ_ABS
EKF_NOT_READY_FLAGS = mavlink2.EKF_CONST_POS_MODE | mavlink2.EKF_UNINITIALIZED
#: Message rates (Hz of sim time) the probe asks SERIAL0 for with SET_MESSAGE_INTERVAL: what the readiness checks
#: read (SYS_STATUS, EKF_STATUS_REPORT, GLOBAL_POSITION_INT) and what the clients after the probe need. ArduPilot
#: keeps them per channel, not per TCP client, so the uploader and monitor that connect after the probe get this
#: telemetry without asking (SITL's SERIAL0 streams little by default; MAVProxy and QGC ask for streams
#: themselves). The flight asks again for its own rates (:data:`sitl.gcs.streams.FLIGHT_STREAMS_HZ`).
READINESS_STREAMS_HZ = {mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 2.0, mavlink2.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0,
                        mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
                        mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT: 2.0}
_READ_BY_THE_CHECKS = (mavlink2.MAVLINK_MSG_ID_SYS_STATUS, mavlink2.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                       mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)


@dataclass(frozen=True)
class InstanceReadiness:
    """How one instance became ready (seconds since its launch); set by
    :meth:`sitl.launch.ardupilot_sitl.ArduPilotSITL.wait_ready`."""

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


class ReadinessProbe:
    """MAVLink readiness checks of one instance over its SERIAL0 TCP port (notes: "Running SITL").

    A non-blocking state machine: ``connect`` -> ``heartbeat`` -> ``storage``
    -> ``ekf`` -> ``ready``; :meth:`poll` advances it without blocking.
    """

    def __init__(self, home: SITLHome, port: int, t0: float, require_ekf: bool = True,
                 telemetry_rates: Mapping[int, float] | None = None):
        self.home, self.port, self.t0 = home, port, t0
        self.require_ekf = require_ekf
        rates = dict(READINESS_STREAMS_HZ)
        rates.update(telemetry_rates or {})
        for needed in _READ_BY_THE_CHECKS:
            if rates.get(needed, 0) <= 0:
                rates[needed] = READINESS_STREAMS_HZ[needed]
        self.telemetry_rates = rates
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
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
                self._send(mavlink2.MAVLink_mission_count_message(self.home.sysid, AUTOPILOT_COMPID, 1,
                                                                  MISSION_TYPE_MISSION))
                self.probe_sent_at, self.item_sent = now, False
            elif self.probe_sent_at is not None and now - self.probe_sent_at > PROBE_ACK_TIMEOUT_S:
                self.probe_sent_at, self.next_probe = None, now
        elif self.phase == "ekf":
            if self._ekf_ok(now):
                self._mark("ekf", now)
                self.phase = "ready"
            elif now >= self.next_prearm:
                self._send(mavlink2.MAVLink_command_long_message(self.home.sysid, AUTOPILOT_COMPID,
                                                                 mavlink2.MAV_CMD_RUN_PREARM_CHECKS,
                                                                 0, 0, 0, 0, 0, 0, 0, 0))
                self.next_prearm = now + PREARM_INTERVAL_S

    def _request_streams(self, now: float) -> None:
        """SET_MESSAGE_INTERVAL for every message of ``telemetry_rates`` (resent until SYS_STATUS flows)."""
        if self.streams_at is None:
            self.streams_at = now
        for msg_id, hz in self.telemetry_rates.items():
            interval_us = 1e6 / hz if hz > 0 else -1.0
            self._send(mavlink2.MAVLink_command_long_message(self.home.sysid, AUTOPILOT_COMPID,
                                                             mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                                             interval_us, 0, 0, 0, 0, 0))

    def _ekf_ok(self, now: float) -> bool:
        """EKF able to arm: pre-arm checks pass and the EKF has an absolute position (notes: "Arming is refused")."""
        if self.prearm_enabled and not self.prearm_healthy:
            return False  # ArduPilot: present always, enabled when any ARMING_CHECK is on, healthy when passing
        if self.ekf_flags is not None:
            f = self.ekf_flags
            return ((f & EKF_REQUIRED_FLAGS) == EKF_REQUIRED_FLAGS and bool(f & EKF_POSITION_FLAGS)
                    and not f & EKF_NOT_READY_FLAGS)
        # no EKF_STATUS_REPORT at all (yet): a position fix counts once the grace period is over
        return self.position_fix and self.streams_at is not None and now - self.streams_at > EKF_REPORT_GRACE_S

    def _handle(self, msg, now: float) -> None:
        if msg.get_srcSystem() != self.home.sysid:
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == mavlink2.MAV_TYPE_GCS or msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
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
                    and getattr(msg, "mission_type", MISSION_TYPE_MISSION) == MISSION_TYPE_MISSION:
                self._send(mavlink2.MAVLink_mission_item_int_message(
                    self.home.sysid, AUTOPILOT_COMPID, 0, FRAME_GLOBAL, CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                    deg_to_int(self.home.lat), deg_to_int(self.home.lon), float(self.home.alt_amsl_m),
                    MISSION_TYPE_MISSION))
                self.item_sent = True
        elif kind == "MISSION_ACK":
            if self.phase != "storage" or self.probe_sent_at is None \
                    or getattr(msg, "mission_type", MISSION_TYPE_MISSION) != MISSION_TYPE_MISSION:
                return
            self.last_ack = msg.type
            if msg.type == mavlink2.MAV_MISSION_ACCEPTED and self.item_sent:
                self._mark("storage", now)
                self.phase = self.phase_after_heartbeat()
                self.probe_sent_at = None
            elif msg.type == mavlink2.MAV_MISSION_ACCEPTED:
                return  # an ACCEPTED before our item: not ours
            else:
                if msg.type == mavlink2.MAV_MISSION_NO_SPACE:
                    self.refusals += 1
                self.probe_sent_at, self.next_probe = None, now + PROBE_INTERVAL_S
        elif kind == "SYS_STATUS":
            self.sys_status_seen = True
            self.prearm_enabled = bool(msg.onboard_control_sensors_enabled & mavlink2.MAV_SYS_STATUS_PREARM_CHECK)
            self.prearm_healthy = bool(msg.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK)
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

