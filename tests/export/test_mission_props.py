"""Property tests (hypothesis): legs, cells and timelines of arbitrary lattice paths (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from missionplan.export import timing as tm
from missionplan.world.geodesy import LocalFrame
from missionplan.core.plan import MOVES
from missionplan.core.scenario import Origin

FRAME = LocalFrame(Origin(-35.363261, 149.165230, 584.0))


@st.composite
def lattice_path(draw):
    """A path on a 40x40 grid whose moves turn at most 45 deg (reflecting at the walls)."""
    n = draw(st.integers(2, 120))
    h = draw(st.integers(0, 7))
    turns = draw(st.lists(st.sampled_from([-1, 0, 0, 0, 1]), min_size=n - 1, max_size=n - 1))
    c = np.array([draw(st.integers(5, 34)), draw(st.integers(5, 34))])
    cells = [c]
    for dh in turns:
        h = (h + dh) % 8
        nxt = c + MOVES[h]
        if not (0 <= nxt[0] < 40 and 0 <= nxt[1] < 40):
            for alt in (1, -1, 2, -2, 3, -3, 4):
                hh = (h + alt) % 8
                if 0 <= (c + MOVES[hh])[0] < 40 and 0 <= (c + MOVES[hh])[1] < 40:
                    h = hh
                    break
            nxt = c + MOVES[h]
        c = nxt
        cells.append(c)
    return np.array(cells)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(lattice_path(), st.sampled_from([25.0, 50.0, 100.0]), st.sampled_from(["per-step", "arrival"]))
def test_legs_rebuild_the_path_and_timeline_is_monotone(cells, cell, timing):
    legs = tm.merge_legs(cells, cell)
    # expanding the legs move by move gives back every cell of the plan
    d = np.diff(legs.cells, axis=0)
    unit = np.sign(d)
    rebuilt = [legs.cells[:1]]
    for k in range(legs.count):  # test oracle: the slow obvious expansion
        rebuilt.append(legs.cells[k] + unit[k] * np.arange(1, legs.moves[k] + 1)[:, None])
    assert np.array_equal(np.vstack(rebuilt), cells)
    assert np.all(np.abs(d) == unit * unit * legs.moves[:, None])  # each leg is straight on the lattice
    # no two consecutive legs share a heading (collinear runs merged)
    assert np.all(np.any(unit[1:] != unit[:-1], axis=1))
    speeds = tm.leg_speeds(legs, timing, len(cells), cell / 10.0)
    t = tm.waypoint_times(legs, speeds)
    assert np.all(np.diff(t) > 0)
    assert t[-1] == pytest.approx((len(cells) - 1) * cell / 10.0)
    if timing == "per-step":
        assert np.allclose(t, legs.index * cell / 10.0)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.integers(0, 199), st.integers(0, 199)), min_size=1, max_size=50))
def test_cell_centres_stay_in_their_cells_through_int_1e7(cells):
    c = np.array(cells)
    centre = (c + 0.5) * 50.0
    lat, lon = FRAME.to_int(centre[:, 0], centre[:, 1])
    x, y = FRAME.from_int(lat, lon)
    assert np.array_equal(np.floor(np.column_stack([x, y]) / 50.0).astype(int), c)
    assert np.max(np.hypot(x - centre[:, 0], y - centre[:, 1])) < 0.02
