"""``missionplan clear --connect ID=URL [--type mission|fence|rally|all]``: MISSION_CLEAR_ALL on vehicles (issue 6 part 2).

Resent until the vehicle's MISSION_ACK (clearing is idempotent); exit 1 when a
vehicle does not confirm.
"""

from __future__ import annotations

from sitl.mavlink.protocol import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY

NAME = "clear"
HELP = "clear the missions (and/or fence, rally) that vehicles hold"

_TYPES = {"mission": (MISSION_TYPE_MISSION,), "fence": (MISSION_TYPE_FENCE,), "rally": (MISSION_TYPE_RALLY,),
          "all": (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY)}


def add_arguments(parser) -> None:
    from missionplan.cli.upload import add_link_arguments

    add_link_arguments(parser, retries=False)
    parser.add_argument("--type", choices=sorted(_TYPES), default="mission", help="what to clear")


def run(args) -> int:
    from missionplan.core.errors import CommandError

    from missionplan.cli.upload import for_each_vehicle

    def clear(client):
        for t in _TYPES[args.type]:
            client.clear(t)

    results = for_each_vehicle(args, clear)
    failed = [vid for vid, _, err in results if err]
    for vid, _, err in results:
        print(f"vehicle {vid}: " + (f"FAILED: {err}" if err else f"cleared {args.type}"))
    if failed:
        raise CommandError(f"{len(failed)} of {len(results)} vehicles not cleared", 1)
    return 0
