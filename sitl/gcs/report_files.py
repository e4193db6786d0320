"""The flight report's files for the team's own map: flown tracks and what was actually searched.

Beside ``flight-report.json`` (issue 16, Build 2):

- ``flight-tracks.geojson``: per vehicle the flown track (LineString ``[lon, lat, height above
  home]``, with its ``t_s``) and the planned path (cell centres), RFC 7946;
- ``flight-tracks.gpx``: the flown tracks, one ``trk`` per vehicle (CalTopo/SARTopo, Google
  Earth, any map app);
- ``flight-pod.tif``: the achieved probability of detection of every cell, 1 - (1 - g(m))^n(m)
  with n(m) the looks the vehicles took over m along the paths they flew (Eq. 2-5, the planner's
  own look model), as a float32 GeoTIFF in the scenario's local azimuthal-equidistant CRS
  (north-up, one pixel per cell; cells outside the search area are nodata). QGIS and GDAL place
  it on the map as they would any projected raster.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from missionplan.core.fileio import atomic_write_bytes, atomic_write_json
from missionplan.core.scenario import Scenario
from missionplan.export.formats.gpx import track_gpx
from missionplan.objective.payoff_model import look_counts
from missionplan.world.geodesy import LocalFrame
from missionplan.world.grid import Grid

from sitl.gcs.report import FlightReport

TRACKS_GEOJSON = "flight-tracks.geojson"
TRACKS_GPX = "flight-tracks.gpx"
POD_TIFF = "flight-pod.tif"
POD_NODATA = -1.0


def achieved_pod(report: FlightReport, grid: Grid) -> np.ndarray:
    """(Lx, Ly) probability that the looks flown would have detected a target in each cell."""
    cells = [v.path_cells for v in report.vehicles if len(v.path_cells)]
    if not cells:
        return np.zeros(grid.shape)
    n = look_counts(grid, cells).reshape(grid.shape)
    return 1.0 - np.power(1.0 - grid.detect, n)


def tracks_geojson(report: FlightReport, frame: LocalFrame) -> dict:
    """Flown tracks and planned paths as a FeatureCollection ([lon, lat, height above home])."""
    feats = []
    for v in report.vehicles:
        if len(v.track_xy_m):
            lat, lon = frame.to_geodetic(v.track_xy_m[:, 0], v.track_xy_m[:, 1])
            alt = v.track_alt_m if len(v.track_alt_m) == len(lat) else np.zeros(len(lat))
            coords = np.column_stack([np.round(lon, 7), np.round(lat, 7), np.round(alt, 2)]).tolist()
            feats.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                          "properties": {"kind": "flown-track", "vehicle_id": v.vehicle_id, "lost": v.lost,
                                         "t_s": np.round(v.track_t_s, 2).tolist()}})
        lat, lon = frame.to_geodetic(v.planned_xy_m[:, 0], v.planned_xy_m[:, 1])
        feats.append({"type": "Feature",
                      "geometry": {"type": "LineString",
                                   "coordinates": np.column_stack([np.round(lon, 7), np.round(lat, 7)]).tolist()},
                      "properties": {"kind": "planned-path", "vehicle_id": v.vehicle_id}})
    return {"type": "FeatureCollection", "features": feats}


def pod_geotiff(pod: np.ndarray, scenario: Scenario) -> bytes:
    """The PoD grid as GeoTIFF bytes in the local frame's CRS (module doc)."""
    import rasterio
    from rasterio.transform import from_origin

    lx, ly = pod.shape
    cs = scenario.area.cell_size_m
    band = pod.astype(np.float32)
    if scenario.area.mask is not None:
        band = np.where(scenario.area.mask, band, np.float32(POD_NODATA))
    buf = io.BytesIO()
    profile = {"driver": "GTiff", "width": lx, "height": ly, "count": 1, "dtype": "float32",
               "crs": LocalFrame(scenario.area.origin).crs, "transform": from_origin(0.0, ly * cs, cs, cs),
               "nodata": POD_NODATA}
    with rasterio.MemoryFile() as mem:
        with mem.open(**profile) as dst:
            dst.write(np.flipud(band.T), 1)
            dst.set_band_description(1, "achieved probability of detection")
            dst.update_tags(scenario=scenario.name, model="1 - (1 - g)^looks")
        buf.write(mem.read())
    return buf.getvalue()


def write_report_files(report: FlightReport, scenario: Scenario, report_path: str | Path) -> list[Path]:
    """Write the three files beside ``report_path`` (module doc); returns their paths."""
    base = Path(report_path).parent
    frame = LocalFrame(scenario.area.origin)
    grid = Grid.from_scenario(scenario.with_steps(report.steps))
    out = [atomic_write_json(base / TRACKS_GEOJSON, tracks_geojson(report, frame), indent=None)]
    flown = {}
    for v in report.vehicles:
        if len(v.track_xy_m):
            lat, lon = frame.to_geodetic(v.track_xy_m[:, 0], v.track_xy_m[:, 1])
            alt = v.track_alt_m if len(v.track_alt_m) == len(lat) else np.zeros(len(lat))
            flown[v.vehicle_id] = (v.track_t_s.tolist(), lat.tolist(), lon.tolist(),
                                   (np.asarray(alt) + scenario.area.origin.alt_amsl_m).tolist())
    out.append(atomic_write_bytes(base / TRACKS_GPX, track_gpx(f"{report.scenario}: flown", flown).encode("utf-8")))
    out.append(atomic_write_bytes(base / POD_TIFF, pod_geotiff(achieved_pod(report, grid), scenario)))
    return out
