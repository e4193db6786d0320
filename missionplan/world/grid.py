"""The rasterised world the planners work on (spec: scenario-and-plan.md; paper Sect. 2.1, Eq. 1-3).

A :class:`Grid` is built once per scenario by :meth:`Grid.from_scenario` and is
plain read-only data afterwards:

- ``prob``    p(m), shape (Lx, Ly), sums to 1 (Eq. 1);
- ``detect``  g(m): 0 on building cells (X^R and X^D), g_s elsewhere (Eq. 2);
- ``nofly``   X^R, cells whose centre lies inside a building with h >= H;
- ``low``     X^D, cells inside a lower building (flyable, but g = 0);
- ``footprints`` (n, F) flat indices of the cells one look from each cell
  covers (Eq. 3): centres strictly within R_s of the vehicle's cell centre and
  visible (the straight line from the vehicle at altitude H to the cell centre
  on the ground meets no building taller than the line there), padded with the
  sentinel ``n``. Cells with g = 0 are left out (a look there gains nothing).
  Precomputed once per cell; with R_s <= one cell it is just the cell itself.
- ``vehicles`` a tuple of :class:`Vehicle` (start/end cells, allowed first
  headings), in scenario order.
- ``move_ok`` (8, Lx, Ly): whether the move along heading h from a cell is
  admissible: it stays in the grid, lands on a flyable cell, and the straight
  flight between the two cell centres meets no tall building. The contract
  only tests cell centres (Eq. 15); a diagonal between two free cells can
  still clip a building's corner, which a flown mission would hit, so the
  planners forbid such moves (an addition to the paper). ``move_bits`` packs
  the 8 headings as the bits of one uint8 per cell.

Flat index of cell ``[ix, iy]`` is ``ix * Ly + iy`` (C order of the (Lx, Ly)
arrays). Every per-cell array the planners use is flat (length n), with a
trailing zero entry at index n where a sentinel is needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import shapely
from scipy import ndimage

from missionplan.core.errors import ScenarioError
from missionplan.core.plan import HEADINGS_DEG, MOVES
from missionplan.core.scenario import Building, Scenario
from missionplan.world.geometry import PolygonFootprints, area_polygon_m

VISIBILITY_SAMPLES_PER_CELL = 4
"""Points sampled along a line of sight per cell length (visibility test of Eq. 3)."""


@dataclass(frozen=True)
class Vehicle:
    """One UAV as the planners see it (scenario ``[[vehicles]]`` rasterised).

    ``first_headings`` are the heading indices (0 = east, CCW, see
    ``plan.MOVES``) the first move may take: all 8 without a start heading,
    else those within 45 deg of it (spec: start_heading_deg).
    """

    index: int
    id: int
    start: tuple[int, int]
    end: tuple[int, int] | None
    start_heading_deg: float | None
    first_headings: tuple[int, ...]


@dataclass(frozen=True)
class Grid:
    """Rasterised scenario: p, g, X^R, X^D, look footprints, vehicles (Eq. 1-3)."""

    shape: tuple[int, int]
    cell_size_m: float
    altitude_m: float
    detection_probability: float
    prob: np.ndarray = field(repr=False)
    detect: np.ndarray = field(repr=False)
    nofly: np.ndarray = field(repr=False)
    low: np.ndarray = field(repr=False)
    footprint_offsets: np.ndarray = field(repr=False)
    footprints: np.ndarray = field(repr=False)
    vehicles: tuple[Vehicle, ...] = ()
    scenario: Scenario | None = field(default=None, repr=False, compare=False)
    move_ok: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.move_ok is None:
            sc = self.scenario
            object.__setattr__(self, "move_ok", move_mask(self.nofly, self.cell_size_m, sc.buildings if sc else (),
                                                          self.altitude_m, sc.blocking_nofly() if sc else (),
                                                          area_polygon_m(sc.area) if sc else None))
        self.move_ok.setflags(write=False)
        bits = np.zeros(self.shape, dtype=np.uint8)
        for h in range(8):
            bits |= np.where(self.move_ok[h], np.uint8(1 << h), np.uint8(0))
        bits.setflags(write=False)
        object.__setattr__(self, "move_bits", bits)
        flat = self.move_ok.reshape(8, -1)
        object.__setattr__(self, "move_ok_flat", np.concatenate([flat, np.zeros((8, 1), dtype=bool)], axis=1))

    # ------------------------------------------------------------ derived views
    @property
    def n(self) -> int:
        """Number of cells Lx * Ly."""
        return self.shape[0] * self.shape[1]

    @property
    def free(self) -> np.ndarray:
        """Flyable cells (not X^R), shape (Lx, Ly)."""
        return ~self.nofly

    @property
    def single_cell_looks(self) -> bool:
        """True when every look covers only the vehicle's own cell (R_s <= cell size)."""
        return self.footprints.shape[1] == 1

    @property
    def p_flat(self) -> np.ndarray:
        """p(m) flat, length n + 1 (sentinel 0)."""
        return np.append(self.prob.ravel(), 0.0)

    @property
    def g_flat(self) -> np.ndarray:
        """g(m) flat, length n + 1 (sentinel 0)."""
        return np.append(self.detect.ravel(), 0.0)

    @property
    def start_cells(self) -> np.ndarray:
        """Start cells (N_u, 2)."""
        return np.array([v.start for v in self.vehicles], dtype=np.int64).reshape(-1, 2)

    def flat(self, cells: np.ndarray) -> np.ndarray:
        """Flat index of cells ``[..., 2]``."""
        cells = np.asarray(cells, dtype=np.int64)
        return cells[..., 0] * self.shape[1] + cells[..., 1]

    def unflat(self, idx: np.ndarray) -> np.ndarray:
        """Cells ``[..., 2]`` of flat indices."""
        idx = np.asarray(idx, dtype=np.int64)
        return np.stack([idx // self.shape[1], idx % self.shape[1]], axis=-1)

    def inside(self, cells: np.ndarray) -> np.ndarray:
        """Whether cells ``[..., 2]`` lie in the grid."""
        cells = np.asarray(cells)
        return (cells[..., 0] >= 0) & (cells[..., 0] < self.shape[0]) & \
               (cells[..., 1] >= 0) & (cells[..., 1] < self.shape[1])

    # ------------------------------------------------------------ construction
    @classmethod
    def from_scenario(cls, scenario: Scenario) -> "Grid":
        """Rasterise a scenario (spec: "A grid cell is occupied ..."; Eq. 1-3).

        Raises :class:`ScenarioError` naming the field when two vehicles share
        an end cell (Eq. 14 at t = T cannot hold).
        """
        lx, ly = scenario.area.cells
        cs = scenario.area.cell_size_m
        H = scenario.flight.altitude_m
        gs = scenario.sensor.detection_probability
        ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
        cx, cy = (ix + 0.5) * cs, (iy + 0.5) * cs
        nofly = np.zeros((lx, ly), dtype=bool)
        low = np.zeros((lx, ly), dtype=bool)
        for b in scenario.buildings:
            if b.shape == "polygon":
                continue
            inside = b.contains(cx, cy)
            if scenario.tall(b):
                nofly |= inside
            else:
                low |= inside
        polygons = [b for b in scenario.buildings if b.shape == "polygon"]
        if polygons:
            tall_p, low_p = PolygonFootprints(polygons, cs, (lx, ly)).occupancy(cx, cy, H)
            nofly |= tall_p
            low |= low_p
        low &= ~nofly
        outside = np.zeros((lx, ly), dtype=bool) if scenario.area.mask is None else ~scenario.area.mask
        detect = np.where(nofly | low | outside, 0.0, gs)
        for z in scenario.blocking_nofly():  # airspace: not flown, but its ground can be seen from outside
            nofly |= z.contains(cx, cy)
        nofly |= outside
        prob = np.asarray(scenario.target, dtype=float)

        offsets = footprint_offsets(scenario.sensor.fov_radius_m, cs)
        fps = _footprints(scenario, offsets, detect)

        vehicles = []
        ends: dict[tuple[int, int], int] = {}
        for i, v in enumerate(scenario.vehicles):
            start = scenario.area.cell_of(v.start_m)
            end = None if v.end_m is None else scenario.area.cell_of(v.end_m)
            if end is not None:
                if end in ends:
                    raise ScenarioError(scenario.path, f"vehicles[{i}].end_m",
                                        f"same end cell {list(end)} as vehicles[{ends[end]}] (Eq. 14 at t = T)")
                ends[end] = i
            vehicles.append(Vehicle(i, v.id, start, end, v.start_heading_deg, first_headings(v.start_heading_deg)))

        for arr in (prob, detect, nofly, low, offsets, fps):
            arr.setflags(write=False)
        return cls((lx, ly), cs, H, gs, prob, detect, nofly, low, offsets, fps, tuple(vehicles), scenario)


def move_mask(nofly: np.ndarray, cell_size_m: float, buildings=(), altitude_m: float = math.inf, zones=(),
              area_polygon=None) -> np.ndarray:
    """(8, Lx, Ly) admissible moves: in the grid, onto a free cell, clear of every tall building and
    blocking no-fly zone (exact tests), and, with an area polygon (local metres), inside it all along."""
    lx, ly = nofly.shape
    ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
    ok = np.zeros((8, lx, ly), dtype=bool)
    tall = [b for b in buildings if b.height_m >= altitude_m]
    x0, y0 = (ix + 0.5) * cell_size_m, (iy + 0.5) * cell_size_m
    # only moves starting within reach of a building can meet it: test those cells (same result)
    boxes = []
    for b in [b for b in tall if b.shape != "polygon"] + list(zones):
        if isinstance(b, Building):
            r = (b.radius_m if b.shape == "cylinder" else 0.5 * math.hypot(*b.size_m)) + 1.5 * cell_size_m
            xa, xb, ya, yb = b.center_m[0] - r, b.center_m[0] + r, b.center_m[1] - r, b.center_m[1] + r
        else:
            r = 1.5 * cell_size_m
            xa, ya, xb, yb = b.bounds_m
            xa, xb, ya, yb = xa - r, xb + r, ya - r, yb + r
        bx = (max(0, int(math.floor(xa / cell_size_m))), min(lx, int(math.ceil(xb / cell_size_m)) + 1))
        by = (max(0, int(math.floor(ya / cell_size_m))), min(ly, int(math.ceil(yb / cell_size_m)) + 1))
        boxes.append((b, slice(*bx), slice(*by)))
    polygons = [b for b in tall if b.shape == "polygon"]
    index = PolygonFootprints(polygons, cell_size_m, (lx, ly)) if polygons else None
    near = ndimage.binary_dilation(index.near_, iterations=2) if index else None
    edge = _near_edge(area_polygon, x0, y0, cell_size_m) if area_polygon is not None else None
    for h, (dx, dy) in enumerate(MOVES):
        x2, y2 = ix + dx, iy + dy
        inside = (x2 >= 0) & (x2 < lx) & (y2 >= 0) & (y2 < ly)
        m = inside & ~nofly & ~nofly[np.clip(x2, 0, lx - 1), np.clip(y2, 0, ly - 1)]
        for b, sx, sy in boxes:
            if sx.start >= sx.stop or sy.start >= sy.stop:
                continue
            a0, b0 = x0[sx, sy], y0[sx, sy]
            m[sx, sy] &= ~b.segment_hits(a0, b0, a0 + dx * cell_size_m, b0 + dy * cell_size_m)
        for region, test in ((near, lambda *seg: index.segments_hit(*seg, np.arange(len(polygons)))),
                             (edge, lambda *seg: ~_inside_all_along(area_polygon, *seg))):
            if region is None:
                continue
            sel = region & m
            a0, b0 = x0[sel], y0[sel]
            m[sel] &= ~test(a0, b0, a0 + dx * cell_size_m, b0 + dy * cell_size_m)
        ok[h] = m
    return ok


def _near_edge(area_polygon, x0: np.ndarray, y0: np.ndarray, cell_size_m: float) -> np.ndarray:
    """Cells whose centre lies within 1.5 cells of the area's edge (only their moves can leave the area)."""
    d = shapely.distance(area_polygon.boundary, shapely.points(x0.ravel(), y0.ravel())).reshape(x0.shape)
    return d <= 1.5 * cell_size_m


def _inside_all_along(area_polygon, x0, y0, x1, y1) -> np.ndarray:
    """Whether each straight segment lies inside the area polygon all along (boundary counts)."""
    if np.size(x0) == 0:
        return np.zeros(0, dtype=bool)
    coords = np.stack([np.stack([x0, y0], -1), np.stack([x1, y1], -1)], -2)
    return shapely.covers(area_polygon, shapely.linestrings(coords))


def first_headings(start_heading_deg: float | None) -> tuple[int, ...]:
    """Heading indices within 45 deg of the start heading (all 8 without one)."""
    if start_heading_deg is None:
        return tuple(range(8))
    diff = np.abs((HEADINGS_DEG - float(start_heading_deg) + 180.0) % 360.0 - 180.0)
    return tuple(int(h) for h in np.flatnonzero(diff <= 45.0 + 1e-9))


def footprint_offsets(fov_radius_m: float, cell_size_m: float) -> np.ndarray:
    """Cell offsets (F, 2) whose centres lie strictly within R_s (Eq. 3); (0, 0) first."""
    r = int(math.ceil(fov_radius_m / cell_size_m)) + 1
    dx, dy = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    d2 = (dx * dx + dy * dy) * cell_size_m * cell_size_m
    keep = d2 < fov_radius_m * fov_radius_m
    off = np.column_stack([dx[keep], dy[keep]])
    order = np.lexsort((off[:, 1], off[:, 0], (off ** 2).sum(1)))
    return off[order].astype(np.int64)


def _footprints(scenario: Scenario, offsets: np.ndarray, detect: np.ndarray) -> np.ndarray:
    """Per-cell look coverage (n, F) with sentinel n: in grid, g > 0, visible (Eq. 3)."""
    lx, ly = scenario.area.cells
    n = lx * ly
    cs = scenario.area.cell_size_m
    H = scenario.flight.altitude_m
    ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
    src = np.column_stack([ix.ravel(), iy.ravel()])                      # (n, 2)
    tgt = src[:, None, :] + offsets[None, :, :]                         # (n, F, 2)
    ok = (tgt[..., 0] >= 0) & (tgt[..., 0] < lx) & (tgt[..., 1] >= 0) & (tgt[..., 1] < ly)
    tx, ty = np.clip(tgt[..., 0], 0, lx - 1), np.clip(tgt[..., 1], 0, ly - 1)
    ok &= detect[tx, ty] > 0
    flat = np.where(ok, tx * ly + ty, n)
    if len(offsets) > 1 and scenario.buildings:
        others = [b for b in scenario.buildings if b.shape != "polygon"]
        poly = [b for b in scenario.buildings if b.shape == "polygon"]
        polygons = PolygonFootprints(poly, cs, (lx, ly)) if poly else None
        vis = np.ones(flat.shape, dtype=bool)
        for f in range(1, len(offsets)):
            dist_cells = float(np.hypot(*offsets[f]))
            ns = max(2, int(math.ceil(dist_cells * VISIBILITY_SAMPLES_PER_CELL)) + 1)
            s = np.arange(ns) / ns                                       # s in [0, 1): UAV ... just before ground
            rows = np.flatnonzero(ok[:, f])
            if rows.size == 0:
                continue
            x0 = (src[rows, 0] + 0.5) * cs
            y0 = (src[rows, 1] + 0.5) * cs
            x = x0[:, None] + s[None, :] * offsets[f, 0] * cs
            y = y0[:, None] + s[None, :] * offsets[f, 1] * cs
            z = H * (1.0 - s)[None, :]
            blocked = np.zeros(rows.size, dtype=bool)
            for b in others:
                blocked |= (b.contains(x, y) & (z < b.height_m)).any(axis=1)
            if polygons is not None:
                blocked |= polygons.occluded(x, y, np.broadcast_to(z, x.shape)).any(axis=1)
            vis[rows, f] = ~blocked
        flat = np.where(vis, flat, n)
    return flat.astype(np.int64)
