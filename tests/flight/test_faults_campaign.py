"""A small subset of the fault-injection campaign (issue 8, tests/helpers/fault_campaign.py): no run loses data.

Each test runs a few seeded runs of one fault kind of the campaign
against the simulated autopilot (real UDP on 127.0.0.1, pymavlink's codec) and
asserts both halves of the campaign's verdict: every run ended as the fault
kind demands, and no run lost data (no silent half mission, no success claimed
for a mission the vehicle does not hold). The full campaign with 20 runs per
kind is ``python tools/bench_faults.py``.
"""

from __future__ import annotations

import threading

import pytest

from helpers import fault_runs as fr, fault_writes as fw
from helpers.fault_campaign import LINK_CASES
from helpers.sim_missions import mission
from sitl.gcs.transfer import TransferError


def _check(runs):
    lost = [r.note for r in runs if r.lost]
    failed = [r.note for r in runs if not r.ok]
    assert not lost, lost
    assert not failed, failed


def test_judge_tells_a_silent_half_mission_from_a_named_one():
    """The campaign's verdict itself: old/new intact, named partial, silent partial, false success."""
    old, new = mission(30, seed=1), mission(60, seed=2)
    half = new[:25]
    assert fr.judge_upload(old, new, old, False, None)[0] is False
    assert fr.judge_upload(old, new, new, True, None)[0] is False
    assert fr.judge_upload(old, new, half, False, TransferError("x", held_items=25))[0] is False
    assert fr.judge_upload(old, new, half, False, TransferError("x", held_items=None))[0] is True
    assert fr.judge_upload(old, new, half, False, TransferError("x", held_items=30))[0] is True
    assert fr.judge_upload(old, new, old, True, None)[0] is True  # success claimed, vehicle differs


@pytest.mark.timeout(60)
def test_reordered_lossy_uploads_all_verify():
    """30 % of datagrams reordered and 10 % lost each way, ArduPilot-like vehicle: every upload verifies."""
    _check(fr.kind_link(3, 11, LINK_CASES["reorder"][1]))


@pytest.mark.timeout(90)
def test_vehicle_killed_mid_upload_failure_names_holdings_and_retry_succeeds():
    """Atomic store and ArduPilot-like partial store at once (each run ~13 s: 9 s no-progress + held query)."""
    out = {}
    ts = [threading.Thread(target=lambda a=a: out.__setitem__(a, fr.kind_kill(2, 12 + a, atomic=a)))
          for a in (True, False)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    for atomic in (True, False):
        _check(out[atomic])
    # the ArduPilot-like vehicle really held a partial mission, and the client said how many items
    assert all("vehicle now holds" in r.note for r in out[False])
    assert any(f"holds {fr.OLD_ITEMS} items" not in r.note for r in out[False])


@pytest.mark.timeout(60)
def test_second_ground_station_mid_transfer_ends_well_defined():
    _check(fr.kind_second_gcs(3, 13))


@pytest.mark.timeout(60)
def test_signed_vehicle_ignores_replayed_upload(tmp_path):
    """Right key uploads; all its packets (COUNT, items, ...) sent again later: none accepted, mission unchanged."""
    (replay,) = fr.kind_signing(1, 14, tmp_path, modes=("right key + replay",))
    assert replay.ok and not replay.lost, replay.note
    assert " 0 accepted" in replay.note


@pytest.mark.timeout(90)
def test_plan_write_killed_at_its_first_write_leaves_old_or_new(tmp_path):
    """`missionplan plan -o` in a subprocess, SIGINT/SIGKILL within 20 ms of its first change on disk."""
    _check(fw.kind_writes(2, 15, tmp_path, "plan", first_write_only=True))


def test_export_interrupted_after_the_plan_copy_leaves_old_or_new(tmp_path, monkeypatch):
    """Ctrl-C (KeyboardInterrupt) right after the plan copy was written: the set must be the old one or the new.

    (Before 18adef7 the set was written file by file into OUTDIR: this left the new plan.json beside the old
    manifest and vehicle files, and load_mission_set loaded the mix without an error.)"""
    import missionplan.export.missionset as msm

    scen = fw.make_scenario(tmp_path)
    for name, method in (("old", "zamboni"), ("new", "gmm-rhc")):
        fw.run_cli("plan", scen, "-o", tmp_path / f"{name}.json", "--method", method, "-q")
    sets = {}
    for name in ("old", "new"):
        fw.run_cli("export", tmp_path / f"{name}.json", "--scenario", scen, "-o", tmp_path / name)
        ms = msm.load_mission_set(tmp_path / name)
        sets[name] = {vm.vehicle_id: vm for vm in ms.vehicles}
        sets[name]["plan"] = ms.plan.to_dict()
    fw.run_cli("export", tmp_path / "old.json", "--scenario", scen, "-o", tmp_path / "set")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(msm, "write_qgc_plan", interrupted)
    with pytest.raises(RuntimeError):  # the CLI turns the interrupt into a non-zero exit
        fw.run_cli("export", tmp_path / "new.json", "--scenario", scen, "-o", tmp_path / "set")
    state, why = fw.dir_state(tmp_path / "set", sets)
    assert state in ("old", "new"), why


@pytest.mark.timeout(180)
def test_vehicle_lost_mid_flight_with_and_without_replanning():
    """The campaign's 'fly' kind: vehicle 2 killed mid-search, one flight re-planning, one carrying on.

    (tools/bench_faults.py looked for the flight helpers where they are not, so this kind failed to start.)"""
    runs, payoffs = fr.kind_fly(1, 16)
    _check(runs)
    assert len(payoffs["with"]) == len(payoffs["without"]) == 1
