"""The simulated autopilot: ArduPilot-like MAVLink 2 vehicles on UDP (issues 5, 8 part 4, 10 part 1).

Conventions other parts of missionplan rely on:

- **Ports.** The vehicle with system id k listens on UDP ``127.0.0.1:(base_port + k)``;
  the default base is 14560, so id 1 is on 14561. ``base_port=0`` gives every
  vehicle an ephemeral port (read ``vehicle.port``); ``VehicleConfig.port``
  fixes one. Component id 1 (autopilot).
- **Peers.** A vehicle sends everything (replies and telemetry) to every address
  it has heard a valid packet from in the last ``peer_timeout_s`` (30 s), so
  ``udpout:127.0.0.1:14561`` clients (pymavlink, MAVSDK ``udpout://``,
  MAVProxy ``--master udpout:``) work; ``VehicleConfig.out_addresses`` adds
  fixed destinations (e.g. ``(("127.0.0.1", 14550),)`` for QGroundControl).
  Packets addressed to another vehicle of the same fleet are routed to it (so one
  GCS ``udpin`` socket fed by ``out_addresses`` reaches every vehicle by system id).
  SYSTEM_TIME carries the simulated UTC (``utc_start`` + sim time) used by NAV_DELAY.
- **In-process API.** ``SimFleet(n or [VehicleConfig...], base_port=0, speedup=20, seed=1)``
  is a context manager (``start()``/``stop()``: one thread, all sockets closed);
  ``fleet.vehicles[i]`` is a :class:`SimVehicle` with ``.port``, ``.sysid``,
  ``.mission`` (tuple of :class:`sitl.mavlink.protocol.MissionItem`, home at
  seq 0, as a download returns it), ``.fence``, ``.rally``, ``.state`` /
  ``.position`` (lat, lon, alt AMSL), ``.mode``, ``.armed``, ``.params``
  (ArduPilot names), ``.faults`` (a mutable :class:`Faults`: ``loss_rx``,
  ``loss_tx``, ``dup_*``, ``reorder_*``, ``latency_ms_*``, ``jitter_ms_*``;
  ``faults.set_all(loss=0.3)``), ``.kill()`` / ``.revive()`` (stop / resume
  all traffic; the airframe keeps flying), ``.load_mission(items)``,
  ``.reached_log`` ((sim t, seq) of every MISSION_ITEM_REACHED sent),
  ``.server.stats``.
- **Boot.** ``VehicleConfig.first_heartbeat_s`` (silent before), ``storage_ready_s``
  (MISSION_COUNT gets NO_SPACE "Only 0 items are supported" before it) and
  ``ekf_ready_s`` (arming refused "PreArm: Need Position Estimate",
  GLOBAL_POSITION_INT 0,0 before it), in simulation seconds; small by default,
  ArduPilot's 1 s / 2 s / 40 s in ``VehicleConfig.ardupilot_like()`` (which also
  paces uploads at ArduCopter's 5.7 ms per item: ``item_turnaround_s``).
- **Clock.** Simulation time = wall time since ``start()`` x ``speedup``; physics
  in fixed steps (``physics_dt_s``); fault RNG seeded (``seed``). Telemetry at
  ArduPilot-like rates in simulation time (GLOBAL_POSITION_INT and ATTITUDE
  10 Hz, VFR_HUD 4 Hz, GPS_RAW_INT 2 Hz, HEARTBEAT, SYS_STATUS, MISSION_CURRENT,
  EXTENDED_SYS_STATE, FENCE_STATUS, SYSTEM_TIME 1 Hz, HOME_POSITION 0.2 Hz), each stream
  capped at ``telemetry_max_wall_hz`` wall rate. Mission protocol timers
  (1.003 s re-request, 8 s cancel) run on wall time by default
  (``protocol_clock="wall"``, like a real vehicle on a real link) or on the
  simulation clock (``"sim"``, like SITL with --speedup; the ardupilot_like preset).
  ``SimFleet(..., manual_clock=True)``: the clock stands still until
  ``fleet.advance(sim_seconds)`` (which returns when every vehicle is there), so
  a flight driven by the same commands is reproducible step for step.
- **Uploads** are atomic by default (``atomic_upload=True``: a failed upload leaves
  the old mission); ``atomic_upload=False`` imitates ArduPilot exactly.
- **Arming** needs the EKF, a stored mission (``require_mission_to_arm``), a
  valid fence and (copter) an armable mode: STABILIZE, ALT_HOLD, LOITER or GUIDED
  ("Arm: Mode not armable" in AUTO). Start like ArduPilot: GUIDED, arm,
  MISSION_START. AUTO while landed also starts the mission unless
  ``auto_needs_mission_start`` (ArduPilot: only MISSION_START does).
- **Mission progress**: MISSION_CURRENT (seq, total = items without home,
  mission_state, mission_mode) steps through NAV items only; MISSION_ITEM_REACHED
  is a single slot per physics step (a waypoint followed by a DO item is
  reported as the DO item's seq, as ArduPilot does).
- **Signing.** ``VehicleConfig(signing_key=32 bytes)``: only packets signed with
  that key are accepted (replays dropped), replies are signed.
- **Parameters** (PARAM_REQUEST_LIST/READ, PARAM_SET answered with PARAM_VALUE),
  ArduPilot names and units: WPNAV_SPEED/RADIUS/ACCEL/JERK/SPEED_UP/SPEED_DN,
  ANGLE_MAX, LAND_SPEED, RTL_ALT, FENCE_ENABLE, FENCE_TYPE, FS_GCS_ENABLE/FS_GCS_TIMEOUT
  (copter); AIRSPEED_CRUISE/MIN/MAX, ROLL_LIMIT_DEG, WP_RADIUS, WP_LOITER_RAD (plane).
- **Copter model** (issue 10): jerk-limited S-curve legs, corner speed from a blend
  arc growing with WPNAV_RADIUS, speed-ups from DO_CHANGE_SPEED (mission item or
  COMMAND_LONG/INT) applied 3 s late, slow-downs at once; calibrated on ArduCopter
  SITL tlogs (tools/calibrate_copter.py: search duration within 1 %, lateness
  per turn within 3 %, default and tuned navigation settings).
- **GCS failsafe**: FS_GCS_ENABLE 1 RTL, 2 AUTO (resume the stored mission at the
  current item, also from GUIDED; set MISSION_SET_CURRENT while guiding), 5 LAND,
  7 BRAKE, after FS_GCS_TIMEOUT s (sim) without a HEARTBEAT of type GCS. Default off.
- **STATUSTEXT** as ArduPilot words them: "Flight plan received", "Mission upload
  timeout", "Only N items are supported", "Mission: 2 WP", "Reached command #2",
  "PreArm: ...", "Fence Breached", "ArduPilot Ready", "GCS Failsafe".
- **Offline.** ``sitl.vehicle.offline.fly(items, home, params=...)`` flies a mission
  with the same navigator and kinematics, no sockets, as fast as possible.

Modules: config (VehicleConfig), faults (Faults), mission_server (protocol),
navigator (modes, mission runner), kinematics (copter/plane on WGS84), fence,
params, commands (the COMMAND_LONG/INT table), telemetry (streams), vehicle
(SimVehicle), fleet (SimFleet, SimClock), offline (fly). Signing, the item codec
and ArduPilot's storage rules are :mod:`sitl.mavlink`'s (shared with the client).
"""

from sitl.vehicle.config import VehicleConfig
from sitl.vehicle.faults import Faults
from sitl.vehicle.fleet import SimClock, SimFleet
from sitl.vehicle.vehicle import SimVehicle

__all__ = ["Faults", "SimClock", "SimFleet", "SimVehicle", "VehicleConfig"]
