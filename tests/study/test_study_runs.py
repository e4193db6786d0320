"""Comparison study (issue 3): runs, local pool vs Dask equality, table and figures, CLI."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import replace

import numpy as np
import pytest

from missionplan.cli.main import main
from missionplan.study.generate import generate_scenario, generate_document, write_scenario
from missionplan.study.compare import Progress, Study, execute_run, execute_runs
from missionplan.study.records import SWEEP_BASE, SWEEP_FOV, SWEEP_GS, Run, efficiency_table, method_order, summarise, table_csv, table_markdown

METHODS = ("random", "hill-climbing", "ideal")


def _scenarios():
    return [generate_scenario(s, cells=10, vehicles=2, steps=20) for s in (1, 2)]


def _strip(records):
    return [replace(r, runtime_s=0.0) for r in records]


@pytest.fixture(scope="module")
def local_records():
    study = Study(METHODS, steps=(10, 20), gs=(0.95, 0.5), fov=(50, 100), workers=1, progress=False)
    return study.run(_scenarios())


def test_runs_cover_methods_steps_and_sweeps(local_records):
    study = local_records
    runs = study.runs_
    assert len(runs) == 2 * 3 * (2 + 2 + 2)
    assert {r.sweep for r in runs} == {SWEEP_BASE, SWEEP_GS, SWEEP_FOV}
    assert all(r.steps == 20 for r in runs if r.sweep != SWEEP_BASE)  # sweeps at the largest T
    recs = study.records_
    assert [r.method for r in recs] == [r.method for r in runs]  # results in run order
    assert all(r.ok for r in recs), [r.error for r in recs if not r.ok]
    for r in recs:
        assert len(r.curve) == r.steps and len(r.ideal_curve) == r.steps
        assert r.curve[-1] == pytest.approx(r.payoff, rel=1e-9)
        assert r.ideal_curve[-1] == pytest.approx(r.ideal_payoff, rel=1e-9)
        assert np.all(np.diff(r.curve) >= -1e-15)
        if r.method == "ideal":
            assert not r.flyable and r.efficiency == pytest.approx(1.0)
        elif r.fov_radius_m == 50:
            assert r.efficiency <= 1 + 1e-9
            assert np.all(np.asarray(r.curve) <= np.asarray(r.ideal_curve) + 1e-12)  # ideal bounds every t


@pytest.mark.timeout(120)
def test_process_pool_and_dask_give_the_local_results(local_records):
    from distributed import LocalCluster

    runs = local_records.runs_[:12]
    want = _strip(local_records.records_[:12])
    pool = execute_runs(runs, workers=2, progress=False)
    assert _strip(pool) == want
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1",
                      scheduler_port=0, dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")  # a real socket, a free port
        got = execute_runs(runs, scheduler=cluster.scheduler_address, progress=False)
    assert _strip(got) == want


def test_sweep_only_study():
    study = Study(("hill-climbing",), steps=(15,), gs=(0.5,), fov=(100.0,), workers=1, progress=False, base=False)
    study.run(_scenarios()[:1])
    assert [(r.sweep, r.detection_probability, r.fov_radius_m) for r in study.records_] == \
        [(SWEEP_GS, 0.5, 50.0), (SWEEP_FOV, 0.95, 100.0)]
    assert "Sweep over g_s at T=15" in table_markdown(summarise(study.records_))


def test_failed_run_is_a_record_not_a_crash():
    scen = _scenarios()[0]
    rec = execute_run(Run(scen, "no-such-method", 10, 0.95, 50.0, 1))
    assert not rec.ok and "no-such-method" in rec.error and math.isnan(rec.efficiency)
    rows = summarise([rec])
    assert rows[0]["failed"] == 1 and rows[0]["n"] == 0
    assert "failed" in table_markdown(rows)


def test_summary_table_markdown_and_csv(local_records):
    recs = local_records.records_
    rows = summarise(recs)
    base = [r for r in rows if r["sweep"] == SWEEP_BASE]
    assert len(base) == 3 * 2 and all(r["n"] == 2 for r in base)
    r = next(r for r in base if r["method"] == "random" and r["steps"] == 20)
    effs = [x.efficiency for x in recs if x.sweep == SWEEP_BASE and x.method == "random" and x.steps == 20]
    assert r["efficiency_mean"] == pytest.approx(np.mean(effs))
    assert r["efficiency_std"] == pytest.approx(np.std(effs))
    order = method_order(rows)
    assert order[-1] == "ideal" and order.index("hill-climbing") < order.index("random")
    md = table_markdown(rows)
    assert "| method | eff. T=10 | eff. T=20 |" in md
    assert "Sweep over g_s" in md and "Sweep over R_s" in md
    compact = efficiency_table(rows).splitlines()
    assert compact[0] == "| method | T=10 | T=20 |" and len(compact) == 2 + 3
    assert compact[-1].startswith("| ideal | 100.0 ± 0.0")
    parsed = list(csv.DictReader(io.StringIO(table_csv(rows))))
    assert len(parsed) == len(rows) and float(parsed[0]["efficiency_mean"]) > 0


def test_progress_bar_without_a_terminal():
    buf = io.StringIO()
    bar = Progress(20, stream=buf)
    for _ in range(20):
        bar.update()
    bar.close()
    lines = buf.getvalue().splitlines()
    assert 10 <= len(lines) <= 12 and lines[-1].startswith("[" + "#" * Progress.WIDTH + "] 20/20 runs")


def test_compare_cli_writes_table_and_figures(tmp_path, capsys):
    doc, target = generate_document(9, cells=10, vehicles=2, steps=20)
    scen_path = write_scenario(tmp_path / "gen-9.toml", doc, target)
    out = tmp_path / "study"
    code = main(["compare", str(scen_path), "--random", "1", "--cells", "10", "--vehicles", "2",
                 "--methods", "random,hill-climbing,ideal", "--steps", "10,20", "--gs", "0.95,0.5",
                 "--fov", "50,100", "--workers", "1", "-o", str(out)])
    assert code == 0
    for name in ("table.md", "table.csv", "records.csv", "fig11.png", "fig11-gen-9.png", "fig12.png",
                 "fig8.png", "fig9.png"):
        assert (out / name).is_file(), name
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    recs = list(csv.DictReader(io.StringIO((out / "records.csv").read_text())))
    assert len(recs) == 2 * 3 * 6
    captured = capsys.readouterr()
    assert "| hill-climbing |" in captured.out and "36 runs" in captured.err


def test_compare_cli_bad_input(tmp_path, capsys):
    assert main(["compare", "-o", str(tmp_path)]) == 2
    assert main(["compare", "--random", "1", "--methods", "nope", "-o", str(tmp_path)]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["compare", str(tmp_path / "missing.toml"), "-o", str(tmp_path)]) == 2
    (tmp_path / "file").write_text("x")
    assert main(["compare", "--random", "1", "-o", str(tmp_path / "file")]) == 2
    assert "not a folder" in capsys.readouterr().err


@pytest.mark.timeout(60)
def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    import socket

    import missionplan.study.compare as study_mod

    monkeypatch.setattr(study_mod, "DASK_CONNECT_TIMEOUT_S", 2)
    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["compare", "--random", "1", "--cells", "10", "--steps", "10", "--methods", "random",
                 "--no-progress", "--scheduler", f"tcp://127.0.0.1:{port}", "-o", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "--scheduler: cannot connect" in err and "Traceback" not in err
