"""Prediction and simulation of a :class:`~fdi_monitor.multimodel.DecoupledMultiModel` on
measured data, and the NRMSE figures of docs/method.md §3.5, §3.

* **one-step-ahead**: every local model predicts ``ŷ_i(k | k−1)`` from the measured past
  (:func:`fdi_monitor.identification.arx.one_step_predict`), blended with the validities of
  the previous sample, ``ŷ(k) = Σ_i V_i(z(k−1)) ŷ_i(k)`` (strictly causal);
* **free run**: the local models run in parallel from ``u`` only (eqs. 5–7), started at their
  steady state for ``u(0)``; validities from the model's *own* output (``"own"``: ``V(k)``
  from ``[u(k), Σ_i V_i(k−1) y_i(k)]``) or from the *measured* output (``"measured"``).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from fdi_monitor.metrics import nrmse
from fdi_monitor.multimodel import DecoupledMultiModel

from .arx import affine_step, one_step_predict, selection_indices

__all__ = ["one_step_prediction", "free_run", "nrmse_report"]


def _validity_arrays(model: DecoupledMultiModel):
    v = model.validity
    if v is None:
        raise ValueError("the model has no validity definition (validity=None); pass V explicitly")
    is_y, idx = v.signal_index()
    return (np.ascontiguousarray(v.centres, dtype=float), float(v.alpha), v.z_min.astype(float),
            v.z_max.astype(float), is_y.astype(np.int64), idx.astype(np.int64))


def one_step_prediction(model: DecoupledMultiModel, u: np.ndarray, y: np.ndarray,
                        V: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Multi-model one-step-ahead prediction; returns ``(ŷ (K, p), V used (K, N))``."""
    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    y = np.asarray(y, dtype=float)
    if V is None:
        Vz = model.validity.validities(u, y)
        V = np.vstack([Vz[:1], Vz[:-1]])          # V(k−1): no use of y(k) to predict y(k)
    yhat = np.zeros((u.shape[0], model.n_outputs))
    for i, lm in enumerate(model.models):      # Σ_i V_i ŷ_i, one local model at a time
        yhat += V[:, i:i + 1] * one_step_predict(lm, u, y)
    return yhat, V


@njit(cache=True)
def _free_run(A, B, D, sel, u, y_meas, x0, centres, alpha, zmin, zmax, is_y, idx, own):
    K = u.shape[0]
    n = A.shape[0]
    N, p = sel.shape
    d = centres.shape[1]
    x = x0.copy()
    xn = np.empty(n)
    yi = np.empty((N, p))
    yhat = np.empty((K, p))
    Vout = np.empty((K, N))
    Vprev = np.full(N, 1.0 / N)
    ybar = np.empty(p)
    z = np.empty(d)
    logit = np.empty(N)
    for k in range(K):
        for i in range(N):
            for j in range(p):
                yi[i, j] = x[sel[i, j]]
        if own:
            for j in range(p):
                s = 0.0
                for i in range(N):
                    s += Vprev[i] * yi[i, j]
                ybar[j] = s
        else:
            for j in range(p):
                ybar[j] = y_meas[k, j]
        for c in range(d):
            raw = ybar[idx[c]] if is_y[c] else u[k, idx[c]]
            z[c] = (raw - zmin[c]) / (zmax[c] - zmin[c])
        mx = -1e300
        for i in range(N):
            s = 0.0
            for c in range(d):
                t = z[c] - centres[i, c]
                s += t * t
            logit[i] = -alpha * s
            if logit[i] > mx:
                mx = logit[i]
        tot = 0.0
        for i in range(N):
            logit[i] = np.exp(logit[i] - mx)
            tot += logit[i]
        for i in range(N):
            Vprev[i] = logit[i] / tot
            Vout[k, i] = Vprev[i]
        for j in range(p):
            s = 0.0
            for i in range(N):
                s += Vprev[i] * yi[i, j]
            yhat[k, j] = s
        affine_step(A, B, D, x, u[k], xn)
        if not np.isfinite(x).all() or np.abs(x).max() > 1e15:
            # diverging model (unstable free run): mark the rest as undefined
            yhat[k + 1:, :] = np.nan
            Vout[k + 1:, :] = np.nan
            break
    return yhat, Vout


def free_run(model: DecoupledMultiModel, u: np.ndarray, y: np.ndarray | None = None,
             validity_source: str = "own") -> tuple[np.ndarray, np.ndarray]:
    """Free-run simulation with validities from the model's own output (``"own"``) or from the
    measured ``y`` (``"measured"``); returns ``(ŷ (K, p), V (K, N))``."""
    if validity_source not in ("own", "measured"):
        raise ValueError(f"`validity_source` = {validity_source!r}: expected 'own' or 'measured'")
    u = np.ascontiguousarray(np.asarray(u, dtype=float).reshape(len(u), -1))
    K = u.shape[0]
    if validity_source == "measured":
        if y is None:
            raise ValueError("`y` is required with validity_source='measured'")
        y = np.ascontiguousarray(y, dtype=float)
    else:
        y = np.zeros((K, model.n_outputs))
    st = model.stacked()
    sel = np.stack([st["offsets"][i] + selection_indices(lm.C) for i, lm in enumerate(model.models)]
                   ).astype(np.int64)
    x0 = np.concatenate([lm.steady_state(u[0]) for lm in model.models])
    centres, alpha, zmin, zmax, is_y, idx = _validity_arrays(model)
    return _free_run(np.ascontiguousarray(st["A"]), np.ascontiguousarray(st["B"]), st["D"].copy(), sel, u, y,
                     x0, centres, alpha, zmin, zmax, is_y, idx, validity_source == "own")


def nrmse_report(model: DecoupledMultiModel, u: np.ndarray, y: np.ndarray, skip: int = 1000,
                 free_run_sources: tuple[str, ...] = ("own", "measured")) -> dict:
    """NRMSE per output (docs/method.md §3.5) over samples ``k >= skip``: ``one_step`` and
    ``free_run`` (validities from own output) plus ``free_run_measured_validity``.

    Returns ``{"one_step": {name: v}, "free_run": {...}, ..., "predictions": {...}}``; a
    diverging free run gives ``inf``.
    """
    names = model.output_names
    y = np.asarray(y, dtype=float)
    out: dict = {"predictions": {}}
    yo, _ = one_step_prediction(model, u, y)
    out["one_step"] = dict(zip(names, map(float, nrmse(y[skip:], yo[skip:]))))
    out["predictions"]["one_step"] = yo
    for src in free_run_sources:
        yf, V = free_run(model, u, y, src)
        key = "free_run" if src == "own" else f"free_run_{src}_validity"
        with np.errstate(all="ignore"):
            vals = nrmse(y[skip:], yf[skip:])
        out[key] = {n: (float(v) if np.isfinite(v) else float("inf")) for n, v in zip(names, vals)}
        out["predictions"][key] = yf
        out["predictions"][key + "_V"] = V
    return out
