"""``missionplan sim``: run N simulated ArduPilot-like autopilots on UDP until Ctrl-C (issue 5 item 1).

Vehicle k listens on 127.0.0.1:(base-port + k) (connect with
``udpout:127.0.0.1:PORT``); homes from ``--home`` (all vehicles, spaced 10 m
east of each other) or from a scenario's vehicle starts. Conventions:
``sitl.vehicle`` package docstring.

With ``--ardupilot [PATH] [--defaults PARMFILE]`` it runs ArduPilot SITL
instead (one arducopter/arduplane per vehicle, TCP 5760+10N; issue 7 part 2):
:func:`_run_ardupilot` with :class:`sitl.launch.ardupilot_sitl.ArduPilotSITL`. ``--param
NAME=VALUE`` (ArduPilot names) sets parameters of either simulator.
"""

from __future__ import annotations

import sys
import time
from typing import Sequence

NAME = "sim"
HELP = "run simulated autopilots (MAVLink 2 over UDP) for missionplan, MAVSDK, MAVProxy or QGroundControl"

HOME_SPACING_M = 10.0


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=int, default=None, metavar="N", help="number of vehicles (default 1, "
                        "or one per scenario vehicle)")
    parser.add_argument("--base-port", type=int, default=14560, help="vehicle k listens on base-port + k")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--home", default=None, metavar="LAT,LON,ALT", help="home of vehicle 1 (alt AMSL, m); "
                       "write --home=-35.36,149.16,584 when the latitude is negative")
    where.add_argument("--scenario", default=None, metavar="TOML", help="homes and system ids from a scenario")
    parser.add_argument("--speedup", type=float, default=1.0, help="simulation speed over wall time")
    parser.add_argument("--type", dest="vehicle_type", choices=("copter", "plane"), default="copter")
    for name, text in (("loss", "drop probability per datagram"), ("dup", "duplication probability"),
                       ("reorder", "reordering probability"), ("latency-ms", "one-way latency (ms)"),
                       ("jitter-ms", "extra random latency 0..J ms")):
        parser.add_argument(f"--{name}", type=float, default=0.0, help=f"{text}, both directions")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault random numbers")
    parser.add_argument("--out", action="append", default=[], metavar="HOST:PORT",
                        help="also send to this address (e.g. 127.0.0.1:14550 for QGroundControl); repeatable")
    parser.add_argument("--signing-key", default=None, metavar="FILE", help="32-byte key (owner-only file): "
                        "accept only signed packets")
    parser.add_argument("--ardupilot-like", action="store_true", help="ArduPilot's boot and protocol timings "
                        "(NO_SPACE 2 s, EKF 40 s, non-atomic uploads)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S wall seconds")
    _add_ardupilot_arguments(parser)  # --ardupilot PATH --defaults PARMFILE ... (ArduPilot SITL bridge)


