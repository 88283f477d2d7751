"""The fast paths of the offline workflow give the numbers of the direct computations they replace.

Each fast path is compared with a reference written here as the computation was first written
(float64 potentials of every point; one least-squares solve per regressor set; one sort per
fold; one ``np.argmax`` per bin), on data where the answers are not trivial.  Tolerances:
discrete outcomes (cluster centres, structures, orders, chosen decays) must be identical;
numbers agree to the rounding of float64 sums -- relative 1e-12 for potentials and envelopes,
1e-9 for least-squares coefficients and residuals (a QR of the same matrix instead of its SVD;
the model files written by ``identify bag`` differ from the direct path by at most ~1e-13).
"""
import math

import numpy as np
import pytest

from fdi_monitor.evaluation.thresholds import _bin_argmax, calibrate_activity
from fdi_monitor.identification import IdentificationOptions, identify_multimodel, order, pipeline
from fdi_monitor.identification.clustering import (ClusteringData, ClusteringResult, KernelSums, _sq_dist_rows,
                                                   minmax)
from fdi_monitor.identification.rls import SubsetLeastSquares, weighted_least_squares
from fdi_monitor.workflow.calibrate import SortedActivity, activity_thresholds_for_rate


# -- references ------------------------------------------------------------------------------
def reference_clustering(z, radius, squash=1.5, accept=0.5, reject=0.15, max_points=5000, max_clusters=100):
    """Chiu's subtractive clustering with float64 potentials of every point: ``(centres, ratios)``."""
    lo, hi = minmax(z)
    idx = np.unique(np.linspace(0, z.shape[0] - 1, min(int(max_points), z.shape[0])).round().astype(int))
    x = (z[idx] - lo) / (hi - lo)
    alpha, beta = 4.0 / radius ** 2, 4.0 / (squash * radius) ** 2
    P = np.zeros(x.shape[0])
    for s in range(0, x.shape[0], 1000):
        P[s:s + 1000] = np.exp(-alpha * _sq_dist_rows(x[s:s + 1000], x)).sum(axis=1)
    k1 = int(np.argmax(P))
    P1 = float(P[k1])
    centres, ratios = [x[k1].copy()], [1.0]
    last, Plast = x[k1], P1
    while len(centres) < max_clusters:
        P = np.maximum(P - Plast * np.exp(-beta * ((x - last) ** 2).sum(axis=1)), 0.0)
        accepted = False
        while True:
            k = int(np.argmax(P))
            Pk = float(P[k])
            if Pk > accept * P1:
                accepted = True
            elif Pk < reject * P1 or Pk <= 0.0:
                break
            else:
                dmin = math.sqrt(min(((x[k] - c) ** 2).sum() for c in centres))
                if dmin / radius + Pk / P1 >= 1.0:
                    accepted = True
                else:
                    P[k] = 0.0
                    continue
            break
        if not accepted:
            break
        centres.append(x[k].copy())
        ratios.append(Pk / P1)
        last, Plast = x[k], Pk
    return np.array(centres), np.array(ratios)


def reference_aic_orders(u, y, rows=None, m_max=4, weights=None):
    """AIC of ARX(m) for m = 1..m_max, one weighted least-squares fit per order."""
    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    r = order._rows(len(y), rows, m_max)
    w = None if weights is None else np.asarray(weights, dtype=float)[r]
    n_eff = r.size if w is None else float(w.sum() ** 2 / (w ** 2).sum())
    aic = np.full(m_max + 1, np.nan)
    for m in range(1, m_max + 1):
        cols = [np.stack([y[r - l] for l in range(1, m + 1)], axis=1)]
        cols += [np.stack([u[r - l, q] for l in range(1, m + 1)], axis=1) for q in range(u.shape[1])]
        Phi = np.hstack(cols + [np.ones((r.size, 1))])
        _, mse = weighted_least_squares(Phi, y[r], w, w_min=0.0)
        aic[m] = n_eff * np.log(max(mse, 1e-300)) + 2 * Phi.shape[1]
    return aic


def reference_bin_argmax(values, edges):
    return np.array([lo + int(np.argmax(values[lo:hi])) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo])


