"""Chiu subtractive clustering (docs/method.md §3.1; Chiu 1994, as in MATLAB ``subclust``).

Data ``z_k ∈ R^d`` are min–max normalised to [0, 1] per dimension; potentials
``P_k = Σ_j exp(−α‖z_k − z_j‖²)`` with ``α = 4/r_a²``; the highest-potential point becomes a
centre, potentials are revised with ``β = 4/r_b²`` (``r_b = η r_a``), and candidates are
accepted / rejected with the ratios ``ε̄`` / ``ε̲`` and the distance criterion
``d_min/r_a + P*/P_1* ≥ 1``.  The cost is O(K²), so the data are subsampled (evenly spaced
indices, deterministic) to at most ``max_points`` points.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ClusteringResult", "ClusteringData", "KernelSums", "subtractive_clustering", "minmax"]


def minmax(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column min and max; a constant column gets ``max = min + 1`` (no division by 0)."""
    z = np.asarray(z, dtype=float)
    lo, hi = z.min(axis=0), z.max(axis=0)
    hi = np.where(hi > lo, hi, lo + 1.0)
    return lo, hi


@dataclass
class ClusteringResult:
    """Centres in normalised coordinates (``centres``, (N, d)) and in data units
    (``centres_raw``), the normalisation ``z_min``/``z_max``, the radius ``r_a`` and the
    potential of each accepted centre relative to the first (``potential_ratio``)."""

    centres: np.ndarray
    centres_raw: np.ndarray
    z_min: np.ndarray
    z_max: np.ndarray
    radius: float
    potential_ratio: np.ndarray
    n_points: int

    @property
    def n_clusters(self) -> int:
        return self.centres.shape[0]

    @property
    def alpha(self) -> float:
        return 4.0 / self.radius ** 2

    def normalise(self, z: np.ndarray) -> np.ndarray:
        return (np.asarray(z, dtype=float) - self.z_min) / (self.z_max - self.z_min)

    def memberships(self, z: np.ndarray) -> np.ndarray:
        """``μ_i(z) = exp(−α‖z − c_i‖²)`` for raw data ``z`` (K, d) → (K, N)."""
        zn = self.normalise(np.atleast_2d(z))
        d2 = ((zn[:, None, :] - self.centres[None, :, :]) ** 2).sum(axis=2)
        return np.exp(-self.alpha * d2)

    def labels(self, z: np.ndarray) -> np.ndarray:
        """Hard cluster label ``argmax_i μ_i`` (nearest centre)."""
        zn = self.normalise(np.atleast_2d(z))
        d2 = ((zn[:, None, :] - self.centres[None, :, :]) ** 2).sum(axis=2)
        return np.argmin(d2, axis=1)


def _sq_dist_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T, 0.0)


# Bound on |P̃_k − P_k| of KernelSums.approximate, per kernel term and relative to P̃_k: the
# squared distances and α·d² rounded to float32 (3 units of 2⁻²⁴ on the exponent t, an error
# of at most t·e^{-t}·3·2⁻²⁴ ≤ 3·2⁻²⁴/e per term), numpy's float32 exp (within 4 ulp; 8 are
# allowed here) and float64 sums; doubled for safety.
_TERM_ERROR = 2.0 * 3.0 * 2.0 ** -24 / math.e
_RELATIVE_ERROR = 2.0 * (8.0 * 2.0 ** -23 + 600 * 2.0 ** -24) + 1e-12