def _parse_home(text: str):
    from missionplan.core.errors import InputError

    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(None, "--home", f"expected LAT,LON,ALT, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise InputError(None, "--home", "latitude/longitude out of range")
    return lat, lon, alt


def _homes(args) -> list[tuple[int, tuple[float, float, float]]]:
    from missionplan.core.errors import InputError
    from sitl.vehicle.kinematics import fwd

    if args.scenario:
        from missionplan.world.geodesy import LocalFrame
        from missionplan.core.scenario import load_scenario

        sc = load_scenario(args.scenario)
        frame = LocalFrame(sc.area.origin)
        out = []
        for v in sc.vehicles:
            lat, lon = frame.to_geodetic(*v.start_m)
            out.append((v.id, (float(lat), float(lon), sc.area.origin.alt_amsl_m)))
        if args.vehicles is not None:
            if args.vehicles > len(out):
                raise InputError(args.scenario, "vehicles", f"has {len(out)} vehicles, --vehicles asks {args.vehicles}")
            out = out[:args.vehicles]
        return out
    n = 1 if args.vehicles is None else args.vehicles
    if n < 1:
        raise InputError(None, "--vehicles", "must be at least 1")
    lat0, lon0, alt0 = _parse_home(args.home) if args.home else (-35.363261, 149.165230, 584.0)
    out = []
    for k in range(n):
        lat, lon = fwd(lat0, lon0, 90.0, HOME_SPACING_M * k)
        out.append((k + 1, (lat, lon, alt0)))
    return out


def _addr(text: str):
    from missionplan.core.errors import InputError

    host, _, port = text.rpartition(":")
    try:
        return (host or "127.0.0.1", int(port))
    except ValueError:
        raise InputError(None, "--out", f"expected HOST:PORT, got {text!r}") from None


def _params(args) -> dict[str, float]:
    """``--param NAME=VALUE`` (ArduPilot names, e.g. WPNAV_RADIUS=1000), for either simulator; the last wins."""
    import math

    from missionplan.core.errors import InputError

    out: dict[str, float] = {}
    for text in getattr(args, "param", None) or []:
        name, sep, value = text.partition("=")
        name = name.strip()
        try:
            v = float(value)
        except ValueError:
            sep = ""
        if not sep or not name or not math.isfinite(v):
            raise InputError(None, "--param", f"expected NAME=VALUE, got {text!r}")
        out[name] = v
    return out


def _builtin_params(args) -> tuple[tuple[str, float], ...]:
    """``--param`` for the built-in vehicles: only the parameters they know."""
    from missionplan.core.errors import InputError
    from sitl.vehicle.params import Params

    known = set(Params(args.vehicle_type).names())
    params = _params(args)
    for name in params:
        if name not in known:
            raise InputError(None, "--param", f"unknown {args.vehicle_type} parameter {name!r} "
                             f"(known: {', '.join(sorted(known))})")
    return tuple(params.items())


def run(args) -> int:
    if getattr(args, "ardupilot", None) is not None:
        return _run_ardupilot(args, _homes(args))
    from missionplan.core.errors import CommandError
    from missionplan.core.errors import InputError
    from sitl.vehicle import SimFleet, VehicleConfig
    from sitl.mavlink.signing import load_signing_key

    if not args.speedup > 0:
        raise InputError(None, "--speedup", "must be > 0")
    for name in ("loss", "dup", "reorder"):
        if not 0.0 <= getattr(args, name) <= 1.0:
            raise InputError(None, f"--{name}", "must be within 0..1")
    key = load_signing_key(args.signing_key) if args.signing_key else None
    params = _builtin_params(args)
    outs = tuple(_addr(a) for a in args.out)
    make = VehicleConfig.ardupilot_like if args.ardupilot_like else VehicleConfig
    configs = [make(sysid=sysid, vehicle_type=args.vehicle_type, home=home, out_addresses=outs, signing_key=key,
                    seed=args.seed + sysid, params=params) for sysid, home in _homes(args)]
    faults = dict(loss_rx=args.loss, loss_tx=args.loss, dup_rx=args.dup, dup_tx=args.dup, reorder_rx=args.reorder,
                  reorder_tx=args.reorder, latency_ms_rx=args.latency_ms, latency_ms_tx=args.latency_ms,
                  jitter_ms_rx=args.jitter_ms, jitter_ms_tx=args.jitter_ms)
    try:
        fleet = SimFleet(configs, base_port=args.base_port, speedup=args.speedup, seed=args.seed, faults=faults)
    except OSError as exc:
        raise CommandError(f"cannot bind UDP ports from {args.base_port + 1}: {exc.strerror or exc}") from None
    with fleet:
        for v in fleet.vehicles:
            h = v.home
            print(f"vehicle {v.sysid} ({v.config.vehicle_type}): udp 127.0.0.1:{v.port}  "
                  f"connect with udpout:127.0.0.1:{v.port}  home {h[0]:.7f},{h[1]:.7f},{h[2]:.1f}", flush=True)
        print(f"speedup {args.speedup:g}; Ctrl-C to stop", flush=True)
        end = None if args.duration is None else time.monotonic() + args.duration
        try:
            while end is None or time.monotonic() < end:
                time.sleep(0.1 if end is None else max(0.0, min(0.1, end - time.monotonic())))
        except KeyboardInterrupt:
            print("stopping", file=sys.stderr)
    for v in fleet.vehicles:
        s = v.server.stats
        print(f"vehicle {v.sysid}: {v.stats['rx_messages']} messages in, {v.stats['tx_messages']} out, "
              f"{s['uploads_ok']} uploads accepted, {s['uploads_failed']} failed", flush=True)
    return 0


# ------------------------------------------------------------------ `missionplan sim --ardupilot`

#: `missionplan sim` options that only the built-in simulator has (their "off" values)
_BUILTIN_ONLY = {"loss": 0.0, "dup": 0.0, "reorder": 0.0, "latency_ms": 0.0, "jitter_ms": 0.0,
                 "signing_key": None, "ardupilot_like": False}


def _add_ardupilot_arguments(parser) -> None:
    """The ``missionplan sim`` options of the ArduPilot SITL path (issue 7.2)."""
    from sitl.launch.ardupilot_sitl import READY_TIMEOUT_S
    from sitl.launch.locate import BINARY_ENV, DEFAULTS_ENV, SHIPPED_DEFAULTS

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


def _ardupilot_options(args, homes) -> dict:
    """ArduPilotSITL keyword arguments from parsed ``missionplan sim`` options; InputError on bad ones."""
    from missionplan.core.errors import InputError
    from sitl.launch.locate import HOST, MAX_INSTANCE
    from sitl.launch.parameters import SITLHome, compass_yaw_deg

    for name, off in _BUILTIN_ONLY.items():
        if getattr(args, name, off) != off:
            raise InputError(None, f"--{name.replace('_', '-')}", "only for the built-in simulator, not with "
                             "--ardupilot (use 'missionplan relay' for a lossy link)")
    params = _params(args)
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


def _run_ardupilot(args, homes: Sequence[tuple[int, tuple[float, float, float]]], out=print) -> int:
    """``missionplan sim --ardupilot``: launch one SITL per vehicle, wait until ready, print the connections,
    run until Ctrl-C or ``--duration``, tear down. ``homes``: (sysid, (lat, lon, alt AMSL)) per vehicle."""
    import signal
    import threading
    import warnings

    from missionplan.core.errors import CommandError
    from sitl.launch.ardupilot_sitl import ArduPilotSITL
    from sitl.launch.errors import SITLError, SITLSpeedWarning

    kwargs = _ardupilot_options(args, homes)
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
