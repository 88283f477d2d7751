"""Model-order estimation: instrumental determinant ratio with an AIC fallback (docs/method.md §3.2).

Per output ``y`` and input ``u`` (single input), both normalised to zero mean and unit
variance over the rows used, for ``m = 1..m_max``::

    φ_m(k) = [y(k−1) … y(k−m), u(k−1) … u(k−m), 1]ᵀ          (2m+1)
    ζ_m(k) = [u(k−1) … u(k−2m), 1]ᵀ                           (instruments: delayed inputs)
    Q_m    = (1/|K|) Σ_k ζ_m(k) φ_m(k)ᵀ,     RDI(m) = |det Q_m| / |det Q_{m+1}|

``Q_{m+1}`` becomes nearly singular once ``m+1`` exceeds the true order, so ``RDI`` jumps at
the true order: ``n̂ = min{m : RDI(m) ≥ κ · max_{0≤l<m} RDI(l)}`` with ``RDI(0) := 1``,
``κ = 10`` (Woodside 1971; Wellstead 1978; Young et al. 1980).

When no ``m`` passes the κ-test, or when the determinant ratios are numerically
meaningless (instrument covariance below ``det_floor`` in log-determinant per dimension,
which happens with slowly varying, strongly collinear inputs such as a held APRBS),
the order is the minimiser of ``AIC(m) = K ln V(m) + 2 n_par(m)`` over weighted least-squares
ARX(m) fits (Ljung 1999), the "general procedure" fallback of docs/method.md §3.2.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .rls import SubsetLeastSquares

__all__ = ["OrderEstimate", "determinant_ratios", "aic_orders", "estimate_order"]


@dataclass
class OrderEstimate:
    """Result of :func:`estimate_order`: ``order``, the deciding ``method`` (``"rdi"`` or
    ``"aic"``), ``rdi`` (index m = 0..m_max, RDI(0) = 1), ``aic`` (index 1..m_max, first entry
    NaN) and ``reason`` when the fallback was taken."""

    order: int
    method: str
    rdi: np.ndarray
    aic: np.ndarray
    reason: str = ""
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"order": int(self.order), "method": self.method,
                "rdi": [None if not np.isfinite(v) else float(v) for v in self.rdi],
                "aic": [None if not np.isfinite(v) else float(v) for v in self.aic],
                "reason": self.reason}


def _rows(K: int, rows: np.ndarray | None, first: int) -> np.ndarray:
    rows = np.arange(K) if rows is None else np.asarray(rows)
    if rows.dtype == bool:
        rows = np.flatnonzero(rows)
    return rows[rows >= first]


def _lagmat(x: np.ndarray, rows: np.ndarray, lags: range) -> np.ndarray:
    """Columns ``x(k − l)`` for ``l`` in ``lags``, one row per ``k`` in ``rows`` (one gather)."""
    return x[rows[:, None] - np.asarray(lags, dtype=int)[None, :]]


def determinant_ratios(u: np.ndarray, y: np.ndarray, rows: np.ndarray | None = None,
                       m_max: int = 4, form: str = "raw") -> tuple[np.ndarray, float]:
    """``RDI(m)`` for m = 0..m_max (RDI(0) = 1), and the per-dimension log-determinant of the
    instrument covariance ``(1/K) Σ ζ ζᵀ`` for the largest instrument set (excitation
    diagnostic: 0 for white input, very negative for slowly varying, collinear inputs).

    ``form="raw"`` is the ratio of docs/method.md §3.2.  ``form="canonical"`` replaces ``|det Q_m|`` by
    ``|det Q_m| / sqrt(det R_ζζ det R_φφ)`` on mean-removed columns (the product of the
    canonical correlations between instruments and regressors, in [0, 1]): the ratio then no
    longer grows merely because consecutive lags are collinear (fast sampling of slow
    dynamics), only because an extra lag is linearly dependent.
    """
    if form not in ("raw", "canonical"):
        raise ValueError(f"`form` = {form!r}: expected 'raw' or 'canonical'")
    u = np.asarray(u, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1)
    r = _rows(len(y), rows, 2 * (m_max + 1))
    if r.size < 4 * (m_max + 2):
        raise ValueError(f"determinant_ratios: {r.size} usable rows is too few for m_max = {m_max}")
    # zero mean, unit variance over the rows used
    un = (u - u[r].mean()) / (u[r].std() or 1.0)
    yn = (y - y[r].mean()) / (y[r].std() or 1.0)
    logdet = np.full(m_max + 2, np.nan)
    ones = np.ones((r.size, 1))
    zeta = None
    # every lag matrix below is the first columns of these two
    y_lags = _lagmat(yn, r, range(1, m_max + 2))
    u_lags = _lagmat(un, r, range(1, 2 * (m_max + 1) + 1))
    for m in range(1, m_max + 2):
        phi = np.hstack([y_lags[:, :m], u_lags[:, :m]])
        zeta = u_lags[:, :2 * m]
        if form == "raw":
            phi = np.hstack([phi, ones])
            zeta = np.hstack([zeta, ones])
            sign, ld = np.linalg.slogdet(zeta.T @ phi / r.size)
            logdet[m] = ld if sign != 0 else -np.inf
        else:
            phi = phi - phi.mean(axis=0)
            zeta = zeta - zeta.mean(axis=0)
            sign, ld = np.linalg.slogdet(zeta.T @ phi / r.size)
            _, lz = np.linalg.slogdet(zeta.T @ zeta / r.size)
            _, lp = np.linalg.slogdet(phi.T @ phi / r.size)
            logdet[m] = ld - 0.5 * (lz + lp) if sign != 0 else -np.inf
    rdi = np.ones(m_max + 1)
    for m in range(1, m_max + 1):
        rdi[m] = np.exp(np.clip(logdet[m] - logdet[m + 1], -700, 700))
    sign, ld = np.linalg.slogdet(zeta.T @ zeta / r.size)
    excitation = ld / zeta.shape[1] if sign > 0 else -np.inf
    return rdi, float(excitation)


def aic_orders(u: np.ndarray, y: np.ndarray, rows: np.ndarray | None = None, m_max: int = 4,
               weights: np.ndarray | None = None) -> np.ndarray:
    """``AIC(m) = K ln V(m) + 2(2m+1)`` for ARX(m, m) + constant fitted by (weighted) LS on
    the same rows for every m; index 0 is NaN."""
    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    y = np.asarray(y, dtype=float).reshape(-1)
    r = _rows(len(y), rows, m_max)
    w = None if weights is None else np.asarray(weights, dtype=float)[r]
    aic = np.full(m_max + 1, np.nan)
    n_eff = r.size if w is None else float(w.sum() ** 2 / (w ** 2).sum())
    # ARX(m) uses the first m lags of every signal of ARX(m_max): one QR, a column subset per m
    q_in = u.shape[1]
    cols = [_lagmat(y, r, range(1, m_max + 1))] + [_lagmat(u[:, q], r, range(1, m_max + 1)) for q in range(q_in)]
    ls = SubsetLeastSquares(np.hstack(cols + [np.ones((r.size, 1))]), y[r], w, w_min=0.0)
    for m in range(1, m_max + 1):
        use = [g * m_max + l for g in range(1 + q_in) for l in range(m)] + [(1 + q_in) * m_max]
        _, mse = ls.solve(use)
        aic[m] = n_eff * np.log(max(mse, 1e-300)) + 2 * len(use)
    return aic


def estimate_order(u: np.ndarray, y: np.ndarray, rows: np.ndarray | None = None, m_max: int = 4,
                   kappa: float = 10.0, method: str = "rdi", weights: np.ndarray | None = None,
                   det_floor: float = -12.0, form: str = "raw") -> OrderEstimate:
    """Order of the ARX model of ``y`` driven by ``u`` on ``rows`` (docs/method.md §3.2).

    Parameters
    ----------
    method : ``"rdi"`` (determinant ratio, AIC fallback) or ``"aic"`` (AIC only).
    kappa : jump factor of the RDI rule (10).
    det_floor : if the per-dimension log-determinant of the instrument covariance is below
        this (default −12), the delayed inputs are too collinear for the determinant ratios to
        mean anything (a held APRBS) and the AIC decides.
    weights : optional weights for the AIC fits (cluster memberships).
    form : ``"raw"`` (docs/method.md §3.2) or ``"canonical"`` (scale-free, see :func:`determinant_ratios`).
    """
    if method not in ("rdi", "aic"):
        raise ValueError(f"`method` = {method!r}: expected 'rdi' or 'aic'")
    if int(m_max) < 1:
        raise ValueError(f"`m_max` = {m_max}: must be >= 1")
    u = np.asarray(u, dtype=float)
    multi_input = u.ndim == 2 and u.shape[1] > 1
    aic = aic_orders(u, y, rows, m_max, weights)
    aic_order = int(np.nanargmin(aic))
    rdi = np.full(m_max + 1, np.nan)
    if method == "aic":
        return OrderEstimate(aic_order, "aic", rdi, aic, "AIC requested")
    if multi_input:
        return OrderEstimate(aic_order, "aic", rdi, aic, "RDI is defined for one input; AIC used")
    rdi, excitation = determinant_ratios(u.reshape(-1), y, rows, m_max, form)
    info = {"instrument_logdet_per_dim": excitation, "form": form}
    if not np.isfinite(excitation) or excitation < det_floor or not np.all(np.isfinite(rdi)):
        return OrderEstimate(aic_order, "aic", rdi, aic,
                             f"instruments (delayed inputs) nearly collinear: log|det R_zeta|/dim = "
                             f"{excitation:.1f} < {det_floor}; AIC used", info)
    for m in range(1, m_max + 1):
        if rdi[m] >= kappa * np.max(rdi[:m]):
            return OrderEstimate(m, "rdi", rdi, aic, "", info)
    return OrderEstimate(aic_order, "aic", rdi, aic, f"no RDI jump >= {kappa}; AIC used", info)
