"""Matplotlib figures (headless Agg backend; files written atomically via ``fileio.atomic_savefig``).

- :func:`plot_plan`: a figure like the paper's Fig. 5: the target map with the
  GMM subregion ellipses (Eq. 24), no-fly (X^R) and low-building (X^D)
  cells, each UAV's path with start and end; beside it the payoff versus
  time (Eq. 8) of each UAV and of the group, and the ideal curve (Eq. 10).
  A scenario with an ``[area] boundary`` (a real search) is drawn by
- :func:`plot_geo_plan` instead: the same panels on the real map, in longitude and latitude:
  the prior inside the area's polygon, building footprints, no-fly zones, launch and landing
  points and the paths.

Other modules add their figures here as functions ``plot_*(..., path)``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _mpl():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def ideal_curve(grid, steps: int, n_vehicles: int) -> np.ndarray:
    """Ideal payoff after each step t = 1..T (Eq. 10 with t in place of T)."""
    from missionplan.objective import payoff_model

    if grid.single_cell_looks:
        _, vals = payoff_model._top_increments_single(grid, steps * n_vehicles)
    else:
        _, vals = payoff_model._greedy_looks(grid, steps * n_vehicles)
    vals = np.concatenate([vals, np.zeros(steps * n_vehicles - len(vals))])
    return np.cumsum(vals.reshape(steps, n_vehicles).sum(1))


def plot_plan(plan, grid, path: str | Path, title: str | None = None) -> Path:
    """Write the Fig. 5-like figure of ``plan`` on ``grid`` to ``path`` (PNG); in lat/lon for a real area."""
    from matplotlib.patches import Ellipse

    if grid.scenario is not None and grid.scenario.area.boundary is not None:
        return plot_geo_plan(plan, grid, path, title)

    from missionplan.core.fileio import atomic_savefig

    plt = _mpl()
    cs = grid.cell_size_m
    lx, ly = grid.shape
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5.8), gridspec_kw={"width_ratios": [1.15, 1]})
    ext = [0, lx * cs, 0, ly * cs]
    im = ax.imshow(grid.prob.T, origin="lower", extent=ext, cmap="Greens", interpolation="nearest")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02, label="p(m)")
    over = np.zeros((ly, lx, 4))
    over[grid.nofly.T] = (0.1, 0.1, 0.1, 0.9)
    over[grid.low.T] = (0.55, 0.55, 0.55, 0.6)
    ax.imshow(over, origin="lower", extent=ext, interpolation="nearest")
    for s in plan.extra.get("subregions", []) or []:
        a, b = s["semi_axes_m"]
        ax.add_patch(Ellipse(s["mean_m"], 2 * a, 2 * b, angle=s["angle_deg"], fill=False, ls="--",
                             lw=1.2, color="tab:purple"))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    paths = [vp.cells for vp in plan.vehicles]
    for j, vp in enumerate(plan.vehicles):
        col = colors[j % len(colors)]
        xy = (np.asarray(vp.cells) + 0.5) * cs
        ax.plot(xy[:, 0], xy[:, 1], "-" if plan.flyable else ".", color=col, lw=1.2, ms=3, label=f"UAV {vp.id}")
        ax.plot(*xy[0], "o", color=col, mec="k", ms=7)
        ax.plot(*xy[-1], "s", color=col, mec="k", ms=7)
    ax.set_xlim(0, lx * cs)
    ax.set_ylim(0, ly * cs)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    ax.set_title(title or f"{plan.scenario}: {plan.method}, T = {plan.steps}")

    _payoff_panel(bx, plan, grid, paths, colors)
    fig.tight_layout()
    try:
        return atomic_savefig(fig, path)
    finally:
        plt.close(fig)


def _payoff_panel(bx, plan, grid, paths, colors) -> None:
    """Payoff versus time of each UAV and of the group, and the ideal curve (Eq. 8, 10)."""
    from missionplan.objective import payoff_model

    group, per = payoff_model.payoff_curves(grid, paths)
    t = np.arange(1, plan.steps + 1)
    for j, vp in enumerate(plan.vehicles):
        bx.plot(t, per[j], color=colors[j % len(colors)], lw=1, label=f"UAV {vp.id}")
    bx.plot(t, group, color="k", lw=1.8, label=f"group ({plan.payoff:.3f})")
    bx.plot(t, ideal_curve(grid, plan.steps, len(plan.vehicles)), color="tab:red", lw=3, alpha=0.5,
            label=f"ideal ({plan.ideal_payoff:.3f})")
    bx.set_xlabel("time step t")
    bx.set_ylabel("payoff P(t)")
    bx.set_title(f"efficiency {plan.efficiency * 100:.1f} %")
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8)


def plot_geo_plan(plan, grid, path: str | Path, title: str | None = None) -> Path:
    """The plan on the real map (module doc): longitude/latitude axes, prior, buildings, zones, paths."""
    from matplotlib.patches import Polygon as MplPolygon

    from missionplan.core.fileio import atomic_savefig
    from missionplan.world.geodesy import LocalFrame

    plt = _mpl()
    sc = grid.scenario
    frame = LocalFrame(sc.area.origin)
    cs = grid.cell_size_m
    lx, ly = grid.shape

    def ll(xy):
        lat, lon = frame.to_geodetic(np.asarray(xy)[..., 0], np.asarray(xy)[..., 1])
        return np.stack([lon, lat], axis=-1)

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13.5, 6.2), gridspec_kw={"width_ratios": [1.25, 1]})
    cx, cy = np.meshgrid(np.arange(lx + 1) * cs, np.arange(ly + 1) * cs, indexing="ij")
    corners = ll(np.stack([cx, cy], axis=-1))
    prob = np.ma.masked_where(~sc.area.mask if sc.area.mask is not None else np.zeros(grid.shape, bool), grid.prob)
    im = ax.pcolormesh(corners[..., 0], corners[..., 1], prob, cmap="Greens", shading="flat")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02, label="p(m), prior")
    for ring in sc.area.boundary:
        ax.add_patch(MplPolygon(np.asarray(ring), closed=True, fill=False, ec="tab:green", lw=1.8,
                                label="search area" if ring is sc.area.boundary[0] else None))
    for b in sc.buildings:
        tall = sc.tall(b)
        ax.add_patch(MplPolygon(ll(b.polygon_m()), closed=True, fc="0.1" if tall else "0.55", ec="none",
                                alpha=0.9 if tall else 0.7))
    for z in sc.nofly:
        blocks = z.blocks(sc.flight.altitude_m)
        ax.add_patch(MplPolygon(ll(z.polygon_m()), closed=True, fc="tab:red" if blocks else "none", alpha=0.35,
                                ec="tab:red", hatch=None if blocks else "//"))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, vp in enumerate(plan.vehicles):
        col = colors[j % len(colors)]
        xy = ll((np.asarray(vp.cells) + 0.5) * cs)
        ax.plot(xy[:, 0], xy[:, 1], "-", color=col, lw=1.1, label=f"UAV {vp.id}")
        ax.plot(*xy[0], "o", color=col, mec="k", ms=7)
        ax.plot(*xy[-1], "s", color=col, mec="k", ms=7)
    for spec in sc.vehicles:
        for point, marker in ((spec.launch, "^"), (spec.land, "v")):
            if point is not None:
                ax.plot(point[1], point[0], marker, color="tab:orange", mec="k", ms=9)
    lat0 = sc.area.origin.lat
    ax.set_aspect(1.0 / np.cos(np.radians(lat0)))
    ax.autoscale_view()
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.ticklabel_format(useOffset=False)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    ax.set_title(title or f"{plan.scenario}: {plan.method}, T = {plan.steps}; buildings grey (no-fly black)")
    _payoff_panel(bx, plan, grid, [vp.cells for vp in plan.vehicles], colors)
    fig.tight_layout()
    try:
        return atomic_savefig(fig, path)
    finally:
        plt.close(fig)
