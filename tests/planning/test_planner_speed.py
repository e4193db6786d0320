"""Speed kernels of the planner (issue 9, "Speed at scale") against their numpy references:
numpy's pairwise summation, the table sweeps, the Fleet's candidates and sequence scores,
the transfer step, and the EM of the GMM against scikit-learn's."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from missionplan.planning.engine import kernels as K
from missionplan.planning.stages.decompose import GMMDecomposition, SampledGMM, ellipse_cells
from missionplan.study.generate import generate_scenario
from missionplan.world.grid import Grid
from missionplan.world.reach import HOLE_BITS, ReachTable, Viability, _bits_free, _pre, _unpack
from missionplan.planning.engine.fleet import Fleet, first_scores, rhc_choice, sequence_gains

from helpers.planner_helpers import box, make_scenario


def test_pairwise_sum_is_numpys():
    rng = np.random.default_rng(3)
    for n in list(range(0, 140)) + [255, 256, 257, 1000, 4099, 10007, 65536 + 13]:
        a = rng.random(n) * 10.0 ** rng.integers(-9, 4, n)
        assert K.pairwise_sum(a, 0, n) == a.sum()
    a = rng.random(300)
    assert K.pairwise_sum(a, 17, 200) == a[17:217].sum()


def _reference_reach(grid, target, exact, max_k):
    """The numpy sweep ReachTable used before its kernel (dist, holes, k, final)."""
    free_bits = _bits_free(grid)
    E = np.where(target.reshape(grid.shape) & grid.free, np.uint8(0xFF), np.uint8(0))
    seen = E.copy()
    dist = np.full((8, grid.n), 1 << 30, dtype=np.int32)
    dist[:, (E != 0).ravel()] = 0
    holes = np.zeros((8, grid.n), dtype=np.uint64)
    k, stationary = 0, False
    while k < max_k:
        En = _pre(E, free_bits, grid.move_bits)
        if not exact:
            En |= E
        k += 1
        newly = (En & ~seen).ravel()
        hh, cc = np.nonzero(_unpack(newly))
        dist[hh, cc] = k
        seen |= En
        if exact:
            hh, cc = np.nonzero(_unpack((seen & ~En).ravel()))
            off = np.minimum(k - dist[hh, cc], HOLE_BITS - 1).astype(np.uint64)
            holes[hh, cc] |= np.left_shift(np.uint64(1), off)
        if np.array_equal(En, E):
            stationary = True
            break
        E = En
    return dist, holes, k, (_unpack(E.ravel()) if exact and stationary else None)


def _grid(seed, cells=14):
    rng = np.random.default_rng(seed)
    blds = [box(int(rng.integers(cells - 2)), int(rng.integers(cells - 2)), w=int(rng.integers(1, 3)),
                h=int(rng.integers(1, 3)), height=100.0 if rng.random() < 0.7 else 20.0) for _ in range(4)]
    sc = make_scenario(rng.random((cells, cells)) + 0.01, buildings=blds, fov=5.0, steps=30,
                       vehicles=((1, (5.0, 5.0), None, None),))
    return Grid.from_scenario(sc), rng


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_table_kernels_match_the_numpy_sweep(seed):
    grid, rng = _grid(seed)
    for exact in (False, True):
        target = np.zeros(grid.n, dtype=bool)
        target[rng.integers(grid.n, size=2)] = True
        tab = ReachTable(grid, target, exact=exact, max_k=80)
        dist, holes, k, final = _reference_reach(grid, target, exact, 80)
        assert np.array_equal(tab.dist_, dist) and tab.k_ == k
        if exact:
            assert np.array_equal(tab.holes_, holes)
            assert (final is None) == (tab.final_ is None) and (final is None or np.array_equal(final, tab.final_))
    via = Viability(grid, 40)
    free_bits = _bits_free(grid)
    A, life = free_bits.copy(), np.full((8, grid.n), 40, dtype=np.int32)
    life[:, ~grid.free.ravel()] = -1
    for kk in range(40):
        An = _pre(A, free_bits, grid.move_bits) & A
        hh, cc = np.nonzero(_unpack((A & ~An).ravel()))
        life[hh, cc] = kk
        if np.array_equal(An, A):
            break
        A = An
    assert np.array_equal(via.life_, life)


@pytest.mark.parametrize("fov,ends", [(5.0, False), (5.0, True), (25.0, True)])
def test_fleet_kernels_match_numpy(fov, ends):
    """candidates (with taken cells and separation) and the per-first-heading RHC scores equal the
    numpy formulation (Fleet._admissible, _separated, sequence_gains) state by state."""
    rng = np.random.default_rng(7)
    vehicles = ((1, (25.0, 25.0), (105.0, 105.0) if ends else None, None),
                (2, (45.0, 25.0), (115.0, 105.0) if ends else None, 90.0),
                (3, (25.0, 55.0), None, None))
    sc = make_scenario(rng.random((14, 14)) + 0.01, buildings=(box(7, 7, w=2, h=1),), fov=fov, steps=40,
                       vehicles=vehicles)
    grid = Grid.from_scenario(sc)
    fleet = Fleet(grid, grid.vehicles, 40, rng=np.random.default_rng(0))
    weight = np.append((rng.random(grid.n) < 0.5).astype(float), 0.0)
    checked = 0

    def policy(fl, i, cand):
        nonlocal checked
        ok, c2 = fl._admissible(i, cand, int(fl.cell[i]), fl.remaining)
        assert ok.all()
        if fl._n_mv:
            assert fl._separated(int(fl.cell[i]), c2).all()
        for w in (None, weight):
            for N in (1, 3, 4):
                _, score = sequence_gains(fl, i, N, w, first=cand)
                ref = score.reshape(len(cand), -1).max(axis=1)
                assert np.array_equal(first_scores(fl, i, N, w, cand), ref)
        checked += 1
        return rhc_choice(fl, i, cand, 3, rng=rng)[0]

    # the reference candidates of every vehicle, every step
    orig = Fleet._candidates

    def checked_candidates(fl, i, taken, n_taken):
        hs, cs = orig(fl, i, taken, n_taken)
        h0 = fl.head[i]
        allh = np.array(fl.vehicles[i].first_headings if h0 < 0 else [(h0 - 1) % 8, h0, (h0 + 1) % 8])
        ok, c2 = fl._admissible(i, allh, int(fl.cell[i]), fl.remaining)
        ok &= ~np.isin(c2, taken[:n_taken])
        if fl._n_mv and ok.any():
            ok &= fl._separated(int(fl.cell[i]), c2)
        assert np.array_equal(hs, allh[ok]) and np.array_equal(cs, c2[ok])
        return hs, cs

    Fleet._candidates = checked_candidates
    try:
        fleet.run(policy)
    finally:
        Fleet._candidates = orig
    assert checked > 50


def test_guide_pick_is_the_lexsort_rule():
    grid, rng = _grid(4)
    fleet = Fleet(grid, grid.vehicles, 30)
    tab = ReachTable(grid, rng.random(grid.n) < 0.05)
    fleet.value[: grid.n] = rng.integers(0, 3, grid.n) / 4.0       # ties in gain
    for c in np.flatnonzero(grid.free.ravel()):
        ly = grid.shape[1]
        cand = np.array([h for h in range(8) if grid.move_ok_flat[h, c]], dtype=np.int64)
        if len(cand) == 0:
            continue
        c2 = (c // ly + np.array([1, 1, 0, -1, -1, -1, 0, 1])[cand]) * ly + (c % ly + np.array([0, 1, 1, 1, 0, -1, -1, -1])[cand])
        d = tab.dist_[cand, c2].astype(np.int64)
        gain = fleet.value[fleet.fp[c2]].sum(axis=1)
        assert K.guide_pick(cand, int(c), ly, tab.dist_, fleet.value, fleet.fp) == np.lexsort((-gain, d))[0]


def test_sampled_gmm_is_scikit_learns_em():
    """Same EM as sklearn GaussianMixture (kmeans init, full covariances): parameters to rounding,
    the same iterations and the same subregions."""
    from sklearn.mixture import GaussianMixture
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):            # as make_plan plans (OpenMP threads only contend here)
        _compare_with_sklearn(GaussianMixture)


def _compare_with_sklearn(GaussianMixture):
    for seed in (1, 2):
        grid = Grid.from_scenario(generate_scenario(seed))
        pts = GMMDecomposition().sample_points(grid, np.random.default_rng(seed))
        for k in (8, 5):
            ref = GaussianMixture(n_components=k, covariance_type="full", init_params="kmeans", random_state=seed,
                                  reg_covar=1e-3, max_iter=200)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ref.fit(pts)
            got = SampledGMM(k, random_state=seed).fit(pts)
            assert got.n_iter_ == ref.n_iter_
            assert np.allclose(got.weights_, ref.weights_, rtol=1e-9, atol=1e-12)
            assert np.allclose(got.means_, ref.means_, rtol=1e-9)
            assert np.allclose(got.covariances_, ref.covariances_, rtol=1e-9)
            for c in range(k):
                assert np.array_equal(ellipse_cells(grid, got.means_[c], got.covariances_[c])[0],
                                      ellipse_cells(grid, ref.means_[c], ref.covariances_[c])[0])


def test_exact_sweep_history_grows_and_matches():
    """With a tiny hole window every table is irregular and keeps its per-k history (grown past
    128 rows on a long grid); each row is the exact set E_k of the numpy sweep."""
    from missionplan.world.reach import _reach_sweep

    sc = make_scenario(np.ones((150, 6)), buildings=(box(40, 0, w=1, h=4), box(90, 2, w=1, h=4)), steps=30)
    grid = Grid.from_scenario(sc)
    free_bits = _bits_free(grid)
    E = np.zeros(grid.shape, dtype=np.uint8)
    E[149, 3] = 0xFF
    dist, holes, k, stationary, irregular, last, hist = _reach_sweep(E.copy(), free_bits, grid.move_bits, True, 400, 2)
    assert k > 128 and irregular
    ref = E.copy()
    for kk in range(1, k + 1):
        ref = _pre(ref, free_bits, grid.move_bits)
        assert np.array_equal(hist[kk], ref.ravel()), kk


def test_move_mask_boxes_equal_the_whole_grid_test():
    """move_mask tests each tall building only near it; the mask equals the whole-grid test."""
    from missionplan.world.grid import move_mask
    from missionplan.core.plan import MOVES

    for seed in (3, 4):
        sc = generate_scenario(seed, cells=60)
        grid = Grid.from_scenario(sc)
        lx, ly = grid.shape
        cs = sc.area.cell_size_m
        ix, iy = np.meshgrid(np.arange(lx), np.arange(ly), indexing="ij")
        x0, y0 = (ix + 0.5) * cs, (iy + 0.5) * cs
        ref = np.zeros((8, lx, ly), dtype=bool)
        for h, (dx, dy) in enumerate(MOVES):
            x2, y2 = ix + dx, iy + dy
            m = (x2 >= 0) & (x2 < lx) & (y2 >= 0) & (y2 < ly) & ~grid.nofly
            m &= ~grid.nofly[np.clip(x2, 0, lx - 1), np.clip(y2, 0, ly - 1)]
            for b in sc.buildings:
                if b.height_m >= sc.flight.altitude_m:
                    m &= ~b.segment_hits(x0, y0, x0 + dx * cs, y0 + dy * cs)
            ref[h] = m
        assert np.array_equal(move_mask(grid.nofly, cs, sc.buildings, sc.flight.altitude_m), ref)
        assert not ref.all()


@pytest.mark.parametrize("gs,k", [(0.9, 50), (0.5, 400), (0.2, 1000)])
def test_top_increments_are_the_k_largest(gs, k):
    """The bisection (numba) finds the k largest increments p g (1-g)^j (Eq. 9) of a brute-force list."""
    from missionplan.objective.payoff_model import _top_increments_single

    rng = np.random.default_rng(int(gs * 10))
    sc = make_scenario(rng.random((12, 10)) ** 3, gs=gs, buildings=(box(3, 3, w=2, h=2),), fov=5.0)
    grid = Grid.from_scenario(sc)
    v = (grid.prob * grid.detect).ravel()
    q = 1.0 - grid.detect.ravel()
    allv = np.concatenate([v[v > 0] * q[v > 0] ** j for j in range(k)])
    cells, vals = _top_increments_single(grid, k)
    assert len(vals) == k and np.all(np.diff(vals) <= 0)
    assert np.allclose(vals, np.sort(allv)[::-1][:k], rtol=1e-12)


@pytest.mark.parametrize("N", [7, 8, 9])
def test_long_horizon_scores_match_numpy(N):
    """From 8 steps on the kernel sums a sequence pairwise (numpy's order) and from 9 on a
    sequence can look at a cell twice (the (1-g) factor): still numpy's per-first maxima."""
    rng = np.random.default_rng(N)
    sc = make_scenario(rng.random((16, 16)) + 0.01, buildings=(box(9, 5, w=2, h=3),), steps=40,
                       vehicles=((1, (75.0, 75.0), None, None),))
    grid = Grid.from_scenario(sc)
    fleet = Fleet(grid, grid.vehicles, 40)
    for c in rng.integers(0, grid.n, 40):
        fleet.value[c] *= 0.1                        # uneven values
    fleet.head[0] = 2
    cand = np.array([1, 2, 3], dtype=np.int64)
    for w in (None, np.append(rng.random(grid.n), 0.0)):
        _, score = sequence_gains(fleet, 0, N, w, first=cand)
        assert np.array_equal(first_scores(fleet, 0, N, w, cand), score.reshape(3, -1).max(axis=1))
