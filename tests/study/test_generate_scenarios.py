"""Scenario generator (issue 3): output follows the contract and loads with load_scenario."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from missionplan.cli.main import main
from missionplan.core.errors import InputError
from missionplan.study.generate import ScenarioGenerator, generate_document, generate_scenario, write_scenario
from missionplan.world.grid import Grid
from missionplan.planning.engine.fleet import Fleet
from missionplan.core.scenario import load_scenario


def _occupied(scen, tall_only: bool) -> np.ndarray:
    n = scen.area.cells
    c = scen.area.cell_centre_m(np.indices(n).transpose(1, 2, 0))
    occ = np.zeros(n, dtype=bool)
    for b in scen.buildings:
        if scen.tall(b) or not tall_only:
            occ |= b.contains(c[..., 0], c[..., 1])
    return occ


def test_cli_writes_a_scenario_that_loads(tmp_path, capsys):
    out = tmp_path / "sub" / "gen.toml"
    assert main(["generate", str(out), "--seed", "7", "--ends", "--steps", "200"]) == 0
    assert (tmp_path / "sub" / "gen-map.npy").is_file()
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".tmp")]  # atomic: no leftovers
    scen = load_scenario(out)
    assert scen.name == "gen" and scen.seed == 7
    assert scen.area.cells == (50, 50) and scen.flight.steps == 200 and len(scen.vehicles) == 3
    assert all(v.end_m is not None for v in scen.vehicles)
    # the file round-trips to the in-memory scenario
    mem = generate_scenario(7, ends=True, steps=200)
    assert mem.buildings == scen.buildings and mem.vehicles == scen.vehicles and mem.sensor == scen.sensor
    np.testing.assert_allclose(mem.target, scen.target, rtol=1e-12, atol=0)
    assert "50x50 cells" in capsys.readouterr().err


def test_bad_arguments_are_one_line_errors(tmp_path, capsys):
    assert main(["generate", str(tmp_path / "x.toml"), "--seed", "1", "--vehicles", "0"]) == 2
    assert "vehicles" in capsys.readouterr().err
    with pytest.raises(InputError, match="like"):
        ScenarioGenerator(like="paper-9")


def test_same_seed_same_scenario_other_seed_other_map():
    a, ta = generate_document(11)
    b, tb = generate_document(11)
    c, tc = generate_document(12)
    assert a == b and np.array_equal(ta, tb)
    assert not np.allclose(ta, tc)


def test_target_is_ten_bumps_with_buildings_tall_and_low():
    tall = low = 0
    for seed in range(10):
        scen = generate_scenario(seed)
        # a smooth map with several separated maxima, not one blob
        p = scen.target
        peaks = (p == ndimage.maximum_filter(p, size=5)) & (p > 0.2 * p.max())
        assert peaks.sum() >= 2
        tall += sum(scen.tall(b) for b in scen.buildings)
        low += sum(not scen.tall(b) for b in scen.buildings)
        assert {b.shape for b in scen.buildings} <= {"cylinder", "cuboid"}
    assert tall >= 10 and low >= 10


def test_paper2_preset_has_a_far_heavy_cluster():
    for seed in range(5):
        scen = generate_scenario(seed, like="paper-2")
        starts = np.array([v.start_m for v in scen.vehicles])
        assert np.all(starts[:, 1] == starts[0, 1]) and starts[0, 1] < 200  # along the bottom edge
        p = scen.target
        top = p >= np.quantile(p, 0.97)  # the heaviest 3 % of cells
        centre = scen.area.cell_centre_m(np.argwhere(top)).mean(axis=0)
        side = scen.area.extent_m[0]
        assert np.hypot(*(centre - starts.mean(axis=0))) > 0.5 * side
        assert p[top].sum() > 0.12  # heavy: ~4x its share of the area


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), cells=st.integers(8, 40), vehicles=st.integers(1, 4),
       ends=st.booleans(), steps=st.integers(10, 400), like=st.sampled_from([None, "paper-2"]),
       headings=st.booleans())
def test_generated_scenarios_respect_the_contract(seed, cells, vehicles, ends, steps, like, headings):
    gen = ScenarioGenerator(cells=cells, vehicles=vehicles, steps=steps, ends=ends, like=like, headings=headings)
    scen = gen.scenario(seed)  # parse_scenario validates every contract field
    assert all((v.start_heading_deg is not None) == headings for v in scen.vehicles)
    assert all(v.start_heading_deg % 45 == 0 for v in scen.vehicles if headings)
    Fleet(Grid.from_scenario(scen), Grid.from_scenario(scen).vehicles, steps)  # flyable: raises otherwise
    assert scen.target.shape == (cells, cells) and np.all(scen.target >= 0)
    assert abs(scen.target.sum() - 1) < 1e-9
    assert len(scen.vehicles) == vehicles and [v.id for v in scen.vehicles] == list(range(1, vehicles + 1))
    occ = _occupied(scen, tall_only=False)
    starts = np.array([scen.area.cell_of(v.start_m) for v in scen.vehicles])
    assert len({tuple(s) for s in starts}) == vehicles
    r = gen.clearance
    pts = [starts]
    if ends:
        e = np.array([scen.area.cell_of(v.end_m) for v in scen.vehicles])
        assert len({tuple(x) for x in e}) == vehicles
        assert np.all(np.abs(e - starts).max(axis=1) <= max(1, 0.8 * (steps - 8)))
        pts.append(e)
    for ix, iy in np.concatenate(pts):
        assert not occ[max(0, ix - r):ix + r + 1, max(0, iy - r):iy + r + 1].any()
    free = ~_occupied(scen, tall_only=True)
    assert ndimage.label(free)[1] == 1  # one connected flyable region


def test_write_scenario_names_the_map_after_the_file(tmp_path):
    doc, target = generate_document(3, cells=12, vehicles=2)
    path = write_scenario(tmp_path / "x.toml", doc, target)
    assert 'map = "x-map.npy"' in path.read_text()
    assert load_scenario(path).area.cells == (12, 12)


def test_too_few_steps_for_an_end_point_is_a_clear_error():
    with pytest.raises(InputError, match="steps: no flyable placement"):
        ScenarioGenerator(cells=12, vehicles=1, steps=6, ends=True, like="paper-2", headings=True).document(1)
