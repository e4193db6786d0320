"""Figures of the flight report (issue 6 part 6, issue 10 part 3): tracks and lateness.

- :func:`plot_tracks`: per vehicle the planned path (cell centres) and the
  flown track over the target map, tall buildings (no-fly) filled, low ones
  outlined, start and end marked;
- :func:`plot_lateness`: lateness versus search time per vehicle, with the
  one-grid-step band of issue 10's target.

Both write PNGs atomically (:func:`missionplan.core.fileio.atomic_savefig`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from missionplan.core.fileio import atomic_savefig
from missionplan.core.scenario import Scenario

from sitl.gcs.report import FlightReport


def _figure(*args, **kwargs):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt, plt.figure(*args, **kwargs)


def plot_tracks(report: FlightReport, scenario: Scenario, path: str | Path) -> Path:
    """Planned versus flown track of every vehicle over the target map (PNG)."""
    plt, fig = _figure(figsize=(7.5, 7.0), dpi=110)
    try:
        ax = fig.add_subplot(1, 1, 1)
        w, h = scenario.area.extent_m
        ax.imshow(scenario.target.T, origin="lower", extent=(0, w, 0, h), cmap="Greys", alpha=0.55)
        for b in scenario.buildings:
            poly = np.vstack([b.polygon_m(), b.polygon_m()[:1]])
            if scenario.tall(b):
                ax.fill(poly[:, 0], poly[:, 1], color="0.25", alpha=0.8, lw=0)
            else:
                ax.plot(poly[:, 0], poly[:, 1], color="0.35", lw=1.0, ls="--")
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for i, v in enumerate(report.vehicles):
            c = colours[i % len(colours)]
            p = v.planned_xy_m
            ax.plot(p[:, 0], p[:, 1], color=c, lw=2.2, alpha=0.35, label=f"UAV {v.vehicle_id} planned")
            if len(v.track_xy_m):
                ax.plot(v.track_xy_m[:, 0], v.track_xy_m[:, 1], color=c, lw=0.9,
                        label=f"UAV {v.vehicle_id} flown" + (" (lost)" if v.lost else ""))
                if v.lost:
                    ax.plot(*v.track_xy_m[-1], marker="x", color=c, ms=10, mew=2)
            ax.plot(*p[0], marker="o", color=c, ms=6)
            ax.plot(*p[-1], marker="s", color=c, ms=6)
        ax.set_xlim(0, w)
        ax.set_ylim(0, h)
        ax.set_aspect("equal")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        s = report.summary()
        ratio = s["payoff_ratio_clock"]
        spread = s["arrival_spread_s"]
        ax.set_title(f"{report.scenario}: flown vs planned ({report.timekeeping})\n"
                     f"payoff on plan clock {s['flown_payoff_clock']} / planned {s['planned_payoff']}"
                     f" ({'-' if ratio is None else f'{ratio:.3f}'}), arrival spread "
                     f"{'-' if spread is None else f'{spread:.1f} s'}", fontsize=9)
        ax.legend(fontsize=7, loc="upper left", ncol=2, framealpha=0.8)
        fig.tight_layout()
        return atomic_savefig(fig, path)
    finally:
        plt.close(fig)


def plot_lateness(report: FlightReport, path: str | Path) -> Path:
    """Lateness (s, > 0 behind the plan) versus search time per vehicle (issue 10 part 3, PNG)."""
    plt, fig = _figure(figsize=(8.0, 4.0), dpi=110)
    try:
        ax = fig.add_subplot(1, 1, 1)
        for v in report.vehicles:
            if len(v.lateness_t_s):
                ax.plot(v.lateness_t_s, v.lateness_s, lw=1.0, label=f"UAV {v.vehicle_id}")
        ax.axhspan(-report.step_s, report.step_s, color="tab:green", alpha=0.08, label="one grid step")
        ax.axhline(0.0, color="0.3", lw=0.6)
        ax.set_xlabel("search time on the plan's clock (s)")
        ax.set_ylabel("lateness (s)")
        ax.set_title(f"{report.scenario}: lateness vs time (time keeping: {report.timekeeping})", fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        return atomic_savefig(fig, path)
    finally:
        plt.close(fig)


def write_report_figures(report: FlightReport, scenario: Scenario, stem: str | Path) -> list[Path]:
    """``STEM-tracks.png`` and ``STEM-lateness.png`` beside the report JSON."""
    stem = Path(stem)
    base = stem.with_suffix("") if stem.suffix == ".json" else stem
    return [plot_tracks(report, scenario, base.with_name(base.name + "-tracks.png")),
            plot_lateness(report, base.with_name(base.name + "-lateness.png"))]
