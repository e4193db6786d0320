"""A study's data: runs, their records, and the summary tables (paper Table 2, Sect. 4.3-4.4).

A *run* is one (scenario, method, T, sensor) tuple (:class:`Run`); it yields a plain
:class:`Record`. :func:`summarise` aggregates records into the rows of a Table-2-like table
(efficiency and runtime per method and T, mean and spread over scenarios), written by
:func:`table_markdown` / :func:`table_csv`; :mod:`missionplan.study.compare` executes the runs and
:mod:`missionplan.study.figures` draws them.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from missionplan.core.scenario import Scenario


SWEEP_BASE, SWEEP_GS, SWEEP_FOV = "base", "gs", "fov"
"""Which part of a study a run belongs to: the method comparison, or a sensor sweep (Sect. 4.2)."""


SUMMARY_FIELDS = ("sweep", "method", "steps", "detection_probability", "fov_radius_m", "n", "failed",
                  "efficiency_mean", "efficiency_std", "efficiency_min", "efficiency_max",
                  "payoff_mean", "runtime_mean_s", "runtime_std_s")
"""Columns of the summary CSV (one row per sweep, method, T and sensor)."""


@dataclass(frozen=True)
class Run:
    """One planner run: ``scenario`` (with its own T and sensor replaced by ``steps``,
    ``detection_probability``, ``fov_radius_m``), ``method`` and ``seed``; ``test`` numbers the
    scenario within the study and ``sweep`` names the part of the study it belongs to."""

    scenario: Scenario = field(repr=False)
    method: str
    steps: int
    detection_probability: float
    fov_radius_m: float
    seed: int
    test: int = 0
    sweep: str = SWEEP_BASE


@dataclass(frozen=True)
class Record:
    """The result of one :class:`Run` as plain data (spec: Plan fields, plus the curves).

    ``curve`` is the group's payoff P_M^t (Eq. 8) at t = 1..T, ``ideal_curve`` the ideal
    paths' (Eq. 10) over the same steps; ``error`` is set (and the numbers are NaN) when
    the run failed.
    """

    sweep: str
    test: int
    scenario: str
    method: str
    steps: int
    detection_probability: float
    fov_radius_m: float
    seed: int
    payoff: float
    ideal_payoff: float
    efficiency: float
    runtime_s: float
    flyable: bool = True
    error: str | None = None
    curve: tuple[float, ...] = field(default=(), repr=False)
    ideal_curve: tuple[float, ...] = field(default=(), repr=False)

    def as_dict(self, curves: bool = False) -> dict[str, Any]:
        """The record as a plain dict (without the curves unless asked)."""
        d = asdict(self)
        if not curves:
            d.pop("curve")
            d.pop("ideal_curve")
        return d

    @property
    def ok(self) -> bool:
        return self.error is None


def failed_record(run: Run, error: str) -> Record:
    """The record of a run that could not be executed (NaN numbers, ``error`` set)."""
    nan = float("nan")
    return Record(sweep=run.sweep, test=run.test, scenario=run.scenario.name, method=run.method, steps=run.steps,
                  detection_probability=run.detection_probability, fov_radius_m=run.fov_radius_m, seed=run.seed,
                  payoff=nan, ideal_payoff=nan, efficiency=nan, runtime_s=nan, error=error)


def summarise(records: Iterable[Record]) -> list[dict[str, Any]]:
    """Rows of the Table-2-like summary: per (sweep, method, T, g_s, R_s), the number of runs
    and failures, efficiency mean / std / min / max, mean payoff, runtime mean / std."""
    groups: dict[tuple, list[Record]] = {}
    for r in records:
        groups.setdefault((r.sweep, r.method, r.steps, r.detection_probability, r.fov_radius_m), []).append(r)
    rows = []
    for (sweep, method, steps, gs, fov), rs in groups.items():
        ok = [r for r in rs if r.ok]
        eff = np.array([r.efficiency for r in ok], dtype=float)
        rt = np.array([r.runtime_s for r in ok], dtype=float)
        pay = np.array([r.payoff for r in ok], dtype=float)

        def stat(a: np.ndarray, f: Callable) -> float:
            return float(f(a)) if len(a) else float("nan")

        rows.append(dict(sweep=sweep, method=method, steps=steps, detection_probability=gs, fov_radius_m=fov,
                         n=len(ok), failed=len(rs) - len(ok),
                         efficiency_mean=stat(eff, np.mean), efficiency_std=stat(eff, np.std),
                         efficiency_min=stat(eff, np.min), efficiency_max=stat(eff, np.max),
                         payoff_mean=stat(pay, np.mean),
                         runtime_mean_s=stat(rt, np.mean), runtime_std_s=stat(rt, np.std)))
    return rows


def method_order(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Methods ordered as in Table 2: by mean efficiency over all T of the base study (or over
    the sweeps when there is no base study), best first (``ideal`` last, it is the bound)."""
    by: dict[str, list[float]] = {}
    use = [r for r in rows if r["sweep"] == SWEEP_BASE] or list(rows)  # sweeps only: rank on them
    for r in use:
        by.setdefault(r["method"], []).append(r["efficiency_mean"])
    score = {m: (m == "ideal", -np.nanmean(v) if np.any(np.isfinite(v)) else math.inf) for m, v in by.items()}
    return sorted(score, key=lambda m: score[m])


