"""Figures of a comparison study (paper Sect. 4.2-4.4: Fig. 8, 9, 11, 12) from study records.

Every function takes :class:`missionplan.study.Record` objects and returns a
matplotlib :class:`~matplotlib.figure.Figure` (no pyplot state, so it is safe
in workers and tests); save it with :func:`missionplan.core.fileio.atomic_savefig`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from missionplan.study.records import SWEEP_BASE, SWEEP_FOV, SWEEP_GS, Record, method_order, summarise

IDEAL = "ideal"


METHOD_COLOURS = {"gmm-rhc": "tab:red", "rhc": "tab:blue", "voronoi-rhc": "tab:green",
                  "hill-climbing": "tab:orange", "zamboni": "tab:purple", "random": "tab:brown",
                  "best": "tab:pink", IDEAL: "black"}
"""One fixed colour per method in every figure."""


def _colours(methods: Sequence[str]) -> dict[str, str]:
    spare = ["tab:olive", "tab:cyan", "tab:gray", "gold", "navy", "teal"]
    out = dict(METHOD_COLOURS)
    for m in methods:
        if m not in out:
            out[m] = spare[len([k for k in out if k not in METHOD_COLOURS]) % len(spare)]
    return out


def _ordered(records: Sequence[Record]) -> list[str]:
    order = method_order(summarise(records))
    rest = sorted({r.method for r in records} - set(order))
    return order + rest


def payoff_versus_time(records: Sequence[Record], steps: int, scenario: str | None = None,
                       title: str | None = None) -> Figure:
    """Fig. 11: the group's payoff P_M^t (Eq. 8) versus t, one curve per method, ideal as a
    thick line; for one scenario, or averaged over all scenarios when ``scenario`` is None."""
    recs = [r for r in records if r.sweep == SWEEP_BASE and r.steps == steps and r.ok and r.curve
            and (scenario is None or r.scenario == scenario)]
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    methods = _ordered(records)
    col = _colours(methods)
    t = np.arange(1, steps + 1)
    tests = sorted({r.test for r in recs})
    for m in methods:
        curves = [np.asarray(r.curve) for r in recs if r.method == m]
        if not curves or m == IDEAL:
            continue
        ax.plot(t, np.mean(curves, axis=0), color=col[m], lw=1.4, label=m)
    ideal = [np.asarray(r.curve) for r in recs if r.method == IDEAL]
    if not ideal:  # fall back on the ideal curve every record carries
        by_test = {r.test: np.asarray(r.ideal_curve) for r in recs if r.ideal_curve}
        ideal = list(by_test.values())
    if ideal:
        ax.plot(t, np.mean(ideal, axis=0), color="black", lw=3.0, label="ideal", zorder=0)
    ax.set_xlabel("time step t")
    ax.set_ylabel("cumulative detection probability $P_M^t$")
    where = scenario if scenario is not None else f"mean over {len(tests)} scenario(s)"
    ax.set_title(title or f"Payoff versus time, T = {steps} ({where})")
    ax.grid(alpha=0.3)
    ax.set_xlim(1, steps)
    ax.set_ylim(bottom=0)
    ax.legend(loc="lower right", fontsize=8)
    return fig


def efficiency_per_test(records: Sequence[Record], steps: Sequence[int] | None = None) -> Figure:
    """Fig. 12: efficiency P/P_ideal of every method in every test (scenario), one panel per T."""
    base = [r for r in records if r.sweep == SWEEP_BASE and r.ok]
    steps = sorted({r.steps for r in base}) if steps is None else list(steps)
    methods = [m for m in _ordered(records) if m != IDEAL]
    col = _colours(_ordered(records))
    cols = min(2, max(1, len(steps)))
    rows = int(np.ceil(len(steps) / cols)) or 1
    fig = Figure(figsize=(6 * cols, 3.6 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    number = {t: k + 1 for k, t in enumerate(sorted({r.test for r in base}))}  # tests 1..n of this set
    for ax, T in zip(axes, steps):
        for m in methods:
            pts = sorted((number[r.test], r.efficiency) for r in base if r.steps == T and r.method == m)
            if pts:
                x, y = np.array(pts).T
                ax.plot(x, 100 * y, marker="o", ms=3, lw=1, color=col[m], label=m)
        ax.set_title(f"T = {T}")
        ax.set_xlabel("test")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel("efficiency (%)")
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
    for ax in axes[len(steps):]:
        ax.set_visible(False)
    if steps:
        axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle("Efficiency per test")
    return fig


def sensor_sweep(records: Sequence[Record], sweep: str) -> Figure:
    """Fig. 8 (``sweep="gs"``, detection probability g_s) or Fig. 9 (``"fov"``, look radius R_s):
    payoff versus time for each sensor value (solid) with its ideal (dashed), one panel per
    method, averaged over the scenarios."""
    key, label = {SWEEP_GS: ("detection_probability", "$g_s$"), SWEEP_FOV: ("fov_radius_m", "$R_s$")}[sweep]
    recs = [r for r in records if r.sweep == sweep and r.ok and r.curve]
    methods = [m for m in _ordered(records) if m != IDEAL and any(r.method == m for r in recs)]
    vals = sorted({getattr(r, key) for r in recs}, reverse=(sweep == SWEEP_GS))
    cols = min(3, max(1, len(methods)))
    rows = int(np.ceil(len(methods) / cols)) or 1
    fig = Figure(figsize=(4.5 * cols, 3.6 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    cmap = ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown"]
    for ax, m in zip(axes, methods):
        for j, v in enumerate(vals):
            sel = [r for r in recs if r.method == m and getattr(r, key) == v]
            if not sel:
                continue
            c = cmap[j % len(cmap)]
            t = np.arange(1, len(sel[0].curve) + 1)
            ax.plot(t, np.mean([r.curve for r in sel], axis=0), color=c, lw=1.4, label=f"{label} = {v:g}")
            ax.plot(t, np.mean([r.ideal_curve for r in sel], axis=0), color=c, lw=1, ls="--")
        ax.set_title(m)
        ax.set_xlabel("time step t")
        ax.set_ylabel("$P_M^t$")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    for ax in axes[len(methods):]:
        ax.set_visible(False)
    name = "detection probability" if sweep == SWEEP_GS else "look radius"
    fig.suptitle(f"Effect of the {name} (solid: plan, dashed: ideal)")
    return fig
