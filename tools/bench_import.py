#!/usr/bin/env python3
"""Benchmark ``missionplan import`` on a big real search (issue 16): target under 10 s and 2 GiB.

A 10 km x 10 km area (Google Earth KML) at 50 m cells (200 x 200), 5,000 OSM building polygons
(overpass-turbo GeoJSON; 2 % of them tall enough to be no-fly), a 3,000 x 3,000 GeoTIFF prior in UTM
with nodata, a last known point with rings and a launch point outside the area. The inputs are
written first; then ``missionplan import`` runs in a child process of its own, timed, with its
peak resident memory from ``getrusage(RUSAGE_CHILDREN)``. For scale, the same child process also
times what any reader of these inputs must do anyway: parse the GeoJSON and read the raster.

    python tools/bench_import.py [--buildings 5000] [--raster 3000] [--side-km 10] [--cell 50]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missionplan.core.scenario import Origin  # noqa: E402
from missionplan.world.geodesy import LocalFrame  # noqa: E402

CENTRE = (-35.30, 149.10)


def write_inputs(d: Path, side_m: float, n_buildings: int, raster_px: int, seed: int = 16) -> dict[str, str]:
    """The benchmark's input files, in the shape the real tools write them."""
    import rasterio
    from pyproj import Transformer
    from rasterio.transform import from_origin

    rng = np.random.default_rng(seed)
    frame = LocalFrame(Origin(CENTRE[0], CENTRE[1], 0.0))
    h = side_m / 2
    ring = np.array([[-h, -h], [h, -h * 0.9], [h * 0.95, h], [-h * 0.2, h * 1.02], [-h, h * 0.6]])
    lat, lon = frame.to_geodetic(ring[:, 0], ring[:, 1])
    coords = " ".join(f"{o},{a},0" for a, o in zip(np.append(lat, lat[0]), np.append(lon, lon[0])))
    (d / "area.kml").write_text('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2">'
                                f"<Document><Placemark><name>area</name><Polygon><outerBoundaryIs><LinearRing>"
                                f"<coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs></Polygon>"
                                "</Placemark></Document></kml>\n")
    feats = []
    centres = rng.uniform(-0.9 * h, 0.9 * h, (n_buildings, 2))
    for i, (cx, cy) in enumerate(centres):
        w, l, a = rng.uniform(6, 25), rng.uniform(6, 25), rng.uniform(0, np.pi)
        c, s = np.cos(a), np.sin(a)
        pts = np.array([[-w, -l], [w, -l], [w, l], [-w, l], [-w, -l]]) / 2 @ np.array([[c, -s], [s, c]]).T + [cx, cy]
        blat, blon = frame.to_geodetic(pts[:, 0], pts[:, 1])
        tags = {"building": "yes"}
        r = rng.random()
        if r < 0.02:
            tags["height"] = f"{rng.integers(70, 120)} m"
        elif r < 0.5:
            tags["height"] = str(int(rng.integers(4, 20)))
        elif r < 0.8:
            tags["building:levels"] = str(int(rng.integers(1, 5)))
        feats.append({"type": "Feature", "id": f"way/{i}", "properties": {"@id": f"way/{i}", **tags},
                      "geometry": {"type": "Polygon", "coordinates": [np.column_stack([blon, blat]).tolist()]}})
    (d / "buildings.geojson").write_text(json.dumps({"type": "FeatureCollection", "generator": "overpass-turbo",
                                                     "features": feats}))
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32755", always_xy=True)
    e0, n0 = to_utm.transform(*frame.to_geodetic(-h * 1.05, h * 1.05)[::-1])
    px = side_m * 1.1 / raster_px
    yy, xx = np.mgrid[0:raster_px, 0:raster_px] / raster_px
    vals = (np.exp(-((xx - 0.6) ** 2 + (yy - 0.4) ** 2) / 0.02) + 0.2 * np.exp(-((xx - 0.2) ** 2 + (yy - 0.7) ** 2)
                                                                             / 0.05)).astype(np.float32)
    vals[:50, :] = -9999.0
    with rasterio.open(d / "prior.tif", "w", driver="GTiff", width=raster_px, height=raster_px, count=1,
                       dtype="float32", crs="EPSG:32755", transform=from_origin(e0, n0, px, px), nodata=-9999.0,
                       tiled=True, compress="deflate") as dst:
        dst.write(vals, 1)
    lkp = frame.to_geodetic(0.1 * h, -0.1 * h)
    base = frame.to_geodetic(-h * 0.5, -h * 1.1)
    return {"area": str(d / "area.kml"), "buildings": str(d / "buildings.geojson"), "raster": str(d / "prior.tif"),
            "lkp": f"{float(lkp[0]):.6f},{float(lkp[1]):.6f}", "launch": f"{float(base[0]):.6f},{float(base[1]):.6f}"}


def _child(code: list[str]) -> tuple[float, float, str]:
    """Run a child process; (wall seconds, peak RSS MiB of the children so far, stdout+stderr)."""
    t0 = time.perf_counter()
    proc = subprocess.run(code, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(proc.stdout + proc.stderr)
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return wall, peak, proc.stdout + proc.stderr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--buildings", type=int, default=5000)
    ap.add_argument("--raster", type=int, default=3000, help="raster side in pixels")
    ap.add_argument("--side-km", type=float, default=10.0)
    ap.add_argument("--cell", type=float, default=50.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        t0 = time.perf_counter()
        f = write_inputs(d, args.side_km * 1000.0, args.buildings, args.raster)
        print(f"inputs written in {time.perf_counter() - t0:.1f} s: {args.side_km:g} km area, {args.buildings} "
              f"buildings ({(d / 'buildings.geojson').stat().st_size / 1e6:.1f} MB), {args.raster}x{args.raster} "
              f"GeoTIFF ({(d / 'prior.tif').stat().st_size / 1e6:.1f} MB)")
        peer = ("import json, rasterio, sys; json.load(open(sys.argv[1])); "
                "rasterio.open(sys.argv[2]).read(1, masked=True)")
        peer_s, _, _ = _child([sys.executable, "-c", peer, f["buildings"], f["raster"]])
        cmd = [sys.executable, "-m", "missionplan", "import", str(d / "big.toml"), "--area", f["area"],
               "--cell-size", str(args.cell), "--vehicles", "4", "--endurance", "40min",
               "--prior-raster", f["raster"], "--weight", "0.6", "--prior-point", f["lkp"],
               "--rings", "0.8,2,3.5,6km", "--weight", "0.4", "--buildings", f["buildings"], "--launch", f["launch"]]
        wall, peak, out = _child(cmd)
        print(out.strip())
        print(f"\nmissionplan import: {wall:.2f} s wall, peak RSS {peak:.0f} MiB "
              f"(targets: < 10 s, < 2048 MiB) -> {'OK' if wall < 10 and peak < 2048 else 'OVER'}")
        print(f"reading the inputs alone (json.load + rasterio read): {peer_s:.2f} s; import / reading = "
              f"{wall / peer_s:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