def _pct(mean: float, std: float) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{100 * mean:.1f} ± {100 * std:.1f}"


def _secs(mean: float, std: float) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.3g} ± {std:.2g}"


def table_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Table 2 as Markdown: one line per method; efficiency (%) and runtime (s) per T,
    "mean ± std over scenarios"; then one table per sensor sweep."""
    out = []
    base = [r for r in rows if r["sweep"] == SWEEP_BASE]
    if base:
        steps = sorted({r["steps"] for r in base})
        cell = {(r["method"], r["steps"]): r for r in base}
        n = max(r["n"] + r["failed"] for r in base)
        out.append(f"Efficiency P/P_ideal (%) and planning time (s), mean ± std over {n} scenario(s)\n")
        out.append("| method | " + " | ".join(f"eff. T={t}" for t in steps) + " | "
                   + " | ".join(f"time T={t}" for t in steps) + " |")
        out.append("|---|" + "---:|" * (2 * len(steps)))
        for m in method_order(rows):
            effs = [_pct(cell[m, t]["efficiency_mean"], cell[m, t]["efficiency_std"]) if (m, t) in cell else "-"
                    for t in steps]
            rts = [_secs(cell[m, t]["runtime_mean_s"], cell[m, t]["runtime_std_s"]) if (m, t) in cell else "-"
                   for t in steps]
            fails = sum(cell[m, t]["failed"] for t in steps if (m, t) in cell)
            name = m + (f" ({fails} failed)" if fails else "")
            out.append(f"| {name} | " + " | ".join(effs) + " | " + " | ".join(rts) + " |")
    for sweep, key, label in ((SWEEP_GS, "detection_probability", "g_s"), (SWEEP_FOV, "fov_radius_m", "R_s (m)")):
        part = [r for r in rows if r["sweep"] == sweep]
        if not part:
            continue
        vals = sorted({r[key] for r in part}, reverse=(sweep == SWEEP_GS))
        cell = {(r["method"], r[key]): r for r in part}
        t = part[0]["steps"]
        out.append(f"\nSweep over {label} at T={t}: efficiency (%), mean ± std\n")
        out.append("| method | " + " | ".join(f"{label}={v:g}" for v in vals) + " |")
        out.append("|---|" + "---:|" * len(vals))
        for m in sorted({r["method"] for r in part}, key=lambda m: (method_order(rows) + [m]).index(m)):
            out.append(f"| {m} | " + " | ".join(
                _pct(cell[m, v]["efficiency_mean"], cell[m, v]["efficiency_std"]) if (m, v) in cell else "-"
                for v in vals) + " |")
    return "\n".join(out) + "\n"


def efficiency_table(rows: Sequence[dict[str, Any]], spread: bool = True) -> str:
    """A compact Markdown table of the base study: efficiency (%) per method and T only."""
    base = [r for r in rows if r["sweep"] == SWEEP_BASE]
    steps = sorted({r["steps"] for r in base})
    cell = {(r["method"], r["steps"]): r for r in base}
    out = ["| method | " + " | ".join(f"T={t}" for t in steps) + " |", "|---|" + "---:|" * len(steps)]
    for m in method_order(rows):
        vals = []
        for t in steps:
            r = cell.get((m, t))
            if r is None or not math.isfinite(r["efficiency_mean"]):
                vals.append("-")
            else:
                vals.append(_pct(r["efficiency_mean"], r["efficiency_std"]) if spread and r["n"] > 1
                            else f"{100 * r['efficiency_mean']:.1f}")
        out.append(f"| {m} | " + " | ".join(vals) + " |")
    return "\n".join(out) + "\n"


def table_csv(rows: Sequence[dict[str, Any]], extra_fields: Sequence[str] = ()) -> str:
    """The summary rows as CSV (columns ``extra_fields`` then :data:`SUMMARY_FIELDS`)."""
    fields = list(extra_fields) + list(SUMMARY_FIELDS)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items() if k in fields})
    return buf.getvalue()


def records_csv(records: Iterable[Record]) -> str:
    """Every run's record as CSV (no curves)."""
    buf = io.StringIO()
    recs = list(records)
    if not recs:
        return ""
    fields = list(recs[0].as_dict().keys())
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in recs:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.as_dict().items()})
    return buf.getvalue()