# -- data ------------------------------------------------------------------------------------
def _operating_points(seed=0, K=6000):
    """Three signals held at operating points with noise and transients between them (as a
    drive's input, speed and current): clusters that are not round blobs."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(0, 1, (12, 3)) * [50.0, 600.0, 5.0]
    z = np.repeat(levels, K // 12, axis=0)
    for k in range(1, z.shape[0]):        # first-order transients between the held levels
        z[k] = z[k - 1] + 0.05 * (z[k] - z[k - 1])
    return z + rng.normal(0, 0.01, z.shape) * [50.0, 600.0, 5.0]


def _blobs(seed=1):
    rng = np.random.default_rng(seed)
    return np.vstack([rng.normal(c, 0.05, (500, 3)) for c in rng.uniform(0, 1, (5, 3))])


# -- clustering ------------------------------------------------------------------------------
@pytest.mark.parametrize("data", [_operating_points, _blobs])
def test_clustering_equals_float64_reference_at_every_radius(data):
    z = data()
    prepared = ClusteringData(z, max_points=1500)
    counts = set()
    for r in np.round(np.arange(0.6, 0.0999, -0.05), 4):
        fast = prepared.cluster(float(r))
        centres, ratios = reference_clustering(z, float(r), max_points=1500)
        np.testing.assert_array_equal(fast.centres, centres)      # the same points, in the same order
        np.testing.assert_allclose(fast.potential_ratio, ratios, rtol=1e-12, atol=0)
        counts.add(fast.n_clusters)
    assert len(counts) >= 3          # the radii tested give different numbers of clusters


def test_kernel_sum_bound_holds():
    z = _operating_points(seed=3)
    lo, hi = minmax(z)
    ks = KernelSums((z[::3] - lo) / (hi - lo))
    for alpha in (4 / 0.6 ** 2, 4 / 0.25 ** 2, 4 / 0.1 ** 2, 4 / 0.05 ** 2):
        approx, err = ks.approximate(alpha)
        exact = ks.exact(alpha, np.arange(ks.x.shape[0]))
        assert np.all(np.abs(approx - exact) <= err)
        assert np.all(err <= 1e-3 * exact + 1e-3)   # tight enough to decide most maxima


# -- least squares ---------------------------------------------------------------------------
@pytest.mark.parametrize("K", [4000, 40_000])       # one QR, and the QR by blocks
def test_subset_least_squares_equals_direct_solve_on_every_subset(K):
    rng = np.random.default_rng(0)
    speed = 600 + 20 * np.cumsum(rng.normal(0, 0.05, K))          # rpm-sized, slowly varying
    cur = 2 + 0.3 * rng.standard_normal(K)
    Phi = np.column_stack([speed, cur, np.roll(cur, 1), rng.standard_normal(K), np.ones(K)])
    y = Phi @ [0.98, 0.5, -0.2, 0.1, 3.0] + 0.01 * rng.standard_normal(K)
    w = rng.uniform(0, 1, K) ** 3                                 # membership-like, many below w_min
    ls = SubsetLeastSquares(Phi, y, w, w_min=1e-3)
    for mask in range(1, 2 ** Phi.shape[1]):
        cols = [c for c in range(Phi.shape[1]) if mask >> c & 1]
        theta, mse = ls.solve(cols)
        theta_ref, mse_ref = weighted_least_squares(Phi[:, cols], y, w, 1e-3)
        np.testing.assert_allclose(theta, theta_ref, rtol=1e-9, atol=1e-12 * np.abs(theta_ref).max())
        assert mse == pytest.approx(mse_ref, rel=1e-9)
    with pytest.raises(ValueError, match="usable rows"):
        SubsetLeastSquares(Phi[:3], y[:3])


def test_aic_orders_equal_one_fit_per_order():
    rng = np.random.default_rng(2)
    K = 3000
    u = rng.standard_normal((K, 2))
    y = np.zeros(K)
    for k in range(2, K):
        y[k] = 1.2 * y[k - 1] - 0.5 * y[k - 2] + u[k - 1, 0] - 0.3 * u[k - 2, 1] + 0.5
    y += 0.05 * rng.standard_normal(K)
    rows = np.flatnonzero(rng.uniform(size=K) < 0.6)
    for weights in (None, rng.uniform(0.1, 1, K)):
        np.testing.assert_allclose(order.aic_orders(u, y, rows, 4, weights),
                                   reference_aic_orders(u, y, rows, 4, weights), rtol=1e-9, equal_nan=True)


def test_identify_multimodel_equals_the_direct_path(monkeypatch):
    """The whole pipeline (radius tuned to a target, order tests, AIC coupling) against the
    same pipeline on the reference clustering, direct solves and one fit per order."""
    rng = np.random.default_rng(4)
    K = 9000
    u = np.repeat(rng.uniform(0, 1, K // 300), 300)[:, None] + 0.02 * rng.standard_normal((K, 1))
    y = np.zeros((K, 2))
    for k in range(1, K):
        a = 0.95 if u[k - 1, 0] < 0.5 else 0.8        # two regimes
        y[k, 0] = a * y[k - 1, 0] + (1 - a) * 2 * u[k - 1, 0]
        y[k, 1] = 0.9 * y[k - 1, 1] + 0.1 * y[k - 1, 0] + 0.05 * u[k - 1, 0]
    y += 0.002 * rng.standard_normal(y.shape)
    opts = IdentificationOptions(target_clusters=3, coupling="aic", weight_radius=2.0, skip=100, max_points=1500)
    fast = identify_multimodel(u, y, 0.01, opts)

    class ReferenceClusteringData(ClusteringData):
        def __init__(self, z, max_points=5000):
            super().__init__(z, max_points)
            self.z, self.max_points = z, max_points

        def cluster(self, radius=0.5, squash=1.5, accept=0.5, reject=0.15, max_clusters=100):
            C, ratios = reference_clustering(self.z, radius, squash, accept, reject, self.max_points, max_clusters)
            return ClusteringResult(C, self.z_min + C * (self.z_max - self.z_min), self.z_min, self.z_max,
                                    float(radius), ratios, self.kernel.x.shape[0])

    direct_fit = pipeline._fit
    monkeypatch.setattr(pipeline, "ClusteringData", ReferenceClusteringData)
    monkeypatch.setattr(pipeline, "_fit",
                        lambda u, y, j, s, w, o, first, pool=None: direct_fit(u, y, j, s, w, o, first))
    monkeypatch.setattr(order, "aic_orders", reference_aic_orders)
    ref = identify_multimodel(u, y, 0.01, opts)

    assert fast.model.n_models == ref.model.n_models >= 2
    assert fast.structures == ref.structures
    orders = lambda res: [[t["order"] for t in row] for row in res.order_tests]  # noqa: E731
    assert orders(fast) == orders(ref)
    np.testing.assert_array_equal(fast.model.validity.centres, ref.model.validity.centres)
    for a, b in zip(fast.model.models, ref.model.models):
        for name in "ABD":
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.fit_mse, ref.fit_mse, rtol=1e-9)


# -- activity calibration --------------------------------------------------------------------
def test_bin_argmax_equals_argmax_per_bin():
    rng = np.random.default_rng(5)
    v = np.round(rng.standard_normal(10_007), 1)           # many ties inside bins
    for nb in (1, 7, 2000, 10_007, 20_000):
        edges = np.linspace(0, v.size, min(nb, v.size) + 1).astype(int)
        np.testing.assert_array_equal(_bin_argmax(v, edges), reference_bin_argmax(v, edges))
    edges = np.array([0, 0, 3, 3, 3, 10])                   # empty bins are skipped
    np.testing.assert_array_equal(_bin_argmax(v[:10], edges), reference_bin_argmax(v[:10], edges))
    w = v.copy()
    w[[5, 500]] = np.nan
    edges = np.linspace(0, w.size, 101).astype(int)
    np.testing.assert_array_equal(_bin_argmax(w, edges), reference_bin_argmax(w, edges))


def test_presorted_activity_calibration_equals_sorting_each_fold():
    rng = np.random.default_rng(6)
    stats, envs = [], {0.1: [], 0.4: []}
    for i in range(4):
        K = 3000 + 500 * i
        a = np.abs(rng.standard_normal((K, 2))).cumsum(axis=0) % 3.0
        stats.append(0.2 + 0.5 * a + 0.1 * rng.standard_normal((K, 2)) ** 2)
        envs[0.1].append(a)
        envs[0.4].append(0.8 * a + 0.1)
    table = SortedActivity(stats, envs)
    for idx in ([0, 1, 2, 3], [1, 2, 3], [0, 2, 3], [0, 1, 3]):
        part = {d: [e[k] for k in idx] for d, e in envs.items()}
        direct = activity_thresholds_for_rate([stats[k] for k in idx], part, 0.01, 0.5, 2.0, 0.5)
        fast = activity_thresholds_for_rate([stats[k] for k in idx], part, 0.01, 0.5, 2.0, 0.5, (table, idx))
        for x, y in zip(direct[:3], fast[:3]):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=0)
    # the table's columns are the concatenated samples in activity order
    s, a = table.columns(0.4, 1, [2])
    assert np.all(np.diff(a) >= 0)
    np.testing.assert_array_equal(np.sort(s), np.sort(stats[2][:, 1]))
    b_sorted, g_sorted = calibrate_activity(s[:, None], a[:, None], 1.0, 0.5, 500)
    b_raw, g_raw = calibrate_activity(stats[2][:, 1:], envs[0.4][2][:, 1:], 1.0, 0.5, 500)
    np.testing.assert_allclose([b_sorted[0], g_sorted[0]], [b_raw[0], g_raw[0]], rtol=1e-12)
