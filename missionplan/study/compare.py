"""Comparison studies: many independent planner runs, on a local pool or a Dask cluster (issue 3).

A *run* is one (scenario, method, T, sensor) tuple (:class:`Run`); it yields a
plain :class:`Record` (payoff, ideal payoff, efficiency, runtime and the
payoff-versus-time curve of Eq. 8 at t = 1..T). Runs are independent, so
:class:`Study` maps them over a local process pool by default, or over a real
``dask.distributed`` cluster with ``scheduler="tcp://HOST:PORT"``; either way
the records come back in run order and are the same (runtimes aside).

:func:`summarise` aggregates records into the rows of a Table-2-like table
(efficiency and runtime per method and T, mean and spread over scenarios,
paper Sect. 4.3-4.4), written by :func:`table_markdown` / :func:`table_csv`;
the figures (Fig. 8, 9, 11, 12) are drawn by :mod:`missionplan.study.figures`.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Sequence, TextIO

import numpy as np

from missionplan.core.scenario import Scenario
from missionplan.study.records import (SWEEP_BASE, SWEEP_FOV, SWEEP_GS, Record, Run, failed_record, records_csv,
                                       summarise, table_csv, table_markdown)

DEFAULT_STEPS = (100, 300, 500, 700)
"""The horizons T of the paper's Table 2."""

DASK_CONNECT_TIMEOUT_S = 10
"""How long to wait for the Dask scheduler before giving up."""
DASK_RETRIES = 2
"""Times Dask re-runs a task whose worker was lost."""


class SchedulerError(RuntimeError):
    """The Dask scheduler given to a study cannot be reached."""


# ---------------------------------------------------------------- one run


def payoff_curves(grid, plan) -> tuple[np.ndarray, np.ndarray]:
    """The group's payoff P_M^t at t = 1..T (Eq. 8) of ``plan`` and of the ideal paths (Eq. 10).

    The ideal curve credits the ideal looks in their greedy order, so its value at t is the
    ideal payoff of horizon t (the sum of the N_u*t largest increments for one-cell looks).
    """
    from missionplan.objective import payoff_model

    curve, _ = payoff_model.payoff_curves(grid, [v.cells for v in plan.vehicles])
    flat = payoff_model.ideal_looks(grid, plan.steps, len(plan.vehicles))
    ideal, _ = payoff_model.payoff_curves(grid, [grid.unflat(flat[:, i]) for i in range(flat.shape[1])])
    return curve, ideal


def execute_run(run: Run) -> Record:
    """Plan one run and measure it (spec: Plan payoff, ideal_payoff, efficiency, runtime_s).

    The plan comes from :func:`missionplan.planning.registry.make_plan` (which checks flyable plans
    against the contract); the curves from :func:`payoff_curves`. An exception becomes a
    record with ``error`` set, so one bad run does not end the study.
    """
    from missionplan.world.grid import Grid
    from missionplan.planning.make import make_plan

    scen = run.scenario.with_steps(run.steps).with_sensor(run.detection_probability, run.fov_radius_m)
    base = dict(sweep=run.sweep, test=run.test, scenario=scen.name, method=run.method, steps=run.steps,
                detection_probability=run.detection_probability, fov_radius_m=run.fov_radius_m, seed=run.seed)
    try:
        grid = Grid.from_scenario(scen)
        plan = make_plan(scen, run.method, run.steps, run.seed, grid=grid)
        curve, ideal = payoff_curves(grid, plan)
    except Exception as exc:  # a failed run is a result too; the study goes on
        return failed_record(run, f"{type(exc).__name__}: {exc}")
    return Record(**base, payoff=float(plan.payoff), ideal_payoff=float(plan.ideal_payoff),
                  efficiency=float(plan.efficiency), runtime_s=float(plan.runtime_s), flyable=bool(plan.flyable),
                  curve=tuple(float(c) for c in np.asarray(curve, dtype=float)),
                  ideal_curve=tuple(float(c) for c in np.asarray(ideal, dtype=float)))


def _limit_threads() -> None:
    """Pool initializer: one BLAS/OpenMP thread per worker process (the pool is the parallelism)."""
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # pragma: no cover - threadpoolctl is a scikit-learn dependency
        pass


# ---------------------------------------------------------------- progress


