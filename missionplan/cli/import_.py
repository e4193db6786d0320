"""``missionplan import OUT.toml --area FILE ...``: a contract scenario from a search team's files (issue 16).

Writes ``OUT.toml`` with ``OUT-map.npy`` (the prior) and ``OUT-mask.npy`` (the area), so that
``plan``, ``export``, ``fly`` and ``demo`` work on it unchanged; see :mod:`missionplan.geo`.
The prior options may be mixed, each followed by ``--weight W`` (weights are normalised);
``--poa-field`` belongs to the ``--prior-segments`` before it and ``--rings`` to the
``--prior-point`` before it.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

NAME = "import"
HELP = "write a scenario from a search team's files: area, prior, buildings, no-fly zones, launch points"


class _Prior(argparse.Action):
    """Collects the prior options in order: components, and the options that qualify the last one."""

    def __call__(self, parser, namespace, values, option_string=None):
        events = list(getattr(namespace, "prior_events", None) or [])
        events.append((self.dest, values, option_string))
        namespace.prior_events = events


def add_arguments(p: argparse.ArgumentParser) -> None:
    # "-35.27,149.16" is a value, not an option: argparse before Python 3.13 takes only plain negative
    # numbers for values; 3.13 takes anything starting "-<digit>", as set here for every version
    p._negative_number_matcher = re.compile(r"^-\.?\d")
    p.add_argument("out", metavar="OUT.toml", type=Path, help="scenario to write (its map and mask beside it)")
    p.add_argument("--area", action="append", required=True, metavar="FILE[#NAME]",
                   help="search area: GeoJSON (CalTopo/SARTopo features picked by title), KML/KMZ (Polygon or "
                        "closed LineString), QGC .plan (inclusion fence or Survey polygon) or LAT,LON,RADIUS_M; "
                        "several are joined")
    g = p.add_argument_group("grid and flight")
    g.add_argument("--cell-size", type=float, default=50.0, metavar="M", help="cell side in metres (default 50)")
    g.add_argument("--altitude", type=float, default=60.0, metavar="M", help="flight altitude above ground (60)")
    g.add_argument("--speed", type=float, default=10.0, metavar="M_S", help="cruise speed in m/s (default 10)")
    g.add_argument("--vehicles", type=int, default=3, metavar="N", help="number of UAVs (default 3)")
    g.add_argument("--endurance", default=None, metavar="TIME",
                   help="flight time per vehicle, e.g. 25min or 1h10m: the steps are what is left after take-off, "
                        "transit and landing as the exporter times them")
    g.add_argument("--steps", type=int, default=None, metavar="T", help="time steps T (instead of --endurance)")
    g.add_argument("--vehicle", choices=("copter", "plane"), default="copter",
                   help="vehicle type for the endurance's climb, transit and descent (default copter)")
    g.add_argument("--detection-probability", type=float, default=0.8, metavar="G",
                   help="probability that one look at the target's cell finds it (default 0.8)")
    g.add_argument("--fov-radius", type=float, default=None, metavar="M",
                   help="a look covers the cells whose centre lies within M of the vehicle's (default: the cell "
                        "size, one cell per look)")
    g.add_argument("--ground-elevation", type=float, default=0.0, metavar="M",
                   help="the ground's elevation AMSL in metres (the origin's altitude; default 0)")
    g.add_argument("--seed", type=int, default=0, help="the scenario's seed (default 0)")
    pr = p.add_argument_group("prior (uniform over the area when none is given)")
    pr.add_argument("--prior-segments", dest="segments", action=_Prior, metavar="FILE",
                    help="segments with a POA each (CalTopo/SARTopo GeoJSON, KML), spread by area overlap")
    pr.add_argument("--poa-field", dest="poa_field", action=_Prior, metavar="NAME",
                    help="the segments' POA property (a number or e.g. '12%%')")
    pr.add_argument("--prior-point", dest="point", action=_Prior, metavar="LAT,LON|FILE",
                    help="last known point / initial planning point of the ring model")
    pr.add_argument("--rings", dest="rings", action=_Prior, metavar="D25,D50,D75,D95",
                    help="distances holding 25/50/75/95 %% of found subjects, e.g. 0.6,1.8,3.2,7.0km")
    pr.add_argument("--prior-raster", dest="raster", action=_Prior, metavar="FILE.tif",
                    help="probability raster in any CRS, resampled conserving mass (nodata respected)")
    pr.add_argument("--weight", dest="weight", action=_Prior, type=float, metavar="W",
                    help="weight of the prior component before it (default 1; normalised)")
    ob = p.add_argument_group("obstacles and vehicles")
    ob.add_argument("--buildings", action="append", default=[], metavar="FILE",
                    help="building footprints (OSM overpass-turbo or JOSM GeoJSON, KML): height from 'height', "
                         "else 'building:levels' x 3 m, else --default-building-height")
    ob.add_argument("--default-building-height", type=float, default=10.0, metavar="M",
                    help="height of a building with neither (default 10)")
    ob.add_argument("--nofly", action="append", default=[], metavar="FILE|LAT,LON,RADIUS_M",
                    help="no-fly zones (the --area formats; a QGC .plan's exclusion fences), optional floor and "
                         "ceiling properties")
    ob.add_argument("--launch", action="append", default=[], metavar="FILE|LAT,LON",
                    help="launch points (placemarks, GPX waypoints, GeoJSON points or LAT,LON); one per vehicle, or "
                         "shared")
    ob.add_argument("--land", action="append", default=[], metavar="FILE|LAT,LON",
                    help="landing points (default: the launch points)")


def _priors(events) -> tuple:
    """PriorSpecs from the ordered prior options (module doc)."""
    from missionplan.core.errors import InputError
    from missionplan.geo.prior import PriorSpec
    from missionplan.geo.values import parse_distances_m

    specs: list[dict] = []
    for dest, value, flag in events or []:
        if dest in ("segments", "point", "raster"):
            specs.append({"kind": dest, "source": value})
            continue
        kind = {"poa_field": "segments", "rings": "point"}.get(dest)
        target = next((s for s in reversed(specs) if kind is None or s["kind"] == kind), None)
        if target is None:
            raise InputError(None, flag, "must follow the prior option it qualifies (--prior-segments, "
                                         "--prior-point or --prior-raster)")
        if dest == "weight":
            target["weight"] = float(value)
        elif dest == "poa_field":
            target["poa_field"] = value
        else:
            target["rings_m"] = tuple(parse_distances_m(value, flag))
    return tuple(PriorSpec(**s) for s in specs)


def run(args: argparse.Namespace) -> int:
    from missionplan.geo.importer import ImportOptions, import_scenario
    from missionplan.geo.values import parse_duration_s

    endurance = parse_duration_s(args.endurance, "--endurance") if args.endurance is not None else None
    opts = ImportOptions(areas=tuple(args.area), cell_size_m=args.cell_size, altitude_m=args.altitude,
                         speed_m_s=args.speed, vehicles=args.vehicles, steps=args.steps, endurance_s=endurance,
                         priors=_priors(getattr(args, "prior_events", None)), buildings=tuple(args.buildings),
                         default_building_height_m=args.default_building_height, nofly=tuple(args.nofly),
                         launch=tuple(args.launch), land=tuple(args.land),
                         detection_probability=args.detection_probability, fov_radius_m=args.fov_radius,
                         ground_elevation_m=args.ground_elevation, vehicle_type=args.vehicle, seed=args.seed)
    result = import_scenario(opts)
    path = result.write(args.out)
    print(f"wrote {path} (+ {path.stem}-map.npy, {path.stem}-mask.npy)")
    for line in result.summary:
        print(f"  {line}")
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0
