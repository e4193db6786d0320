"""``missionplan relay --listen A --to B --loss 0.3 [...]``: a lossy UDP relay for testing links (issue 11 part 4).

Point the ground station at ``--listen`` and the relay at the vehicle's UDP
port with ``--to``. ``--loss/--dup/--delay-ms/--jitter-ms`` apply both ways;
``--up-*`` (ground -> vehicle) and ``--down-*`` (vehicle -> ground) override
per direction. Stops on Ctrl-C or after ``--duration`` seconds, then prints
what it did.
"""

from __future__ import annotations

import sys

NAME = "relay"
HELP = "lossy UDP relay between a ground station and a vehicle (loss, duplication, delay, jitter)"

_FIELDS = (("loss", float, "drop probability"), ("dup", float, "duplication probability"),
           ("delay-ms", float, "fixed delay (ms)"), ("jitter-ms", float, "extra uniform random delay 0..J ms"))


def add_arguments(parser) -> None:
    parser.add_argument("--listen", required=True, metavar="[HOST:]PORT", help="where ground stations send (loopback by default)")
    parser.add_argument("--to", required=True, metavar="[HOST:]PORT", help="the vehicle's UDP address")
    for name, typ, text in _FIELDS:
        parser.add_argument(f"--{name}", type=typ, default=0.0, help=f"{text}, both directions")
        parser.add_argument(f"--up-{name}", type=typ, default=None, help=f"{text}, ground -> vehicle")
        parser.add_argument(f"--down-{name}", type=typ, default=None, help=f"{text}, vehicle -> ground")
    parser.add_argument("--seed", type=int, default=None, help="random seed (same seed, same drops)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")


def _impairment(args, direction):
    from missionplan.core.errors import InputError
    from sitl.launch.relay import Impairment

    vals = {}
    for name, _, _ in _FIELDS:
        attr = name.replace("-", "_")
        v = getattr(args, f"{direction}_{attr}")
        vals[attr] = getattr(args, attr) if v is None else v
    try:
        return Impairment(**vals)
    except ValueError as exc:
        raise InputError(None, f"--{direction}", str(exc)) from None


def run(args) -> int:
    from missionplan.core.errors import InputError
    from sitl.launch.relay import UdpRelay

    up, down = _impairment(args, "up"), _impairment(args, "down")
    try:
        relay = UdpRelay(args.listen, args.to, up=up, down=down, seed=args.seed)
    except ValueError as exc:
        raise InputError(None, "--listen/--to", str(exc)) from None
    try:
        relay.start()
    except OSError as exc:
        raise InputError(None, "--listen", f"cannot bind {args.listen}: {exc.strerror or exc}") from None
    host, port = relay.listen_address
    print(f"relay {host}:{port} -> {relay.to[0]}:{relay.to[1]}  up {up}  down {down}", file=sys.stderr, flush=True)
    try:
        relay.run(args.duration)
    except KeyboardInterrupt:
        relay.stop()
    for d in ("up", "down"):
        s = relay.stats_[d]
        print(f"{d:4s}: {s['in']} in, {s['dropped']} dropped, {s['duplicated']} duplicated, {s['out']} out",
              file=sys.stderr)
    return 0
