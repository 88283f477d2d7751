"""Membership-weighted recursive least squares with forgetting (docs/method.md §3.3) and batch WLS.

Weighted RLS, target ``y(k)``, regressor ``φ(k)``, weight ``w_k`` (cluster membership)::

    g(k) = P(k−1) φ(k) / (λ/w_k + φ(k)ᵀ P(k−1) φ(k))
    θ(k) = θ(k−1) + g(k) (y(k) − φ(k)ᵀ θ(k−1))
    P(k) = (P(k−1) − g(k) φ(k)ᵀ P(k−1)) / λ

updates are skipped when ``w_k < w_min`` (10⁻³).  With ``λ = 1`` this is the weighted least
squares solution with the prior ``θ(0)``, ``P(0)`` (docs/method.md §3: λ = 0.995 winds up under
membership weights during weakly exciting holds, so λ = 1 or ≥ 0.9999 is used).
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["weighted_rls", "weighted_least_squares", "SubsetLeastSquares"]


@njit(cache=True)
def _rls(Phi, y, w, lam, P, theta, w_min):
    n = Phi.shape[1]
    g = np.empty(n)
    Pphi = np.empty(n)
    for k in range(Phi.shape[0]):
        wk = w[k]
        if wk < w_min:
            continue
        phi = Phi[k]
        denom = lam / wk
        for a in range(n):
            s = 0.0
            for b in range(n):
                s += P[a, b] * phi[b]
            Pphi[a] = s
            denom += phi[a] * s
        err = y[k]
        for a in range(n):
            err -= phi[a] * theta[a]
        for a in range(n):
            g[a] = Pphi[a] / denom
            theta[a] += g[a] * err
        for a in range(n):
            for b in range(n):
                P[a, b] = (P[a, b] - g[a] * Pphi[b]) / lam
        # keep P symmetric against round-off drift over 10⁵ updates
        for a in range(n):
            for b in range(a + 1, n):
                s = 0.5 * (P[a, b] + P[b, a])
                P[a, b] = s
                P[b, a] = s
    return theta, P


def weighted_rls(Phi: np.ndarray, y: np.ndarray, w: np.ndarray | None = None, lam: float = 1.0,
                 P0: float | np.ndarray = 1e4, theta0: np.ndarray | None = None,
                 w_min: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Run weighted RLS over the rows of ``Phi`` (K, n) with targets ``y`` (K,).

    Parameters
    ----------
    w : (K,) weights in [0, 1] (default all 1).
    lam : forgetting factor in (0, 1].
    P0 : initial covariance (scalar × I or an (n, n) matrix), default 10⁴ I.
    theta0 : initial parameters (default 0).
    w_min : updates with ``w_k < w_min`` are skipped.

    Returns ``(theta, P)``.
    """
    Phi = np.ascontiguousarray(Phi, dtype=float)
    y = np.ascontiguousarray(y, dtype=float).reshape(-1)
    if Phi.ndim != 2 or Phi.shape[0] != y.shape[0]:
        raise ValueError(f"`Phi` {Phi.shape} and `y` {y.shape}: need (K, n) and (K,)")
    n = Phi.shape[1]
    w = np.ones(y.shape[0]) if w is None else np.ascontiguousarray(w, dtype=float).reshape(-1)
    if w.shape != y.shape or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValueError("`w`: expected K finite non-negative weights")
    if not 0 < lam <= 1:
        raise ValueError(f"`lam` = {lam}: forgetting factor must be in (0, 1]")
    P = np.eye(n) * float(P0) if np.ndim(P0) == 0 else np.array(P0, dtype=float)
    if P.shape != (n, n):
        raise ValueError(f"`P0`: shape {P.shape}, expected ({n}, {n})")
    theta = np.zeros(n) if theta0 is None else np.array(theta0, dtype=float).reshape(n)
    return _rls(Phi, y, w, float(lam), P, theta, float(w_min))