class KernelSums:
    """Potentials ``P_k = Σ_j exp(−α‖x_k − x_j‖²)`` of one point set for several ``α``.

    The squared distances are computed once (float64, as :func:`subtractive_clustering`
    always did), kept in float32 blocks of the upper triangle, and every ``α`` costs one
    float32 exponential per pair (:meth:`approximate`, with a rigorous error bound);
    :meth:`exact` gives float64 potentials of a few points, the numbers of the direct
    computation.  Memory: ``2 n²`` bytes (50 MB for the default 5 000 points).
    """

    def __init__(self, x: np.ndarray, block: int = 512):
        self.x = np.ascontiguousarray(x, dtype=float)
        n = self.x.shape[0]
        self._xx = (self.x * self.x).sum(1)          # the terms of _sq_dist_rows, once
        self._xt = np.ascontiguousarray(self.x.T)
        self.edges = list(range(0, n, block)) + [n]
        self._blocks: dict[tuple[int, int], np.ndarray] = {}

    def _block(self, i: int, j: int) -> np.ndarray:
        b = self._blocks.get((i, j))
        if b is None:
            e = self.edges
            b = _sq_dist_rows(self.x[e[i]:e[i + 1]], self.x[e[j]:e[j + 1]]).astype(np.float32)
            self._blocks[(i, j)] = b
        return b

    def approximate(self, alpha: float) -> tuple[np.ndarray, np.ndarray]:
        """``(P̃, ε)``: potentials for ``alpha`` and a bound ``|P̃_k − P_k| ≤ ε_k``."""
        n = self.x.shape[0]
        P = np.zeros(n)
        a32 = np.float32(-alpha)
        e = self.edges
        nb = len(e) - 1
        for i in range(nb):
            for j in range(i, nb):
                t = np.multiply(self._block(i, j), a32)
                np.exp(t, out=t)
                P[e[i]:e[i + 1]] += t.sum(axis=1)
                if j != i:      # the lower triangle by symmetry: d(k, l) = d(l, k)
                    P[e[j]:e[j + 1]] += t.sum(axis=0)
        return P, n * _TERM_ERROR + _RELATIVE_ERROR * P

    def exact(self, alpha: float, rows: np.ndarray) -> np.ndarray:
        """float64 potentials of the points ``rows``."""
        rows = np.asarray(rows, dtype=int)
        d2 = np.maximum(self._xx[rows][:, None] + self._xx[None, :] - 2.0 * self.x[rows] @ self._xt, 0.0)
        return np.exp(-alpha * d2).sum(axis=1)


def _select_centres(kernel: KernelSums, radius: float, squash: float, accept: float, reject: float,
                    max_clusters: int) -> tuple[list[int], list[float]]:
    """Chiu's selection (module docstring) on bounded potentials: a point's potential is
    computed exactly only when its bound leaves it a candidate for the maximum.

    Returns the indices of the centres and their potential ratios.  The decisions are those
    of the algorithm on exact potentials: a point is passed over only when its upper bound is
    below another point's lower bound; every potential compared with a threshold, and every
    chosen centre's, is exact (float64), and the revisions ``P ← max(P − P*·e^{−β d²}, 0)``
    are monotone, so they keep the bounds."""
    x = kernel.x
    alpha = 4.0 / radius ** 2
    beta = 4.0 / (squash * radius) ** 2
    approx, err = kernel.approximate(alpha)
    lo, hi = approx - err, approx + err
    exact = np.zeros(x.shape[0], dtype=bool)
    revisions: list[np.ndarray] = []

    def settle(rows: np.ndarray) -> None:
        v = kernel.exact(alpha, rows)
        for r in revisions:
            v = np.maximum(v - r[rows], 0.0)
        lo[rows] = hi[rows] = v
        exact[rows] = True

    def argmax() -> int:
        while True:
            cand = np.flatnonzero(hi >= lo.max())
            todo = cand[~exact[cand]]
            if todo.size == 0:
                break
            settle(todo)
        vals = hi[cand]
        return int(cand[np.flatnonzero(vals == vals.max())[0]])   # the first, as np.argmax

    k1 = argmax()
    P1 = float(hi[k1])
    centres, ratios = [k1], [1.0]
    last, Plast = x[k1], P1
    while len(centres) < max_clusters:
        r = Plast * np.exp(-beta * ((x - last) ** 2).sum(axis=1))
        revisions.append(r)
        lo = np.maximum(lo - r, 0.0)
        hi = np.maximum(hi - r, 0.0)
        # rounding of the subtraction on approximate entries: widen them by a few ulp
        widen = 1e-12 * r * ~exact
        lo, hi = np.maximum(lo - widen, 0.0), hi + widen
        accepted = False
        while True:
            k = argmax()
            Pk = float(hi[k])
            if Pk > accept * P1:
                accepted = True
            elif Pk < reject * P1 or Pk <= 0.0:
                break
            else:
                dmin = math.sqrt(min(((x[k] - x[c]) ** 2).sum() for c in centres))
                if dmin / radius + Pk / P1 >= 1.0:
                    accepted = True
                else:
                    lo[k] = hi[k] = 0.0   # reject this candidate, test the next one without revising
                    continue
            break
        if not accepted:
            break
        centres.append(k)
        ratios.append(Pk / P1)
        last, Plast = x[k], Pk
    return centres, ratios


