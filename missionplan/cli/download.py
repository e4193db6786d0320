"""``missionplan download --connect ID=URL [--out DIR] [--type mission|fence|rally|all]``: read missions back.

Prints one line per item (or writes ``vehicle-<id>.json`` per vehicle with
``--out``, atomically). Exit 1 when a vehicle cannot be read.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from sitl.mavlink.protocol import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY

NAME = "download"
HELP = "download the missions (and fence, rally) that vehicles hold"

_TYPES = {"mission": (MISSION_TYPE_MISSION,), "fence": (MISSION_TYPE_FENCE,), "rally": (MISSION_TYPE_RALLY,),
          "all": (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY)}


def add_arguments(parser) -> None:
    from missionplan.cli.upload import add_link_arguments

    add_link_arguments(parser, retries=False)
    parser.add_argument("--type", choices=sorted(_TYPES), default="mission", help="what to download")
    parser.add_argument("--out", metavar="DIR", help="write vehicle-<id>.json files here instead of printing")


def _item_dict(it):
    d = dataclasses.asdict(it)
    return {k: (None if isinstance(v, float) and v != v else v) for k, v in d.items()}


def run(args) -> int:
    from missionplan.core.errors import CommandError
    from missionplan.core.fileio import atomic_write_json

    from missionplan.cli.upload import for_each_vehicle
    from sitl.gcs.transfer import MISSION_TYPE_NAMES

    results = for_each_vehicle(args, lambda client: {t: client.download(t) for t in _TYPES[args.type]})
    failed = []
    for vid, got, err in results:
        if err:
            print(f"vehicle {vid}: FAILED: {err}")
            failed.append(vid)
            continue
        if args.out:
            doc = {"vehicle_id": vid,
                   **{MISSION_TYPE_NAMES[t]: [_item_dict(i) for i in items] for t, items in got.items()}}
            path = atomic_write_json(Path(args.out) / f"vehicle-{vid}.json", doc)
            print(f"vehicle {vid}: " + ", ".join(f"{len(v)} {MISSION_TYPE_NAMES[t]} items" for t, v in got.items())
                  + f" -> {path}")
            continue
        for t, items in got.items():
            print(f"vehicle {vid}: {len(items)} {MISSION_TYPE_NAMES[t]} items")
            for seq, it in enumerate(items):
                print(f"  {seq:4d} cmd {it.command:5d} frame {it.frame:2d} "
                      f"p {it.param1:g} {it.param2:g} {it.param3:g} {it.param4:g} "
                      f"lat {it.x / 1e7:.7f} lon {it.y / 1e7:.7f} alt {it.z:g}")
    if failed:
        raise CommandError(f"{len(failed)} of {len(results)} vehicles could not be read", 1)
    return 0