def weighted_least_squares(Phi: np.ndarray, y: np.ndarray, w: np.ndarray | None = None,
                           w_min: float = 1e-3) -> tuple[np.ndarray, float]:
    """Batch WLS ``argmin Σ w_k (y_k − φ_kᵀθ)²`` over rows with ``w_k >= w_min`` (the λ = 1
    limit of :func:`weighted_rls` without prior).  Columns are scaled before the SVD solve
    so that rpm-sized and unit-sized regressors are equally well conditioned.

    Returns ``(theta, weighted mean squared residual)``.
    """
    Phi = np.asarray(Phi, dtype=float)
    y = np.asarray(y, dtype=float).reshape(-1)
    w = np.ones(y.shape[0]) if w is None else np.asarray(w, dtype=float).reshape(-1)
    keep = w >= w_min
    if keep.sum() < Phi.shape[1]:
        raise ValueError(f"weighted_least_squares: {int(keep.sum())} usable rows for "
                         f"{Phi.shape[1]} parameters")
    sw = np.sqrt(w[keep])
    A = Phi[keep] * sw[:, None]
    b = y[keep] * sw
    scale = np.sqrt((A * A).mean(axis=0))
    scale = np.where(scale > 0, scale, 1.0)
    theta, *_ = np.linalg.lstsq(A / scale, b, rcond=None)
    theta = theta / scale
    res = y[keep] - Phi[keep] @ theta
    mse = float((w[keep] * res ** 2).sum() / w[keep].sum())
    return theta, mse


def _tall_qr_r(M: np.ndarray, rows: int = 8192) -> np.ndarray:
    """``R`` of ``M = Q R`` for a tall matrix, by blocks (TSQR): the ``R`` of each block of
    ``rows`` rows, stacked, factored again.  The same ``R`` as one Householder QR up to the signs
    of its rows (which no least-squares solution on ``[R, r]`` sees), at a few times the speed:
    each block stays in cache."""
    if M.shape[0] <= 2 * rows:
        return np.linalg.qr(M, mode="r")
    return np.linalg.qr(np.vstack([np.linalg.qr(M[i:i + rows], mode="r") for i in range(0, M.shape[0], rows)]),
                        mode="r")


class SubsetLeastSquares:
    """:func:`weighted_least_squares` on column subsets of one regressor matrix, from one QR.

    The rows kept (``w_k >= w_min``), the weights and the column scaling are those of
    :func:`weighted_least_squares`; the scaled weighted matrix with the target appended,
    ``[A/s, b] = Q R``, is factored once (Householder QR, ``O(K n²)``), and each subset ``S``
    of columns is then solved on the small triangle: ``‖A_S θ − b‖ = ‖R[:, S] θ_s − r‖`` with
    ``r`` the last column of ``R`` (``Q`` has orthonormal columns spanning both; ``R`` by blocks,
    :func:`_tall_qr_r`), so the
    solution and the weighted residual are those of the full problem, at ``O(n³)`` per
    subset.  The SVD cut-off is the one ``np.linalg.lstsq`` applies to the full matrix
    (``max(K, |S|)·eps`` of the largest singular value), so rank decisions agree too.

    Parameters
    ----------
    Phi : (K, n) array
        Every column any subset may use.
    y, w, w_min
        As :func:`weighted_least_squares`.

    Raises
    ------
    ValueError
        Fewer usable rows than columns.
    """

    def __init__(self, Phi: np.ndarray, y: np.ndarray, w: np.ndarray | None = None, w_min: float = 1e-3):
        Phi = np.asarray(Phi, dtype=float)
        y = np.asarray(y, dtype=float).reshape(-1)
        w = np.ones(y.shape[0]) if w is None else np.asarray(w, dtype=float).reshape(-1)
        keep = w >= w_min
        self.rows = int(keep.sum())
        if self.rows < Phi.shape[1]:
            raise ValueError(f"weighted_least_squares: {self.rows} usable rows for {Phi.shape[1]} parameters")
        sw = np.sqrt(w[keep])
        n = Phi.shape[1]
        M = np.empty((self.rows, n + 1))
        np.multiply(Phi[keep], sw[:, None], out=M[:, :n])
        scale = np.sqrt((M[:, :n] * M[:, :n]).mean(axis=0))
        self.scale = np.where(scale > 0, scale, 1.0)
        M[:, :n] /= self.scale
        np.multiply(y[keep], sw, out=M[:, n])
        R = _tall_qr_r(M)
        self._R = R[:, :-1]
        self._r = R[:, -1]
        self._wsum = float(w[keep].sum())

    def solve(self, columns) -> tuple[np.ndarray, float]:
        """``(theta, weighted mean squared residual)`` of the columns ``columns`` (indices into
        ``Phi``), as :func:`weighted_least_squares` on ``Phi[:, columns]``."""
        cols = np.asarray(columns, dtype=int)
        if self.rows < cols.size:
            raise ValueError(f"weighted_least_squares: {self.rows} usable rows for {cols.size} parameters")
        Rs = self._R[:, cols]
        rcond = np.finfo(float).eps * max(self.rows, cols.size)
        theta_s, *_ = np.linalg.lstsq(Rs, self._r, rcond=rcond)
        res = Rs @ theta_s - self._r
        return theta_s / self.scale[cols], float(res @ res) / self._wsum
