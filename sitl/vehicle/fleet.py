"""Many simulated vehicles in one process, driven by one selector thread (issue 5 item 1, issue 8 load test).

``SimFleet(3, base_port=0, speedup=20, seed=1)`` starts vehicles with system ids
1..3 on ephemeral ports (``base_port=14560`` gives ArduPilot-like fixed ports
14561..). Use it as a context manager or call ``start()``/``stop()``; ``stop``
joins the thread and closes every socket.
"""

from __future__ import annotations

import math
import selectors
import threading
import time
import traceback

from sitl.mavlink.fastpath import in_process_peer
from sitl.vehicle.config import VehicleConfig
from sitl.vehicle.faults import Faults
from sitl.vehicle.vehicle import SimVehicle

LOOP_IDLE_S = 0.02  # longest sleep of the loop (wall)
MIN_SLEEP_S = 0.0005


class SimClock:
    """Simulation clock: sim seconds = wall seconds since start x speedup.

    A ``manual`` clock stands still until :meth:`advance` moves it: the
    simulation then runs only as far as told, as fast as it can, so a flight
    driven from the same commands is reproducible step for step.
    """

    def __init__(self, speedup: float = 1.0, manual: bool = False):
        if not speedup > 0:
            raise ValueError("speedup must be > 0")
        self.speedup = float(speedup)
        self.manual = manual
        self.t0 = time.monotonic()
        self._t = 0.0

    def now(self) -> float:
        """Simulation seconds since the clock started."""
        if self.manual:
            return self._t
        return (time.monotonic() - self.t0) * self.speedup

    def advance(self, seconds: float) -> float:
        """Move a manual clock forward; returns the new time."""
        if not self.manual:
            raise RuntimeError("only a manual clock is advanced by hand")
        self._t += max(0.0, float(seconds))
        return self._t

    def wall_of(self, sim_t: float) -> float:
        """The monotonic wall time at which the simulation reaches ``sim_t``."""
        if self.manual:
            return time.monotonic() if sim_t <= self._t else math.inf
        return self.t0 + sim_t / self.speedup


class SimFleet:
    """A set of :class:`SimVehicle` on one event loop thread.

    ``configs`` is a number of vehicles (ids 1..n, the same default config)
    or a list of :class:`VehicleConfig`. ``seed`` seeds each vehicle's fault RNG
    (vehicle k gets seed + k) unless its config has its own seed.
    """

    def __init__(self, configs: int | list[VehicleConfig] = 1, base_port: int = 14560, speedup: float = 1.0,
                 seed: int = 0, config: VehicleConfig | None = None, faults: dict | None = None,
                 manual_clock: bool = False):
        if isinstance(configs, int):
            base = config or VehicleConfig()
            configs = [base.with_(sysid=i + 1) for i in range(configs)]
        self.configs = list(configs)
        self.base_port = base_port
        self.speedup = float(speedup)
        self.seed = seed
        self.manual_clock = manual_clock
        self.clock = SimClock(self.speedup, manual_clock)
        self.vehicles: list[SimVehicle] = []
        self._faults = faults or {}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._sel: selectors.BaseSelector | None = None
        self.loop_errors = 0
        self.last_loop_error: str | None = None
        try:
            for c in self.configs:
                if c.seed == 0 and seed:
                    c = c.with_(seed=seed + c.sysid)
                f = Faults(seed=c.seed, **self._faults)
                self.vehicles.append(SimVehicle(c, base_port=base_port, speedup=self.speedup, faults=f))
        except BaseException:
            for v in self.vehicles:
                v.close()
            raise

    def __enter__(self) -> "SimFleet":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def __getitem__(self, i: int) -> SimVehicle:
        return self.vehicles[i]

    def __len__(self) -> int:
        return len(self.vehicles)

    def by_sysid(self, sysid: int) -> SimVehicle:
        """The vehicle with MAVLink system id ``sysid``."""
        return next(v for v in self.vehicles if v.sysid == sysid)

    @property
    def ports(self) -> list[int]:
        """UDP ports of the vehicles, in order."""
        return [v.port for v in self.vehicles]

    def start(self) -> "SimFleet":
        """Start the loop thread (the simulation clock starts now)."""
        if self._thread is not None:
            return self
        self.clock = SimClock(self.speedup, self.manual_clock)
        by_id = {v.sysid: v for v in self.vehicles}

        def router(msg, addr, now, by_id=by_id):
            w = by_id.get(msg.target_system)
            if w is None:
                return False
            with w.lock:
                w.routed(msg, addr, now)
            return True

        for v in self.vehicles:
            v.sim_now = self.clock.now
            v.router = router
        self._sel = selectors.DefaultSelector()
        for v in self.vehicles:
            self._sel.register(v.sock, selectors.EVENT_READ, v)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-fleet", daemon=True)
        in_process_peer(+1)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop, join the thread, close every socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
            in_process_peer(-1)
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        for v in self.vehicles:
            v.close()

    def sim_time(self) -> float:
        """Current simulation time of the fleet clock (s)."""
        return self.clock.now()

    def advance(self, sim_seconds: float, timeout: float = 60.0) -> float:
        """Manual clock: run every vehicle ``sim_seconds`` further and wait until they are there."""
        target = self.clock.advance(sim_seconds)
        end = time.monotonic() + timeout
        while any(v.t + v.config.physics_dt_s <= target + 1e-9 for v in self.vehicles):
            if time.monotonic() > end or self._thread is None:
                raise TimeoutError(f"simulation did not reach t = {target:.2f} s")
            time.sleep(0.001)
        return target

    def _run(self) -> None:
        sel = self._sel
        vehicles = self.vehicles
        while not self._stop.is_set():
            now = time.monotonic()
            sim_target = self.clock.now()
            # next physics step due (wall), next delayed datagram
            wake = now + LOOP_IDLE_S
            for v in vehicles:
                w = v.next_wakeup()
                if w is not None and w < wake:
                    wake = w
                nxt = self.clock.wall_of(v.t + v.config.physics_dt_s)
                if nxt < wake:
                    wake = nxt
            timeout = max(0.0, wake - now)
            try:
                events = sel.select(timeout if timeout > MIN_SLEEP_S else 0)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                events = []
            now = time.monotonic()
            sim_target = self.clock.now()
            for key, _ in events:
                v = key.data
                with v.lock:
                    try:
                        v.on_readable(now)
                    except Exception:  # noqa: BLE001 - one vehicle's fault must not stop the fleet
                        self.loop_errors += 1
                        self.last_loop_error = traceback.format_exc()
            for v in vehicles:
                with v.lock:
                    try:
                        v.service(now, sim_target)
                    except Exception:  # noqa: BLE001
                        self.loop_errors += 1
                        self.last_loop_error = traceback.format_exc()