class Progress:
    """A progress bar over runs on ``stream`` (stderr): redrawn in place on a terminal,
    one line per 10 % otherwise (logs, CI)."""

    WIDTH = 30

    def __init__(self, total: int, stream: TextIO | None = None, label: str = "runs", enabled: bool = True):
        self.total, self.label, self.enabled = int(total), label, enabled
        self.stream = sys.stderr if stream is None else stream
        self.done = 0
        self.failed = 0
        self.t0 = time.monotonic()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1

    def update(self, n: int = 1, failed: int = 0) -> None:
        """Count ``n`` more finished runs (``failed`` of them failed) and redraw."""
        self.done += n
        self.failed += failed
        if not self.enabled or self.total <= 0:
            return
        decile = int(10 * self.done / self.total)
        if not self._tty and decile == self._last_decile and self.done < self.total:
            return
        self._last_decile = decile
        frac = self.done / self.total
        bar = "#" * int(round(self.WIDTH * frac))
        el = time.monotonic() - self.t0
        eta = el / frac - el if frac > 0 else float("nan")
        fail = f", {self.failed} failed" if self.failed else ""
        line = (f"[{bar:<{self.WIDTH}}] {self.done}/{self.total} {self.label}{fail}  "
                f"{el:5.1f} s elapsed, eta {eta:5.1f} s")
        self.stream.write(("\r" + line) if self._tty else (line + "\n"))
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line."""
        if self.enabled and self._tty and self.total > 0:
            self.stream.write("\n")
            self.stream.flush()


# ---------------------------------------------------------------- the study


class Study:
    """A comparison study (paper Sect. 4.2-4.4) over scenarios, methods, horizons and sensors.

    Parameters: ``methods`` (planner names), ``steps`` (the T values), ``gs`` / ``fov``
    (sensor sweeps: each value replaces g_s / R_s, run at the largest T), ``workers``
    (local pool size; default the CPU count, 1 runs in this process), ``scheduler``
    (``"tcp://HOST:PORT"``, a ``distributed.Client`` or a cluster: run on Dask instead),
    ``progress`` (bar on stderr), ``base`` (False: only the sensor sweeps). After :meth:`run`, ``records_`` holds one
    :class:`Record` per run in run order, ``runs_`` the runs, ``wall_s_`` the elapsed time.
    """

    def __init__(self, methods: Sequence[str], steps: Sequence[int] = DEFAULT_STEPS,
                 gs: Sequence[float] = (), fov: Sequence[float] = (), workers: int | None = None,
                 scheduler: Any = None, progress: bool = True, stream: TextIO | None = None, base: bool = True):
        self.methods = tuple(methods)
        self.steps = tuple(int(t) for t in steps)
        self.gs = tuple(float(g) for g in gs)
        self.fov = tuple(float(r) for r in fov)
        self.workers = workers
        self.scheduler = scheduler
        self.progress = progress
        self.stream = stream
        self.base = bool(base)

    def make_runs(self, scenarios: Sequence[Scenario]) -> list[Run]:
        """Every run of the study: scenarios x methods x T at each scenario's own sensor, then
        the g_s and R_s sweeps (scenarios x methods x values at the largest T)."""
        runs: list[Run] = []
        t_max = max(self.steps) if self.steps else None
        for test, s in enumerate(scenarios):
            g0, r0 = s.sensor.detection_probability, s.sensor.fov_radius_m
            for m in self.methods:
                for t in (self.steps if self.base else ()):
                    runs.append(Run(s, m, t, g0, r0, s.seed, test, SWEEP_BASE))
                for g in self.gs:
                    runs.append(Run(s, m, t_max, g, r0, s.seed, test, SWEEP_GS))
                for r in self.fov:
                    runs.append(Run(s, m, t_max, g0, r, s.seed, test, SWEEP_FOV))
        return runs

    def run(self, scenarios: Sequence[Scenario]) -> "Study":
        """Execute every run (see :meth:`make_runs`); results in ``records_``."""
        self.runs_ = self.make_runs(scenarios)
        t0 = time.monotonic()
        self.records_ = execute_runs(self.runs_, workers=self.workers, scheduler=self.scheduler,
                                     progress=self.progress, stream=self.stream)
        self.wall_s_ = time.monotonic() - t0
        return self

    @property
    def failed_(self) -> list[Record]:
        """Records of the runs that raised."""
        return [r for r in self.records_ if not r.ok]


def execute_runs(runs: Sequence[Run], workers: int | None = None, scheduler: Any = None, progress: bool = True,
                 stream: TextIO | None = None) -> list[Record]:
    """Execute independent runs, in run order: on Dask when ``scheduler`` is given, else on a
    local process pool of ``workers`` processes (1: in this process)."""
    bar = Progress(len(runs), stream=stream, enabled=progress)
    out: list[Record | None] = [None] * len(runs)
    try:
        if scheduler is not None:
            _on_dask(runs, scheduler, out, bar)
        else:
            workers = (os.cpu_count() or 1) if workers is None else max(1, int(workers))
            if workers == 1 or len(runs) <= 1:
                for i, r in enumerate(runs):
                    out[i] = execute_run(r)
                    bar.update(1, failed=int(not out[i].ok))
            else:
                _on_pool(runs, workers, out, bar)
    finally:
        bar.close()
    return out  # type: ignore[return-value]


def _on_pool(runs: Sequence[Run], workers: int, out: list, bar: Progress) -> None:
    ctx = multiprocessing.get_context("spawn")  # no fork of a threaded parent
    ex = ProcessPoolExecutor(max_workers=min(workers, len(runs)), mp_context=ctx, initializer=_limit_threads)
    try:
        futs = {ex.submit(execute_run, r): i for i, r in enumerate(runs)}
        for f in as_completed(futs):
            i = futs[f]
            try:
                rec = f.result()
            except Exception as exc:  # a worker died (BrokenProcessPool, MemoryError, ...)
                rec = failed_record(runs[i], f"worker: {type(exc).__name__}: {exc}")
            out[i] = rec
            bar.update(1, failed=int(not rec.ok))
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)  # Ctrl-C: drop the queued runs
        raise
    ex.shutdown(wait=True)


def _on_dask(runs: Sequence[Run], scheduler: Any, out: list, bar: Progress) -> None:
    from distributed import Client
    from distributed import as_completed as dask_completed

    own = not isinstance(scheduler, Client)
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S) if own else scheduler
    except (OSError, ValueError, TypeError) as exc:  # refused, timed out, malformed address
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SchedulerError(f"cannot connect to the Dask scheduler {scheduler!r}: {msg}") from None
    try:
        futs = client.map(execute_run, list(runs), pure=False, retries=DASK_RETRIES)
        index = {f.key: i for i, f in enumerate(futs)}
        for f, rec in dask_completed(futs, with_results=True, raise_errors=False):
            i = index[f.key]
            if not isinstance(rec, Record):  # the task itself failed (a lost worker, after the retries)
                rec = failed_record(runs[i], f"dask: {type(rec).__name__}: {rec}")
            out[i] = rec
            bar.update(1, failed=int(not rec.ok))
    finally:
        if own:
            client.close()


# ---------------------------------------------------------------- the table


# ---------------------------------------------------------------- outputs


def write_outputs(outdir: str | os.PathLike, records: Sequence[Record], fig11_scenarios: Sequence[str] = (),
                  extra_markdown: str = "") -> list:
    """Write a study's outputs into ``outdir``, each atomically: ``table.md`` and ``table.csv``
    (Table 2 and the sweeps, :func:`summarise`), ``records.csv`` (every run), ``fig11.png``
    (payoff versus time averaged over scenarios at the largest T) and ``fig11-NAME.png`` for
    each of ``fig11_scenarios``, ``fig12.png`` (efficiency per test), ``fig8.png`` / ``fig9.png``
    (the g_s / R_s sweeps, when run). Returns the paths written."""
    from pathlib import Path

    from missionplan.study import figures
    from missionplan.core.fileio import atomic_savefig, atomic_write_text

    out = Path(outdir)
    rows = summarise(records)
    paths = [atomic_write_text(out / "table.md", table_markdown(rows) + extra_markdown),
             atomic_write_text(out / "table.csv", table_csv(rows)),
             atomic_write_text(out / "records.csv", records_csv(records))]
    base = [r for r in records if r.sweep == SWEEP_BASE]
    if base:
        t_max = max(r.steps for r in base)
        paths.append(atomic_savefig(figures.payoff_versus_time(records, t_max), out / "fig11.png", dpi=110))
        for name in fig11_scenarios:
            fig = figures.payoff_versus_time(records, t_max, scenario=name)
            paths.append(atomic_savefig(fig, out / f"fig11-{name}.png", dpi=110))
        paths.append(atomic_savefig(figures.efficiency_per_test(records), out / "fig12.png", dpi=110))
    for sweep, fname in ((SWEEP_GS, "fig8.png"), (SWEEP_FOV, "fig9.png")):
        if any(r.sweep == sweep for r in records):
            paths.append(atomic_savefig(figures.sensor_sweep(records, sweep), out / fname, dpi=110))
    return paths
