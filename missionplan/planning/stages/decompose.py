"""GMM decomposition of the target map into subregions (paper Sect. 3.2, Eq. 18-24).

:class:`GMMDecomposition` (scikit-learn style: parameters in the constructor,
results in attributes ending in ``_``):

1. Eq. 18: D sample points distributed over the cells in proportion to p(m);
   the per-cell counts are exact (largest-remainder rounding of D p(m), they
   sum to D), each point uniform inside its cell (seeded).
2. Eq. 19-23: a Gaussian mixture fitted by EM (scikit-learn's
   ``GaussianMixture`` algorithm, full covariances, k-means initialisation,
   run by :class:`SampledGMM` in a numba kernel) with at most K components;
   components with weight alpha_k < 0.01 are dropped and the mixture is
   refitted with fewer components until none is.
3. Eq. 24: each component's subregion is its 3-sigma ellipse, semi-axes
   3 sqrt(lambda) along the covariance eigenvectors; its cells are the free
   cells (not X^R) whose centre lies inside. ``PlannerConfig.dilation``
   scales the (major, minor) semi-axes (1, 1 = the paper).

Coordinates are in cell units: cell [ix, iy] has its centre at (ix + 0.5, iy + 0.5).
With ``weighted=True`` (an option for the ``best`` planner, not the paper),
the mixture is fitted by :class:`WeightedGMM` to the cell centres weighted by
p(m) g(m) directly instead of to D sampled points (no sampling noise, and
n cells instead of D points).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from missionplan.world.grid import Grid
from missionplan.planning.engine.kernels import pairwise_sum

MIN_WEIGHT = 0.01
"""Components lighter than this are dropped and the mixture refitted (Sect. 3.2)."""

N_SIGMA = 3.0
"""Subregion ellipse radius in standard deviations (Eq. 24)."""


@dataclass(frozen=True)
class Subregion:
    """One GMM component and its 3-sigma ellipse (Eq. 24), in cell units.

    ``cells`` is a flat bool mask (n,) of the free cells inside the ellipse.
    """

    index: int
    weight: float
    mean: np.ndarray = field(repr=False)
    cov: np.ndarray = field(repr=False)
    semi_axes: tuple[float, float] = (0.0, 0.0)
    angle_deg: float = 0.0
    cells: np.ndarray = field(default=None, repr=False)

    def to_dict(self, cell_size_m: float) -> dict:
        """JSON-able description in metres (for ``Plan.extra['subregions']`` and plots)."""
        return {
            "weight": round(float(self.weight), 6),
            "mean_m": [round(float(v) * cell_size_m, 3) for v in self.mean],
            "semi_axes_m": [round(float(v) * cell_size_m, 3) for v in self.semi_axes],
            "angle_deg": round(float(self.angle_deg), 3),
            "cells": int(np.count_nonzero(self.cells)),
        }


def largest_remainder(weights: np.ndarray, total: int) -> np.ndarray:
    """Integer counts proportional to ``weights`` summing exactly to ``total`` (Eq. 18 rounding)."""
    w = np.asarray(weights, dtype=float).ravel()
    w = w / w.sum()
    raw = w * int(total)
    base = np.floor(raw).astype(np.int64)
    short = int(total) - int(base.sum())
    if short > 0:
        frac = raw - base
        order = np.lexsort((np.arange(len(w)), -frac))
        base[order[:short]] += 1
    return base


def ellipse_cells(grid: Grid, mean: np.ndarray, cov: np.ndarray, n_sigma: float = N_SIGMA,
                  dilation: tuple[float, float] = (1.0, 1.0)) -> tuple[np.ndarray, tuple[float, float], float]:
    """Free cells inside the n-sigma ellipse (Eq. 24): (flat mask, (a, b) semi-axes, angle deg)."""
    vals, vecs = np.linalg.eigh(np.asarray(cov, dtype=float))
    vals = np.maximum(vals, 1e-12)
    major = int(np.argmax(vals))
    a = n_sigma * np.sqrt(vals[major]) * dilation[0]
    b = n_sigma * np.sqrt(vals[1 - major]) * dilation[1]
    u = vecs[:, major]
    angle = float(np.degrees(np.arctan2(u[1], u[0])))
    lx, ly = grid.shape
    ix, iy = np.meshgrid(np.arange(lx) + 0.5, np.arange(ly) + 0.5, indexing="ij")
    dx, dy = ix - mean[0], iy - mean[1]
    along = dx * u[0] + dy * u[1]
    across = -dx * u[1] + dy * u[0]
    inside = (along / a) ** 2 + (across / b) ** 2 <= 1.0
    inside &= grid.free
    if not inside.any():                       # thinner than a cell: the nearest free cell to the mean
        d2 = np.where(grid.free, dx * dx + dy * dy, np.inf)
        inside.ravel()[int(np.argmin(d2))] = True
    return inside.ravel(), (float(a), float(b)), angle


class WeightedGMM:
    """EM for a 2-D Gaussian mixture on weighted points (cell centres weighted by p*g; Eq. 19-23).

    Equivalent to fitting infinitely many points spread uniformly over the
    cells: each cell adds its uniform-square variance 1/12 per axis to the
    covariance updates. k-means initialisation (scikit-learn ``KMeans`` with
    sample weights). Attributes: ``weights_``, ``means_``, ``covariances_``.
    """

    def __init__(self, n_components: int, max_iter: int = 200, tol: float = 1e-7, reg_covar: float = 1e-3,
                 random_state: int = 0):
        self.n_components = int(n_components)
        self.max_iter, self.tol, self.reg_covar, self.random_state = int(max_iter), tol, reg_covar, random_state

    def fit(self, X: np.ndarray, w: np.ndarray) -> "WeightedGMM":
        from sklearn.cluster import KMeans

        K = self.n_components
        cell_var = np.eye(2) / 12.0 + self.reg_covar * np.eye(2)
        if K == 1:
            labels = np.zeros(len(X), dtype=np.int64)
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                labels = KMeans(K, n_init=1, random_state=self.random_state).fit(X, sample_weight=w).labels_
        R = np.zeros((len(X), K))
        R[np.arange(len(X)), labels] = 1.0
        prev = -np.inf
        x, y = X[:, 0], X[:, 1]
        c0 = cell_var[0, 0]
        for _ in range(self.max_iter):
            Rw = (R * w[:, None]).T                                               # (K, M)
            nk = Rw.sum(1) + 1e-300
            alpha = nk / nk.sum()
            mx, my = (Rw @ x) / nk, (Rw @ y) / nk
            a, b = x[None, :] - mx[:, None], y[None, :] - my[:, None]           # (K, M)
            sxx = (Rw * a * a).sum(1) / nk + c0
            syy = (Rw * b * b).sum(1) / nk + c0
            sxy = (Rw * a * b).sum(1) / nk
            det = sxx * syy - sxy * sxy
            maha = (syy[:, None] * a * a - 2 * sxy[:, None] * a * b + sxx[:, None] * b * b) / det[:, None]
            logp = (np.log(alpha) - 0.5 * np.log(det) - np.log(2 * np.pi))[:, None] - 0.5 * maha
            top = logp.max(0)
            ll_m = top + np.log(np.exp(logp - top).sum(0))
            R = np.exp(logp - ll_m).T
            ll = float(w @ ll_m)
            if ll - prev < self.tol:
                break
            prev = ll
        mu = np.column_stack([mx, my])
        cov = np.stack([np.column_stack([sxx, sxy]), np.column_stack([sxy, syy])], axis=1)
        self.weights_, self.means_, self.covariances_ = alpha, mu, cov
        return self


EM_TOL = 1e-3
"""EM stops when the mean log-likelihood changes by less than this (scikit-learn's default tol)."""

EM_MAX_ITER = 200
"""EM iterations at most."""

REG_COVAR = 1e-3
"""Added to the covariance diagonals (cells^2), as scikit-learn's ``reg_covar``."""


class SampledGMM:
    """EM for a 2-D full-covariance Gaussian mixture on D points (Eq. 19-23), scikit-learn's algorithm.

    The same steps as ``sklearn.mixture.GaussianMixture(covariance_type="full",
    init_params="kmeans", reg_covar, tol, max_iter)``: responsibilities initialised
    one-hot from scikit-learn's ``KMeans(n_init=1)`` labels with the same seed, then
    E and M steps (precision Cholesky factors, log-sum-exp, weights renormalised)
    until the mean log-likelihood changes by less than ``tol``, in a numba kernel
    (scikit-learn's EM on 10,000 points spent most of its time in numpy call
    overhead). The parameters agree with scikit-learn's to rounding (summation
    order), which leaves the subregions unchanged (``tests/planning/test_planner_speed.py``).
    Attributes: ``weights_``, ``means_``, ``covariances_``, ``n_iter_``, ``converged_``.
    """

    def __init__(self, n_components: int, random_state: int = 0, reg_covar: float = REG_COVAR, tol: float = EM_TOL,
                 max_iter: int = EM_MAX_ITER):
        self.n_components = int(n_components)
        self.random_state, self.reg_covar, self.tol, self.max_iter = random_state, reg_covar, tol, int(max_iter)

    def fit(self, X: np.ndarray) -> "SampledGMM":
        from sklearn.cluster import KMeans

        X = np.ascontiguousarray(X, dtype=np.float64)
        K = self.n_components
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            labels = KMeans(n_clusters=K, n_init=1, random_state=np.random.RandomState(self.random_state)).fit(X).labels_
        w, mu, cov, it, conv = _em_full_2d(X, np.asarray(labels, dtype=np.int64), K, float(self.reg_covar),
                                           float(self.tol), self.max_iter)
        self.weights_, self.means_, self.covariances_ = w, mu, cov
        self.n_iter_, self.converged_ = int(it), bool(conv)
        return self


_NK_EPS = 10 * np.finfo(np.float64).eps
"""scikit-learn's guard added to the component masses nk."""


@njit(cache=True)
def _gaussian_params(X, resp, reg):  # pragma: no cover
    """M step (sklearn ``_estimate_gaussian_parameters``, full): nk, means, covariances."""
    n, K = resp.shape
    nk = np.zeros(K)
    for i in range(n):
        for k in range(K):
            nk[k] += resp[i, k]
    for k in range(K):
        nk[k] += _NK_EPS
    mu = np.zeros((K, 2))
    for i in range(n):
        for k in range(K):
            mu[k, 0] += resp[i, k] * X[i, 0]
            mu[k, 1] += resp[i, k] * X[i, 1]
    for k in range(K):
        mu[k, 0] /= nk[k]
        mu[k, 1] /= nk[k]
    cov = np.zeros((K, 2, 2))
    for i in range(n):
        for k in range(K):
            a = X[i, 0] - mu[k, 0]
            b = X[i, 1] - mu[k, 1]
            r = resp[i, k]
            cov[k, 0, 0] += r * a * a
            cov[k, 0, 1] += r * a * b
            cov[k, 1, 1] += r * b * b
    for k in range(K):
        cov[k, 0, 0] = cov[k, 0, 0] / nk[k] + reg
        cov[k, 1, 1] = cov[k, 1, 1] / nk[k] + reg
        cov[k, 0, 1] = cov[k, 0, 1] / nk[k]
        cov[k, 1, 0] = cov[k, 0, 1]
    return nk, mu, cov


@njit(cache=True)
def _em_full_2d(X, labels, K, reg, tol, max_iter):  # pragma: no cover
    """scikit-learn's EM (fit_predict with n_init = 1, kmeans labels given): weights, means, covariances,
    iterations, converged."""
    n = X.shape[0]
    resp = np.zeros((n, K))
    for i in range(n):
        resp[i, labels[i]] = 1.0
    nk, mu, cov = _gaussian_params(X, resp, reg)
    weights = np.empty(K)
    for k in range(K):
        weights[k] = nk[k] / n
    lower = -np.inf
    log2pi2 = 2 * math.log(2 * math.pi)
    norm = np.zeros(n)
    wl = np.zeros(K)
    P00 = np.zeros(K)
    P01 = np.zeros(K)
    P11 = np.zeros(K)
    logdet = np.zeros(K)
    n_iter = 0
    converged = False
    for it in range(1, max_iter + 1):
        prev = lower
        for k in range(K):                    # precision Cholesky factor of the 2x2 covariance
            l00 = math.sqrt(cov[k, 0, 0])
            l10 = cov[k, 1, 0] / l00
            l11 = math.sqrt(cov[k, 1, 1] - l10 * l10)
            x00 = 1.0 / l00
            x11 = 1.0 / l11
            P00[k], P01[k], P11[k] = x00, -(l10 * x00) / l11, x11
            logdet[k] = math.log(P00[k]) + math.log(P11[k])
        for i in range(n):                    # E step
            x, y = X[i, 0], X[i, 1]
            top = -np.inf
            for k in range(K):
                m0 = mu[k, 0] * P00[k]
                m1 = mu[k, 0] * P01[k] + mu[k, 1] * P11[k]
                y0 = x * P00[k] - m0
                y1 = (x * P01[k] + y * P11[k]) - m1
                wl[k] = -0.5 * (log2pi2 + (y0 * y0 + y1 * y1)) + logdet[k] + math.log(weights[k])
                if wl[k] > top:
                    top = wl[k]
            cnt = 0.0
            s = 0.0
            for k in range(K):                # sklearn's _logsumexp
                if wl[k] == top:
                    cnt += 1.0
                else:
                    s += math.exp(wl[k] - top)
            if s != 0:
                s = s / cnt
            lse = math.log1p(s) + math.log(cnt) + top
            norm[i] = lse
            for k in range(K):
                resp[i, k] = math.exp(wl[k] - lse)
        nk, mu, cov = _gaussian_params(X, resp, reg)   # M step
        tot = 0.0
        for k in range(K):
            tot += nk[k]
        for k in range(K):
            weights[k] = nk[k] / tot
        lower = pairwise_sum(norm, 0, n) / n
        n_iter = it
        if abs(lower - prev) < tol:
            converged = True
            break
    return weights, mu, cov, n_iter, converged


class GMMDecomposition:
    """Decompose p(m) into at most K Gaussian subregions (Sect. 3.2, Eq. 18-24).

    Parameters: ``max_components`` K, ``samples`` D, ``min_weight``,
    ``n_sigma``, ``dilation``, ``weighted`` (fit p*g on cells instead of D
    samples of p; not the paper). Results after :meth:`fit`: ``subregions_``
    (list of :class:`Subregion`, heaviest first), ``points_`` (D, 2) sample
    points (cell units), ``gmm_`` the fitted mixture (:class:`SampledGMM`, or
    :class:`WeightedGMM` with ``weighted``).
    """

    def __init__(self, max_components: int = 8, samples: int = 10000, min_weight: float = MIN_WEIGHT,
                 n_sigma: float = N_SIGMA, dilation: tuple[float, float] = (1.0, 1.0), weighted: bool = False):
        self.max_components = int(max_components)
        self.samples = int(samples)
        self.min_weight = float(min_weight)
        self.n_sigma = float(n_sigma)
        self.dilation = tuple(dilation)
        self.weighted = bool(weighted)

    def sample_points(self, grid: Grid, rng: np.random.Generator) -> np.ndarray:
        """Eq. 18: D points, per-cell counts by largest remainder of D p(m), uniform in the cell."""
        counts = largest_remainder(grid.prob.ravel(), self.samples)
        idx = np.repeat(np.arange(grid.n), counts)
        cells = grid.unflat(idx).astype(float)
        return cells + rng.random(cells.shape)

    def fit(self, grid: Grid, rng: np.random.Generator) -> "GMMDecomposition":
        """Fit the mixture and build the subregions (Eq. 19-24)."""
        seed_rng = rng
        if self.weighted:
            w = (grid.prob * grid.detect).ravel()
            if w.sum() <= 0:
                w = grid.prob.ravel()
            idx = np.flatnonzero(w > 0)
            pts = grid.unflat(idx).astype(float) + 0.5
            self.points_ = pts
            k = max(1, min(self.max_components, len(idx)))
            seed = int(seed_rng.integers(2 ** 31 - 1))
            while True:
                gmm = WeightedGMM(k, random_state=seed).fit(pts, w[idx] / w[idx].sum())
                light = gmm.weights_ < self.min_weight
                if not light.any() or k == 1:
                    break
                k -= int(light.sum())
        else:
            pts = self.sample_points(grid, rng)
            self.points_ = pts
            fl = np.floor(pts).astype(np.int64)         # distinct cells of the points (1-D keys: same count)
            distinct = len(np.unique((fl[:, 0] + 1) * (grid.shape[1] + 3) + (fl[:, 1] + 1)))
            k = max(1, min(self.max_components, distinct))
            seed = int(rng.integers(2 ** 31 - 1))
            while True:
                gmm = SampledGMM(k, random_state=seed).fit(pts)
                light = gmm.weights_ < self.min_weight
                if not light.any() or k == 1:
                    break
                k -= int(light.sum())
        self.gmm_ = gmm
        order = np.argsort(-gmm.weights_, kind="stable")
        subs = []
        for j, c in enumerate(order):
            mask, axes, angle = ellipse_cells(grid, gmm.means_[c], gmm.covariances_[c], self.n_sigma, self.dilation)
            mask.setflags(write=False)
            subs.append(Subregion(j, float(gmm.weights_[c]), gmm.means_[c].copy(), gmm.covariances_[c].copy(),
                                  axes, angle, mask))
        self.subregions_ = subs
        return self
