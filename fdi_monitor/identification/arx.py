"""ARX local-model structures, their regressors and their state-space realisation.

Output ``j`` of a local model is an affine ARX equation of order ``n_j`` (docs/method.md §3.2, §3.3, with
the published first-order case ``n_j = 1``)::

    y_j(k) = Σ_{l=1..n_j} a_{j,l} y_j(k−l) + Σ_{m∈S_j} Σ_{l=1..n_j} a_{j,l,m} y_m(k−l)
             + Σ_{l=1..n_j} b_{j,l}ᵀ u(k−l) + d_j

where ``S_j`` are the other outputs coupled into output j (empty = decoupled, diagonal A_i as
in the paper).  The realisation is the observer canonical form per output, so the local
model is the block ``x = [x_{1,1..n_1}, x_{2,1..n_2}, …]`` with ``x_{j,1} = y_j``::

    x_{j,l}(k+1) = Σ_m a_{j,l,m} x_{m,1}(k) + x_{j,l+1}(k) + b_{j,l}ᵀ u(k) + d_j [l = 1]
    y_j(k)       = x_{j,1}(k)                       (C_i selects the first state of each block)

For first order everywhere this is exactly eqs. (5)–(10): ``A_i = diag(a)``, ``C_i = I``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fdi_monitor.multimodel import LocalModel

__all__ = ["OutputStructure", "regressors", "realise", "coefficients", "one_step_predict",
           "selection_indices"]


@dataclass(frozen=True)
class OutputStructure:
    """Structure of one output equation: ``order`` (own, cross and input lags), ``coupled``
    (indices of other outputs whose lags enter), ``affine`` (constant term d_j)."""

    order: int
    coupled: tuple[int, ...] = ()
    affine: bool = True

    def __post_init__(self):
        if int(self.order) != self.order or self.order < 1:
            raise ValueError(f"OutputStructure.order = {self.order!r}: must be an integer >= 1")
        object.__setattr__(self, "coupled", tuple(sorted(int(c) for c in self.coupled)))

    def n_params(self, n_inputs: int) -> int:
        return self.order * (1 + len(self.coupled) + n_inputs) + int(self.affine)

    def to_dict(self) -> dict:
        return {"order": int(self.order), "coupled": list(self.coupled), "affine": bool(self.affine)}

    @classmethod
    def from_dict(cls, d) -> "OutputStructure":
        return cls(order=int(d["order"]), coupled=tuple(d.get("coupled", ())), affine=bool(d.get("affine", True)))


def _lags(x: np.ndarray, n: int) -> np.ndarray:
    """Columns ``x(k−1), …, x(k−n)`` for every k (rows k < l are zero-padded)."""
    K = x.shape[0]
    out = np.zeros((K, n))
    for l in range(1, n + 1):
        out[l:, l - 1] = x[:K - l]
    return out


def regressors(u: np.ndarray, y: np.ndarray, j: int, s: OutputStructure) -> np.ndarray:
    """Regressor matrix ``Φ`` (K, n_params) for target ``y[:, j]``; rows ``k < order`` use
    zero padding and must be excluded by the caller."""
    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    y = np.asarray(y, dtype=float)
    cols = [_lags(y[:, j], s.order)]
    for m in s.coupled:
        if m == j or not 0 <= m < y.shape[1]:
            raise ValueError(f"OutputStructure.coupled: {m} is not another output index (j = {j})")
        cols.append(_lags(y[:, m], s.order))
    for q in range(u.shape[1]):
        cols.append(_lags(u[:, q], s.order))
    if s.affine:
        cols.append(np.ones((y.shape[0], 1)))
    return np.hstack(cols)


def realise(structures: list[OutputStructure], thetas: list[np.ndarray], n_inputs: int,
            n_faults: int) -> LocalModel:
    """State-space realisation (observer canonical form per output) of one local model."""
    p = len(structures)
    dims = [s.order for s in structures]
    off = np.concatenate([[0], np.cumsum(dims)]).astype(int)
    n = int(off[-1])
    A = np.zeros((n, n))
    B = np.zeros((n, n_inputs))
    C = np.zeros((p, n))
    D = np.zeros(n)
    for j, (s, th) in enumerate(zip(structures, thetas)):
        th = np.asarray(th, dtype=float)
        if th.size != s.n_params(n_inputs):
            raise ValueError(f"realise: output {j} has {th.size} parameters, structure needs "
                             f"{s.n_params(n_inputs)}")
        nj = s.order
        pos = 0
        sources = [j] + list(s.coupled)
        for src in sources:
            for l in range(nj):
                A[off[j] + l, off[src]] += th[pos + l]
            pos += nj
        for q in range(n_inputs):
            for l in range(nj):
                B[off[j] + l, q] = th[pos + l]
            pos += nj
        if s.affine:
            D[off[j]] = th[pos]
        for l in range(nj - 1):
            A[off[j] + l, off[j] + l + 1] = 1.0
        C[j, off[j]] = 1.0
    return LocalModel(A=A, B=B, C=C, D=D, E=np.zeros((n, n_faults)))


def coefficients(lm: LocalModel, structures: list[OutputStructure]) -> list[np.ndarray]:
    """Inverse of :func:`realise`: the parameter vector of every output equation."""
    dims = [s.order for s in structures]
    off = np.concatenate([[0], np.cumsum(dims)]).astype(int)
    out = []
    for j, s in enumerate(structures):
        th = []
        for src in [j] + list(s.coupled):
            th.extend(lm.A[off[j]:off[j] + s.order, off[src]])
        for q in range(lm.B.shape[1]):
            th.extend(lm.B[off[j]:off[j] + s.order, q])
        if s.affine:
            th.append(lm.D[off[j]])
        out.append(np.array(th))
    return out


def selection_indices(C: np.ndarray) -> np.ndarray:
    """Column picked by each output row when ``C`` is a selection matrix; ``ValueError``
    otherwise (the injection predictor needs measured outputs to *be* states)."""
    C = np.asarray(C)
    idx = np.argmax(np.abs(C), axis=1)
    S = np.zeros_like(C)
    S[np.arange(C.shape[0]), idx] = 1.0
    if not np.array_equal(S, C) or len(set(idx.tolist())) != C.shape[0]:
        raise ValueError("one-step prediction needs C_i to select distinct states (rows of I)")
    return idx


@njit(cache=True, inline="always")
def affine_step(A, B, D, x, u_k, xn) -> None:
    """``x ← A x + B u_k + D`` in place (``xn`` is scratch of the same length)."""
    n = A.shape[0]
    for a in range(n):
        s = D[a]
        for b in range(n):
            s += A[a, b] * x[b]
        for q in range(u_k.shape[0]):
            s += B[a, q] * u_k[q]
        xn[a] = s
    x[:] = xn


@njit(cache=True)
def _inject_predict(A, B, D, sel, u, y, x0):
    K = y.shape[0]
    n = A.shape[0]
    p = sel.shape[0]
    yhat = np.empty((K, p))
    x = x0.copy()
    xn = np.empty(n)
    for k in range(K):
        for j in range(p):
            yhat[k, j] = x[sel[j]]
        # replace the output states by the measurements, then propagate one step
        for j in range(p):
            x[sel[j]] = y[k, j]
        affine_step(A, B, D, x, u[k], xn)
    return yhat


def one_step_predict(lm: LocalModel, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """One-step-ahead prediction ``ŷ(k | k−1)`` of a local model from measured data.

    The model runs with the measured outputs injected into the states they select
    (``x ← x + Cᵀ(y − C x)`` before each step); for the ARX realisation of :func:`realise`
    this is exactly the ARX predictor once ``max order`` samples have passed.
    """
    u = np.ascontiguousarray(np.asarray(u, dtype=float).reshape(len(u), -1))
    y = np.ascontiguousarray(y, dtype=float)
    sel = selection_indices(lm.C).astype(np.int64)
    x0 = lm.steady_state(u[0])
    return _inject_predict(np.ascontiguousarray(lm.A), np.ascontiguousarray(lm.B), lm.D.copy(), sel,
                           u, y, x0)
