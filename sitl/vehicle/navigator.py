"""Flight modes and mission execution of the simulated autopilot (issue 5 items 3 and 5).

Runs the stored mission in AUTO like ArduPilot's AP_Mission: the current item
is always a NAV command; DO commands between two NAV commands run when the
first of them completes (so DO_CHANGE_SPEED takes effect at the corner);
MISSION_ITEM_REACHED is a single slot per step (only the latest seq finished
in one step is reported; notes: "In flight"). Supported: NAV_TAKEOFF,
NAV_WAYPOINT (hold time, plane acceptance radius), NAV_LOITER_UNLIM,
NAV_LOITER_TIME, NAV_DELAY (seconds or UTC time of day), NAV_LAND,
NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED, DO_JUMP; NAV_SPLINE_WAYPOINT is flown as
a waypoint, NAV_LOITER_TURNS / NAV_LOITER_TO_ALT as a short loiter. Modes: GUIDED (position
target with velocity feed-forward), AUTO, LOITER, RTL, LAND (+ BRAKE and
STABILIZE/ALT_HOLD holding position, copter).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink import ardupilot_profile
from sitl.mavlink.protocol import (AMSL_FRAMES, CMD_DO_CHANGE_SPEED, CMD_DO_JUMP, CMD_NAV_DELAY, CMD_NAV_LAND,
                                   CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_TO_ALT, CMD_NAV_LOITER_TURNS,
                                   CMD_NAV_LOITER_UNLIM, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_SPLINE_WAYPOINT,
                                   CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT, NAV_COMMANDS, MissionItem)
from sitl.vehicle.kinematics import CopterModel, KinState, PlaneModel, inv, turn_angle

# NAV commands of this autopilot: missionplan's set plus spline waypoints (flown as waypoints) and
# loiter turns / loiter to altitude (flown as a short loiter)
SIM_NAV_COMMANDS = NAV_COMMANDS | {CMD_NAV_LOITER_TURNS, CMD_NAV_LOITER_TO_ALT, CMD_NAV_SPLINE_WAYPOINT}
# ArduPilot's STATUSTEXT names of mission commands ("Mission: 2 WP", "Reached command #2")
COMMAND_TEXT = {CMD_NAV_WAYPOINT: "WP", CMD_NAV_LOITER_UNLIM: "LoitUnlim", CMD_NAV_LOITER_TURNS: "LoitTurns",
                CMD_NAV_LOITER_TO_ALT: "LoitAltitude", CMD_NAV_SPLINE_WAYPOINT: "SplineWP",
                CMD_NAV_LOITER_TIME: "LoitTime", CMD_NAV_RETURN_TO_LAUNCH: "RTL", CMD_NAV_LAND: "Land",
                CMD_NAV_TAKEOFF: "Takeoff", CMD_NAV_DELAY: "Delay", CMD_DO_JUMP: "Jump",
                CMD_DO_CHANGE_SPEED: "ChangeSpeed"}
# the flight modes this autopilot flies (ArduPilot's numbers)
COPTER_MODES = {m: ardupilot_profile.COPTER_MODES[m]
                for m in ("STABILIZE", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE")}
PLANE_MODES = {m: ardupilot_profile.PLANE_MODES[m]
               for m in ("MANUAL", "CIRCLE", "FBWA", "AUTO", "RTL", "LOITER", "TAKEOFF", "GUIDED")}
# MISSION_STATE (MISSION_CURRENT.mission_state)
MS_NO_MISSION, MS_NOT_STARTED, MS_ACTIVE, MS_PAUSED, MS_COMPLETE = (
    mavlink.MISSION_STATE_NO_MISSION, mavlink.MISSION_STATE_NOT_STARTED, mavlink.MISSION_STATE_ACTIVE,
    mavlink.MISSION_STATE_PAUSED, mavlink.MISSION_STATE_COMPLETE)
LANDED_ALT_M = 0.05
LAND_SLOW_BELOW_M = 10.0
GUIDED_VEL_TIMEOUT_S = 3.0
# ArduCopter applies a DO_CHANGE_SPEED to the leg's S-curve only late (notes: a one-step diagonal never
# reaches its speed); calibrated on the grid-flight tlogs (tools/calibrate_copter.py)
SPEED_CHANGE_DELAY_S = 3.0


def finite(x: float, default: float = 0.0) -> float:
    """``x`` when it is a finite number, else ``default`` (NaN marks unused MAVLink params)."""
    return x if isinstance(x, (int, float)) and math.isfinite(x) else default


@dataclass
class NavTask:
    """The NAV command being executed."""

    seq: int
    kind: str  # takeoff, waypoint, loiter_time, loiter_unlim, delay, land, rtl
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0  # AMSL
    hold_s: float = 0.0
    radius: float = 0.0
    v_end: float = 0.0
    t_arrived: float | None = None
    t_until: float | None = None
    phase: str = "go"


class Navigator:
    """Modes, arming state and the mission runner for one vehicle.

    ``events`` receives ``reached(seq)``, ``text(msg, severity)``, ``current(seq)``
    and ``landed()`` callbacks. ``clock_utc()`` returns the simulated UNIX time.
    """

    def __init__(self, vehicle_type, params, home, events, clock_utc=time.time):
        self.vehicle_type = vehicle_type
        self.params = params
        self.model = PlaneModel(params) if vehicle_type == "plane" else CopterModel(params)
        self.modes = PLANE_MODES if vehicle_type == "plane" else COPTER_MODES
        self.mode_names = {v: k for k, v in self.modes.items()}
        self.home = home  # (lat, lon, alt AMSL)
        self.state = KinState(home[0], home[1], home[2])
        self.events = events
        self.clock_utc = clock_utc
        self.mode = "LOITER" if vehicle_type == "plane" else "STABILIZE"
        self.armed = False
        self.landed = True
        self.items: tuple[MissionItem, ...] = ()
        self.current = 0
        self.mission_state = MS_NO_MISSION
        self.task: NavTask | None = None
        self.speed_request: float | None = None  # DO_CHANGE_SPEED m/s
        self.speed_pending: tuple[float, float] | None = None  # (sim time it applies, m/s)
        self.jumps: dict[int, int] = {}
        self.hold_at: tuple[float, float, float] | None = None
        self.guided: dict | None = None
        self.t = 0.0
        self._prev_wp: tuple[float, float] | None = None
        self._reached_slot: int | None = None
        self.auto_started = False

    # ---- mission ------------------------------------------------------------
    def set_items(self, items: tuple[MissionItem, ...]) -> None:
        """New mission (home at seq 0). The current item is kept when still valid."""
        self.items = tuple(items)
        if len(self.items) <= 1:
            self.mission_state = MS_NO_MISSION
            self.current = 0
            if self.mode == "AUTO":
                self.task = None
                self._hold_here()
        else:
            if self.current >= len(self.items) or self.current == 0:
                self.current = 1
            if self.mission_state == MS_NO_MISSION:
                self.mission_state = MS_NOT_STARTED
            elif self.mode == "AUTO" and self.armed and self.mission_state == MS_ACTIVE and self.task is not None:
                self._advance(self.current)  # a mission changed in flight: the current item restarts from it

    @property
    def total(self) -> int:
        """MISSION_CURRENT.total: items excluding home (UINT16_MAX when none)."""
        return len(self.items) - 1 if len(self.items) > 1 else 0xFFFF

    def set_current(self, seq: int) -> bool:
        """DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT."""
        if not 1 <= seq < len(self.items):
            return False
        self.current = seq
        if self.mode == "AUTO" and self.armed:
            self._advance(seq)
        self.events.current(self.current)
        return True

    def start_mission(self, first: int = 0) -> bool:
        """MAV_CMD_MISSION_START: AUTO from ``first`` (0: the current item)."""
        if len(self.items) <= 1 or not self.armed:
            return False
        self.mode = "AUTO"
        self.auto_started = True
        self.mission_state = MS_ACTIVE
        self.jumps.clear()
        self._advance(first if 1 <= first < len(self.items) else max(self.current, 1))
        return True

    # ---- modes --------------------------------------------------------------
    def set_mode(self, name: str, needs_mission_start: bool = False) -> bool:
        """Change flight mode; False when refused."""
        if name not in self.modes:
            return False
        if name == self.mode and name != "AUTO":
            return True  # ArduPilot: the same mode again changes nothing (a GUIDED target survives)
        if name == "AUTO":
            if len(self.items) <= 1:
                self.events.text("Mode change to AUTO failed: no mission", mavlink.MAV_SEVERITY_WARNING)
                return False
            if self.mode == "AUTO" and self.mission_state == MS_ACTIVE and self.task is not None:
                return True  # already flying the mission: nothing restarts
            self.mode = "AUTO"
            if self.armed and (not self.landed or not needs_mission_start):
                self.mission_state = MS_ACTIVE
                self.auto_started = True
                self._advance(max(self.current, 1))
            else:
                self.task = None
            return True
        self.mode = name
        self.task = None
        if self.mission_state == MS_ACTIVE:
            self.mission_state = MS_PAUSED
        self.guided = None
        if name == "RTL":
            self._start_rtl()
        elif name == "LAND":
            self.task = NavTask(0, "land", self.state.lat, self.state.lon, self.home[2], phase="descend")
        else:
            self._hold_here()
        return True

    def arm(self) -> None:
        """Arm: hold the current position until a mode or mission moves the vehicle."""
        self.armed = True
        self.auto_started = False
        self._hold_here()

    def disarm(self) -> None:
        """Disarm: motors stop, the vehicle stands still."""
        self.armed = False
        self.task = None
        st = self.state
        st.vn = st.ve = st.vz = st.speed = st.accel = 0.0

    def takeoff(self, alt_rel: float) -> bool:
        """MAV_CMD_NAV_TAKEOFF as a command (GUIDED, armed, on the ground)."""
        if not self.armed or self.mode != "GUIDED" or not math.isfinite(alt_rel) or alt_rel <= 0:
            return False
        self.task = NavTask(0, "takeoff", self.state.lat, self.state.lon, self.home[2] + alt_rel)
        self.landed = False
        return True

    def set_guided_target(self, lat, lon, alt, vn, ve, vz, use_pos: bool, use_vel: bool) -> bool:
        """SET_POSITION_TARGET_GLOBAL_INT in GUIDED (position and/or velocity feed-forward)."""
        if self.mode != "GUIDED" or not self.armed:
            return False
        if use_pos and (not all(map(math.isfinite, (lat, lon, alt))) or abs(lat) > 90 or abs(lon) > 180
                        or not -1000.0 < alt < 20000.0):
            return False
        vn, ve, vz = finite(vn), finite(ve), finite(vz)
        if not math.isfinite(alt):
            alt = self.state.alt
        if not use_pos:
            lat, lon, alt = None, None, alt
        self.guided = {"lat": lat, "lon": lon, "alt": alt, "vn": vn if use_vel else 0.0,
                       "ve": ve if use_vel else 0.0, "vz": vz if use_vel else 0.0, "t": self.t}
        if self.task is not None and self.task.kind == "takeoff" and self.task.seq == 0 and \
                self.state.alt < self.task.alt - 1.0:
            return True  # finish the take-off first
        self.task = None
        return True

    def speed_change(self, speed_type: int, speed: float) -> bool:
        """DO_CHANGE_SPEED (notes: copter applies types 0/1 to horizontal speed, ignores speed <= 0)."""
        if not math.isfinite(speed) or speed <= 0:
            return True
        if self.vehicle_type == "plane" and speed_type not in (0,):
            return True  # plane type 1 only sets a minimum ground speed
        if self.vehicle_type == "copter" and speed_type not in (0, 1):
            return True
        current = self.model.cruise(self.speed_request)
        if self.vehicle_type == "copter" and SPEED_CHANGE_DELAY_S > 0 and speed > current:
            # a new S-curve: applied late; each speed-up command restarts the delay (time keepers rely on it)
            self.speed_pending = (self.t + SPEED_CHANGE_DELAY_S, float(speed))
        else:  # slowing down takes effect at once
            self.speed_request = float(speed)
            self.speed_pending = None
        return True

    # ---- internals ----------------------------------------------------------
    def _alt_of(self, it: MissionItem) -> float:
        if it.frame in AMSL_FRAMES:
            return it.z
        return self.home[2] + it.z

    def _latlon_of(self, it: MissionItem) -> tuple[float, float]:
        if it.x == 0 and it.y == 0:
            return self.state.lat, self.state.lon
        return it.x / 1e7, it.y / 1e7

    def _hold_here(self) -> None:
        self.hold_at = (self.state.lat, self.state.lon, self.state.alt if not self.landed else self.home[2])

    def _start_rtl(self) -> None:
        rtl_alt = self.params.get("RTL_ALT", 1500.0) / 100.0 if self.vehicle_type == "copter" \
            else self.params.get("RTL_ALTITUDE", 100.0)
        alt = max(self.state.alt, self.home[2] + rtl_alt)
        self.task = NavTask(0, "rtl", self.home[0], self.home[1], alt, phase="climb")

    def _reached(self, seq: int) -> None:
        self._reached_slot = seq if self._reached_slot is None else max(self._reached_slot, seq)

    def _next_nav(self, seq: int) -> int | None:
        n = len(self.items)
        s = seq
        while s < n:
            if self.items[s].command in SIM_NAV_COMMANDS:
                return s
            if self.items[s].command == CMD_DO_JUMP:
                return None
            s += 1
        return None

    def _advance(self, seq: int) -> None:
        """Run DO items from ``seq`` until a NAV item, which becomes current."""
        n = len(self.items)
        guard = 0
        while seq < n and guard < 10 * n + 10:
            guard += 1
            it = self.items[seq]
            self.events.text(f"Mission: {seq} {COMMAND_TEXT.get(it.command, it.command)}", mavlink.MAV_SEVERITY_INFO)
            if it.command in SIM_NAV_COMMANDS:
                self.current = seq
                self.mission_state = MS_ACTIVE
                self._start_nav(seq, it)
                self.events.current(seq)
                return
            if it.command == CMD_DO_JUMP:
                left = self.jumps.get(seq, int(finite(it.param2)))
                if left != 0 and 1 <= int(it.param1) < n:
                    if left > 0:
                        self.jumps[seq] = left - 1
                    self._reached(seq)
                    seq = int(it.param1)
                    continue
            elif it.command == CMD_DO_CHANGE_SPEED:
                self.speed_change(int(finite(it.param1)), finite(it.param2))
            self._reached(seq)
            seq += 1
        self.task = None
        self.mission_state = MS_COMPLETE
        self.events.text("Mission complete", mavlink.MAV_SEVERITY_INFO)
        self._hold_here()

    def _start_nav(self, seq: int, it: MissionItem) -> None:
        lat, lon = self._latlon_of(it)
        alt = self._alt_of(it)
        c = it.command
        if c == CMD_NAV_TAKEOFF:
            self.task = NavTask(seq, "takeoff", self.state.lat, self.state.lon, alt)
            self.landed = False
        elif c in (CMD_NAV_WAYPOINT, CMD_NAV_SPLINE_WAYPOINT):
            self.task = NavTask(seq, "waypoint", lat, lon, alt, hold_s=max(finite(it.param1), 0.0),
                                radius=abs(finite(it.param2)) if self.vehicle_type == "plane" else 0.0)
            self.task.v_end = self._corner_speed(seq, self.task)
        elif c in (CMD_NAV_LOITER_TURNS, CMD_NAV_LOITER_TO_ALT):
            self.task = NavTask(seq, "loiter_time", lat, lon, alt, hold_s=0.0, radius=abs(finite(it.param2)))
        elif c == CMD_NAV_LOITER_TIME:
            self.task = NavTask(seq, "loiter_time", lat, lon, alt, hold_s=max(finite(it.param1), 0.0),
                                radius=abs(finite(it.param3)))
        elif c == CMD_NAV_LOITER_UNLIM:
            self.task = NavTask(seq, "loiter_unlim", lat, lon, alt, radius=abs(finite(it.param3)))
        elif c == CMD_NAV_DELAY:
            self.task = NavTask(seq, "delay", self.state.lat, self.state.lon, self.state.alt,
                                t_until=self._delay_until(it))
        elif c == CMD_NAV_LAND:
            self.task = NavTask(seq, "land", lat, lon, self.state.alt, phase="go" if (it.x or it.y) else "descend")
        elif c == CMD_NAV_RETURN_TO_LAUNCH:
            self._start_rtl()
            self.task.seq = seq
        else:  # other NAV commands: complete at once
            self.task = NavTask(seq, "noop")

    def _delay_until(self, it: MissionItem) -> float:
        """Sim time at which NAV_DELAY ends: param1 seconds, or UTC time of day p2:p3:p4 (p1 = -1)."""
        if finite(it.param1, -1.0) >= 0:
            return self.t + it.param1
        now = self.clock_utc()
        hour = int(finite(it.param2, -1.0)) % 24 if finite(it.param2, -1.0) >= 0 else -1
        minute = int(min(max(finite(it.param3), 0), 59))
        sec = int(min(max(finite(it.param4), 0), 59))
        day = 86400.0
        tod = now % day
        if hour >= 0:
            target = hour * 3600 + minute * 60 + sec
            wait = (target - tod) % day
        else:
            target = minute * 60 + sec
            wait = (target - tod % 3600.0) % 3600.0
        return self.t + wait

    def _corner_speed(self, seq: int, task: NavTask) -> float:
        """Speed allowed when passing waypoint ``seq`` (0: stop and turn)."""
        if self.vehicle_type != "copter" or task.hold_s > 0:
            return 0.0
        nxt = self._next_nav(seq + 1)
        if nxt is None or self.items[nxt].command not in (CMD_NAV_WAYPOINT, CMD_NAV_SPLINE_WAYPOINT):
            return 0.0
        start = self._prev_wp or (self.state.lat, self.state.lon)
        nlat, nlon = self._latlon_of(self.items[nxt])
        az_back, d_in = inv(task.lat, task.lon, start[0], start[1])
        az_out, d_out = inv(task.lat, task.lon, nlat, nlon)
        if d_in < 0.5 or d_out < 0.5:
            return 0.0
        v = self.model.cruise(self.speed_request)
        return self.model.corner_speed(turn_angle(az_back + 180.0, az_out), v, v)

    # ---- physics ------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Advance the vehicle by ``dt`` simulation seconds."""
        self.t += dt
        self._reached_slot = None
        if self.speed_pending is not None and self.t >= self.speed_pending[0]:
            self.speed_request = self.speed_pending[1]
            self.speed_pending = None
        st = self.state
        if not self.armed:
            st.vn = st.ve = st.vz = 0.0
            st.speed = 0.0
            return
        if self.mode == "AUTO" and self.task is None and self.mission_state == MS_ACTIVE:
            self._advance(max(self.current, 1))
        task = self.task
        if task is not None and (self.mode == "AUTO" or task.seq == 0):
            self._run_task(task, dt)
        elif self.mode == "GUIDED" and self.guided is not None:
            self._run_guided(dt)
        elif not self.landed:
            h = self.hold_at or (st.lat, st.lon, st.alt)
            self.model.hold(st, h[0], h[1], h[2], dt)
        self._ground_clamp()
        if self._reached_slot is not None:
            self.events.reached(self._reached_slot)

    def _ground_clamp(self) -> None:
        st = self.state
        if st.alt <= self.home[2] + LANDED_ALT_M and st.vz <= 0.0:
            was = self.landed
            st.alt = self.home[2]
            st.vz = 0.0
            if self.task is None or self.task.kind in ("land", "rtl"):
                st.vn = st.ve = st.speed = st.accel = 0.0
                self.landed = True
                if not was:
                    self.events.landed()
        elif st.alt > self.home[2] + 0.5:
            self.landed = False

    def _complete(self, task: NavTask) -> None:
        if task.kind == "waypoint":
            self._prev_wp = (task.lat, task.lon)
        self._reached(task.seq)
        if task.seq:
            self.events.text(f"Reached command #{task.seq}", mavlink.MAV_SEVERITY_INFO)
        self.task = None
        if task.seq == 0:  # a commanded take-off / RTL, not a mission item
            self._hold_here()
            return
        self._advance(task.seq + 1)

    def _run_task(self, task: NavTask, dt: float) -> None:
        st, m = self.state, self.model
        k = task.kind
        if k == "takeoff":
            if self.vehicle_type == "plane":
                m._fly(st, st.yaw, m.v_cruise, task.alt, dt)
            else:
                st.vn = st.ve = 0.0
                m.step_vertical(st, task.alt, dt)
            if st.alt >= task.alt - (2.0 if self.vehicle_type == "plane" else 0.1):
                self._prev_wp = (st.lat, st.lon)
                self._complete(task)
        elif k == "waypoint":
            if task.t_arrived is None:
                v = m.cruise(self.speed_request)
                if self.vehicle_type == "plane":
                    left = m.step_to(st, task.lat, task.lon, task.alt, v, 0.0, dt, task.radius, self._prev_wp)
                else:
                    left = m.step_to(st, task.lat, task.lon, task.alt, v, task.v_end, dt)
                if left is not None:
                    task.t_arrived = self.t
                    if task.hold_s <= 0:
                        if task.v_end <= 0:
                            m.stop_at_corner(st)
                        self._complete(task)
                        nt = self.task
                        if left > 0 and nt is not None and nt.kind == "waypoint" and task.v_end > 0:
                            m.carry(st, nt.lat, nt.lon, left)
            else:
                m.hold(st, task.lat, task.lon, task.alt, dt)
                if self.t - task.t_arrived >= task.hold_s:
                    self._complete(task)
        elif k in ("loiter_time", "loiter_unlim"):
            if task.t_arrived is None:
                left = m.step_to(st, task.lat, task.lon, task.alt, m.cruise(self.speed_request), 0.0, dt)
                if left is not None:
                    task.t_arrived = self.t
                    m.stop_at_corner(st)
            else:
                if self.vehicle_type == "plane":
                    m.loiter(st, task.lat, task.lon, task.alt, task.radius or m.loiter_radius, dt)
                else:
                    m.hold(st, task.lat, task.lon, task.alt, dt)
                if k == "loiter_time" and self.t - task.t_arrived >= task.hold_s:
                    self._prev_wp = (task.lat, task.lon)
                    self._complete(task)
        elif k == "delay":
            if not self.landed:
                m.hold(st, task.lat, task.lon, task.alt, dt)
            if self.t >= task.t_until:
                self._complete(task)
        elif k in ("land", "rtl"):
            self._run_land(task, dt)
        else:
            self._complete(task)

    def _run_land(self, task: NavTask, dt: float) -> None:
        st, m = self.state, self.model
        if task.phase == "climb":
            if self.vehicle_type == "copter":
                st.vn = st.ve = 0.0
                m.step_vertical(st, task.alt, dt)
                if st.alt >= task.alt - 0.5:
                    task.phase = "go"
            else:
                task.phase = "go"
            return
        if task.phase == "go":
            if self.vehicle_type == "plane":
                if task.kind == "rtl":
                    m.loiter(st, task.lat, task.lon, task.alt, m.loiter_radius, dt)
                    return
                left = m.step_to(st, task.lat, task.lon, st.alt, m.cruise(self.speed_request), 0.0, dt)
            else:
                left = m.step_to(st, task.lat, task.lon, task.alt if task.kind == "rtl" else st.alt,
                                 m.cruise(self.speed_request), 0.0, dt)
            if left is not None:
                m.stop_at_corner(st)
                task.phase = "descend"
            return
        # descend
        rel = st.alt - self.home[2]
        if self.vehicle_type == "plane":
            m._fly(st, st.yaw, m.v_min, self.home[2] - 1.0, dt)
            if rel <= 0.5:
                st.alt, st.vz = self.home[2], -0.1
        else:
            st.vn = st.ve = 0.0
            rate = m.dn if rel > LAND_SLOW_BELOW_M else m.land
            m.step_vertical(st, self.home[2] - 1.0, dt, rate_dn=rate)
        if st.alt <= self.home[2] + LANDED_ALT_M:
            st.alt = self.home[2]
            st.vn = st.ve = st.vz = st.speed = 0.0
            if self.vehicle_type == "plane":
                st.vz = 0.0
            self.landed = True
            seq = task.seq
            self.task = None
            if seq:
                self._reached(seq)
                self.events.text(f"Reached command #{seq}", mavlink.MAV_SEVERITY_INFO)
                self.mission_state = MS_COMPLETE
            self.events.landed()

    def _run_guided(self, dt: float) -> None:
        st, m, g = self.state, self.model, self.guided
        if g["lat"] is None:
            if self.t - g["t"] > GUIDED_VEL_TIMEOUT_S:
                g["vn"] = g["ve"] = g["vz"] = 0.0
            m.step_velocity(st, g["vn"], g["ve"], dt)
            if g["alt"] is not None and math.isfinite(g["alt"]):
                m.step_vertical(st, g["alt"], dt)
            return
        m.goto(st, g["lat"], g["lon"], g["alt"], g["vn"], g["ve"], dt)