def _check_settings(radius: float, squash: float, accept: float, reject: float, max_points: int) -> None:
    if not (0 < radius <= 1.0 and math.isfinite(radius)):
        raise ValueError(f"`radius` = {radius}: must be in (0, 1] (normalised units)")
    if not squash > 0:
        raise ValueError(f"`squash` = {squash}: must be > 0")
    if not 0 < reject < accept <= 1:
        raise ValueError(f"`accept` = {accept}, `reject` = {reject}: need 0 < reject < accept <= 1")
    if int(max_points) < 2:
        raise ValueError(f"`max_points` = {max_points}: must be >= 2")


class ClusteringData:
    """The normalised, subsampled points of :func:`subtractive_clustering` and their kernel
    sums, prepared once for clusterings at several radii (:func:`fdi_monitor.identification.
    tune_radius`): ``cluster(r)`` equals ``subtractive_clustering(z, r, ...)``."""

    def __init__(self, z: np.ndarray, max_points: int = 5000, z_min: np.ndarray | None = None,
                 z_max: np.ndarray | None = None):
        z = np.asarray(z, dtype=float)
        if z.ndim != 2 or z.shape[0] < 2:
            raise ValueError(f"`z`: expected a (K >= 2, d) array, got shape {z.shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError("`z`: contains NaN or Inf")
        if int(max_points) < 2:
            raise ValueError(f"`max_points` = {max_points}: must be >= 2")
        lo, hi = minmax(z)
        self.z_min = lo if z_min is None else np.asarray(z_min, dtype=float)
        self.z_max = hi if z_max is None else np.asarray(z_max, dtype=float)
        idx = np.unique(np.linspace(0, z.shape[0] - 1, min(int(max_points), z.shape[0])).round().astype(int))
        self.kernel = KernelSums((z[idx] - self.z_min) / (self.z_max - self.z_min))

    def cluster(self, radius: float = 0.5, squash: float = 1.5, accept: float = 0.5, reject: float = 0.15,
                max_clusters: int = 100) -> ClusteringResult:
        _check_settings(radius, squash, accept, reject, 2)
        x = self.kernel.x
        centres, ratios = _select_centres(self.kernel, radius, squash, accept, reject, max_clusters)
        C = x[centres].copy()
        lo, hi = self.z_min, self.z_max
        return ClusteringResult(centres=C, centres_raw=lo + C * (hi - lo), z_min=lo, z_max=hi,
                                radius=float(radius), potential_ratio=np.array(ratios), n_points=x.shape[0])


def subtractive_clustering(z: np.ndarray, radius: float = 0.5, squash: float = 1.5,
                           accept: float = 0.5, reject: float = 0.15, max_points: int = 5000,
                           z_min: np.ndarray | None = None, z_max: np.ndarray | None = None,
                           max_clusters: int = 100) -> ClusteringResult:
    """Chiu's subtractive clustering (docs/method.md §3.1).

    Parameters
    ----------
    z : (K, d) array
        Data (raw units); normalised with ``z_min``/``z_max`` (default: the data range).
    radius : float
        Influence radius ``r_a`` in normalised units, in (0, 1]; default 0.5 in the literature; 0.15
        (docs/method.md §3.1) on the DFIM data (N = 6).
    squash : float
        ``η = r_b / r_a`` (Chiu 1.5; MATLAB 1.25).
    accept, reject : float
        Accept ratio ``ε̄`` (0.5) and reject ratio ``ε̲`` (0.15), ``0 < reject < accept <= 1``.
    max_points : int
        Subsample to at most this many evenly spaced points (cost O(K²)).
    max_clusters : int
        Safety bound on the number of centres.

    Notes
    -----
    The potentials ``P_k = Σ_j exp(−α‖z_k − z_j‖²)`` are first computed in float32 with a
    bound on their error (:class:`KernelSums`); only the points the bound cannot rule out of
    a maximum get their float64 potential, so the centres are those of the float64 algorithm
    (to the rounding of float64 sums) at about a sixth of the cost.
    """
    _check_settings(radius, squash, accept, reject, max_points)
    return ClusteringData(z, max_points, z_min, z_max).cluster(radius, squash, accept, reject, max_clusters)
