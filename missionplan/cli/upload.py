"""``missionplan upload MISSIONDIR --connect ID=URL ...``: push a mission set to vehicles (issue 6 part 7).

Uploads run concurrently (:class:`sitl.gcs.fleet_upload.FleetUploader`); each vehicle
gets one line; a failure names the vehicle and the item and says how many
items the vehicle now holds. Exit 0 when every vehicle holds its mission, 1
otherwise, 2 on bad input.
"""

from __future__ import annotations

import sys

NAME = "upload"
HELP = "upload a mission set to vehicles over MAVLink (concurrently, loss-tolerant, verified)"


def parse_connect(values: list[str] | None) -> dict[int, str]:
    """``ID=URL`` strings -> {vehicle id: URL} (issue 6 part 1 URL forms)."""
    from missionplan.core.errors import InputError
    from sitl.mavlink.link import parse_url

    out: dict[int, str] = {}
    for v in values or []:
        vid, sep, url = v.partition("=")
        try:
            n = int(vid)
        except ValueError:
            n = None
        if not sep or n is None or n < 0:
            raise InputError(None, "--connect", f"expected ID=URL (e.g. 1=udpout:127.0.0.1:14561), got {v!r}")
        try:
            parse_url(url)
        except ValueError as exc:
            raise InputError(None, f"--connect {n}", str(exc)) from None
        if n in out:
            raise InputError(None, "--connect", f"vehicle {n} given twice")
        out[n] = url
    if not out:
        raise InputError(None, "--connect", "give at least one --connect ID=URL")
    return out


def add_link_arguments(parser, retries: bool = True) -> None:
    """The options upload, download (and fly) share."""
    parser.add_argument("--connect", action="append", metavar="ID=URL",
                        help="vehicle id and MAVLink connection, e.g. 1=udpout:127.0.0.1:14561 (repeatable)")
    parser.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key: 32 bytes, owner-only file")
    parser.add_argument("--wait", type=float, default=10.0, metavar="S", help="wait for a vehicle's heartbeat (s)")
    if retries:
        parser.add_argument("--retries", type=int, default=2, metavar="N",
                            help="whole-upload retries per vehicle before giving up (default 2)")
        parser.add_argument("--pipeline", action="store_true",
                            help="to ArduPilot vehicles, send items ahead of the requests (several times "
                                 "faster; off: the plain MAVLink exchange)")


def for_each_vehicle(args, action) -> list[tuple[int, object, str | None]]:
    """Open the ``--connect`` links (signed with ``--signing-key``), find each vehicle by heartbeat and run
    ``action(sitl.gcs.transfer.MissionClient) -> result`` for all of them concurrently.

    Returns ``(vehicle id, result, None)`` or ``(vehicle id, None, error message)`` per vehicle, by id.
    """
    from concurrent.futures import ThreadPoolExecutor

    from sitl.mavlink.link import LinkError
    from sitl.mavlink.signing import load_signing_key
    from sitl.gcs.connections import FleetLinks
    from sitl.gcs.transfer import MissionClient, TransferError

    conns = parse_connect(args.connect)
    key = load_signing_key(args.signing_key) if args.signing_key else None

    with FleetLinks(conns, signing_key=key, vehicle_wait_s=args.wait) as links:
        def one(vid):
            try:
                return vid, action(MissionClient(links.vehicle(vid))), None
            except (LinkError, TransferError) as exc:
                return vid, None, str(exc)

        with ThreadPoolExecutor(max_workers=len(conns)) as pool:
            return list(pool.map(one, sorted(conns)))


def add_arguments(parser) -> None:
    parser.add_argument("missiondir", help="mission set directory (missions.json + vehicle-<id>.plan)")
    add_link_arguments(parser)
    parser.add_argument("--verify", action="store_true",
                        help="download each mission back and compare it (lost final ACKs are always settled so)")
    parser.add_argument("--vehicles", metavar="IDS", help="only these vehicle ids, comma-separated")


def run(args) -> int:
    from missionplan.core.errors import CommandError
    from missionplan.core.errors import InputError
    from missionplan.export.missionset import load_mission_set
    from sitl.mavlink.signing import load_signing_key
    from sitl.gcs.fleet_upload import FleetUploader

    conns = parse_connect(args.connect)
    if args.retries < 0:
        raise InputError(None, "--retries", "must be >= 0")
    key = load_signing_key(args.signing_key) if args.signing_key else None
    missions = sorted(load_mission_set(args.missiondir).vehicles, key=lambda m: m.vehicle_id)
    if args.vehicles:
        try:
            want = {int(x) for x in args.vehicles.split(",") if x.strip()}
        except ValueError:
            raise InputError(None, "--vehicles", f"expected comma-separated ids, got {args.vehicles!r}") from None
        missions = [m for m in missions if m.vehicle_id in want]
    else:
        connected = [m for m in missions if m.vehicle_id in conns]
        skipped = [m.vehicle_id for m in missions if m.vehicle_id not in conns]
        if connected and skipped:  # (none connected: the error below names them all)
            print(f"not uploading vehicle(s) {', '.join(map(str, skipped))}: no --connect given", file=sys.stderr)
        missions = connected or missions
    missing = [m.vehicle_id for m in missions if m.vehicle_id not in conns]
    if missing:
        raise InputError(None, "--connect", f"no connection for vehicle(s) {', '.join(map(str, missing))}")

    def event(vid, text):
        print(text if text.startswith("vehicle") else f"vehicle {vid}: {text}", flush=True)

    up = FleetUploader(conns, verify=args.verify, retries=args.retries, signing_key=key,
                       vehicle_wait_s=args.wait, on_event=event, pipeline=args.pipeline)
    results = up.upload(missions)
    bad = [r for r in results if not r.ok]
    if bad:
        raise CommandError(f"{len(bad)} of {len(results)} vehicles failed: "
                           + ", ".join(str(r.vehicle_id) for r in bad), 1)
    print(f"all {len(results)} vehicles hold their missions", file=sys.stderr)
    return 0
