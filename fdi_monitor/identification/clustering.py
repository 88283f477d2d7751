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

__all__ = ["ClusteringResult", "subtractive_clustering", "minmax"]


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
    """
    z = np.asarray(z, dtype=float)
    if z.ndim != 2 or z.shape[0] < 2:
        raise ValueError(f"`z`: expected a (K >= 2, d) array, got shape {z.shape}")
    if not np.all(np.isfinite(z)):
        raise ValueError("`z`: contains NaN or Inf")
    if not (0 < radius <= 1.0 and math.isfinite(radius)):
        raise ValueError(f"`radius` = {radius}: must be in (0, 1] (normalised units)")
    if not squash > 0:
        raise ValueError(f"`squash` = {squash}: must be > 0")
    if not 0 < reject < accept <= 1:
        raise ValueError(f"`accept` = {accept}, `reject` = {reject}: need 0 < reject < accept <= 1")
    if int(max_points) < 2:
        raise ValueError(f"`max_points` = {max_points}: must be >= 2")
    lo, hi = minmax(z)
    lo = lo if z_min is None else np.asarray(z_min, dtype=float)
    hi = hi if z_max is None else np.asarray(z_max, dtype=float)
    idx = np.unique(np.linspace(0, z.shape[0] - 1, min(int(max_points), z.shape[0])).round().astype(int))
    x = (z[idx] - lo) / (hi - lo)
    alpha = 4.0 / radius ** 2
    beta = 4.0 / (squash * radius) ** 2
    # potentials in chunks (K² kernel evaluations)
    P = np.zeros(x.shape[0])
    for s in range(0, x.shape[0], 1000):
        P[s:s + 1000] = np.exp(-alpha * _sq_dist_rows(x[s:s + 1000], x)).sum(axis=1)
    k1 = int(np.argmax(P))
    P1 = float(P[k1])
    centres = [x[k1].copy()]
    ratios = [1.0]
    last, Plast = x[k1], P1
    while len(centres) < max_clusters:
        P = P - Plast * np.exp(-beta * ((x - last) ** 2).sum(axis=1))
        P = np.maximum(P, 0.0)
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
                    P[k] = 0.0       # reject this candidate, test the next one without revising
                    continue
            break
        if not accepted:
            break
        centres.append(x[k].copy())
        ratios.append(Pk / P1)
        last, Plast = x[k], Pk
    C = np.array(centres)
    return ClusteringResult(centres=C, centres_raw=lo + C * (hi - lo), z_min=lo, z_max=hi,
                            radius=float(radius), potential_ratio=np.array(ratios), n_points=x.shape[0])
