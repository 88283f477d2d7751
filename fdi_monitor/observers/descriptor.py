"""Fuzzy descriptor PMID (any q ≥ 1) and corrected PD observers ([SAT]; docs/method.md §5.3, §5.7).

The augmentation (PMID with any ``q``, the corrected PD), the derivative gain and the rank
conditions live in :mod:`fdi_monitor.augmented`, the gains file in :mod:`fdi_monitor.gains`;
both are re-exported here.  This module holds :class:`DescriptorObserver`, the implementable
observer (16), registered as observer kind ``"descriptor"``.

Discretisation (the streaming step at the gyro sample rate ``T_s``).  Observer (16) is
``ξ̇ = Σ w_i(y)[(Ā_i − L_p^i C̄) x̂ + B̄ u + L_p^i y]``, ``x̂ = S⁻¹(ξ + L̄_d y)``; substituting
``x̂`` gives the linear ODE ``ξ̇ = A_w ξ + b_w`` with ``A_w = Σ w_i (Ā_i − L_p^i C̄) S⁻¹`` and
``b_w = Σ w_i [(Ā_i − L_p^i C̄) S⁻¹ L̄_d + L_p^i] y + B̄ u``.  Over one sample interval
``u``, ``y`` and the weights ``w(y)`` are held (zero-order hold, as a sampled gyro delivers
them) and the ODE is advanced by ``substeps`` classical RK4 steps (default 1).  The disk LMI
with a common P puts every blended ``A_w`` in the disk ``|λ| ≤ r``, so ``r T_s = 0.04`` for the
satellite defaults (r = 20, T_s = 2 ms) — deep inside RK4's stability region; the local error
per step is ``O((r T_s)^5)``.  The remaining error against the continuous observer is the ZOH
of ``y`` (first order in ``T_s``); its size on seed 001 is measured in ``docs/seed001.md``.

At sample ``k`` the observer outputs ``x̂_k = S⁻¹(ξ_k + L̄_d y_k)`` (uses ``y_k``), then advances
``ξ`` to ``k+1``.  ``ξ`` is initialised at the first sample as ``ξ_0 = S x̂_0 − L̄_d y_0``
(docs/method.md §5.5) with ``x̂_0 = 0`` or, with a warm start ``reset(y0=...)``, ``x̂_0 = [C⁺ y_0; 0]``.

The step and the batch path run the same compiled kernel (numba), so they give identical
numbers; the rule weights come from the same elementwise numpy code for one row or many.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from numba import njit

from fdi_monitor.augmented import (AugmentedDescriptor, DescriptorRankError, augment_pd,  # noqa: F401 (re-exported)
                                   augment_pd_literal, augment_pmid, build_augmented, check_augmented,
                                   check_rank_conditions, derivative_gain, literal_pd_check)
from fdi_monitor.gains import DESCRIPTOR_GAINS_FORMAT as GAINS_FORMAT
from fdi_monitor.gains import DescriptorGains
from fdi_monitor.ts_model import BoxMemberships, SingleRule, TSDescriptorModel, _box_weights


__all__ = ["DescriptorRankError", "AugmentedDescriptor", "augment_pmid", "augment_pd",
           "augment_pd_literal", "literal_pd_check", "derivative_gain", "check_rank_conditions",
           "check_augmented", "build_augmented", "DescriptorGains", "DescriptorObserver", "GAINS_FORMAT"]





# ----------------------------------------------------------------------------------------
# compiled kernel (shared by step and batch)
# ----------------------------------------------------------------------------------------
@njit(cache=True, fastmath=False)
def _descriptor_kernel(xi, W, U, Y, Acl, Ly, Bu, Sinv, SinvLd, C, h, substeps, Xhat, Yhat):
    K = Y.shape[0]
    N, nb, _ = Acl.shape
    p = Y.shape[1]
    m = U.shape[1]
    Aw = np.empty((nb, nb))
    bw = np.empty(nb)
    k1 = np.empty(nb)
    k2 = np.empty(nb)
    k3 = np.empty(nb)
    k4 = np.empty(nb)
    tmp = np.empty(nb)
    for k in range(K):
        # output at sample k: x̂ = S⁻¹ ξ + S⁻¹ L̄_d y
        for a in range(nb):
            acc = 0.0
            for b in range(nb):
                acc += Sinv[a, b] * xi[b]
            for j in range(p):
                acc += SinvLd[a, j] * Y[k, j]
            Xhat[k, a] = acc
        for j in range(p):
            acc = 0.0
            for a in range(nb):
                acc += C[j, a] * Xhat[k, a]
            Yhat[k, j] = acc
        # blended linear ODE ξ̇ = A_w ξ + b_w with u, y, w held over the interval
        for a in range(nb):
            acc = 0.0
            for j in range(m):
                acc += Bu[a, j] * U[k, j]
            bw[a] = acc
            for b in range(nb):
                Aw[a, b] = 0.0
        for i in range(N):
            w = W[k, i]
            if w == 0.0:
                continue
            for a in range(nb):
                acc = 0.0
                for j in range(p):
                    acc += Ly[i, a, j] * Y[k, j]
                bw[a] += w * acc
                for b in range(nb):
                    Aw[a, b] += w * Acl[i, a, b]
        for _s in range(substeps):
            for a in range(nb):
                acc = bw[a]
                for b in range(nb):
                    acc += Aw[a, b] * xi[b]
                k1[a] = acc
            for a in range(nb):
                tmp[a] = xi[a] + 0.5 * h * k1[a]
            for a in range(nb):
                acc = bw[a]
                for b in range(nb):
                    acc += Aw[a, b] * tmp[b]
                k2[a] = acc
            for a in range(nb):
                tmp[a] = xi[a] + 0.5 * h * k2[a]
            for a in range(nb):
                acc = bw[a]
                for b in range(nb):
                    acc += Aw[a, b] * tmp[b]
                k3[a] = acc
            for a in range(nb):
                tmp[a] = xi[a] + h * k3[a]
            for a in range(nb):
                acc = bw[a]
                for b in range(nb):
                    acc += Aw[a, b] * tmp[b]
                k4[a] = acc
            for a in range(nb):
                xi[a] += (h / 6.0) * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])


@njit(cache=True, fastmath=False)
def _descriptor_step(xi, U, Y, fmem, imem, out):
    """One sample of :func:`_descriptor_kernel` with its rule weights, in one compiled call.

    The streaming step's path: the same weight kernel (``ts_model._box_weights`` when
    ``imem[0]``, else the single rule) and the same observer kernel as the batch path, so the
    numbers are bit-identical.  The constant matrices travel packed in two flat arrays
    (``fmem`` float64, ``imem`` int64; layout in ``DescriptorObserver._fused_step_args``):
    checking the types of a dozen array arguments would cost more than the sample's
    arithmetic.  Everything a step returns lands in ``out`` = [x̂ | ŷ | y − ŷ | f̂ | w].
    """
    box, N, nb, p, m, d, substeps, f0, f1 = (imem[0], imem[1], imem[2], imem[3], imem[4],
                                              imem[5], imem[6], imem[7], imem[8])
    idx = imem[9:9 + d]
    plus = imem[9 + d:9 + d + N * d].reshape((N, d))
    o = 0
    lo = fmem[o:o + d]
    o += d
    inv_width = fmem[o:o + d]
    o += d
    Acl = fmem[o:o + N * nb * nb].reshape((N, nb, nb))
    o += N * nb * nb
    Ly = fmem[o:o + N * nb * p].reshape((N, nb, p))
    o += N * nb * p
    Bu = fmem[o:o + nb * m].reshape((nb, m))
    o += nb * m
    Sinv = fmem[o:o + nb * nb].reshape((nb, nb))
    o += nb * nb
    SinvLd = fmem[o:o + nb * p].reshape((nb, p))
    o += nb * p
    C = fmem[o:o + p * nb].reshape((p, nb))
    o += p * nb
    h = fmem[o]
    W = np.empty((1, N))
    if box:
        _box_weights(Y, idx, lo, inv_width, plus, W)
    else:
        W[0, 0] = 1.0
    Xhat = np.empty((1, nb))
    Yhat = np.empty((1, p))
    _descriptor_kernel(xi, W, U, Y, Acl, Ly, Bu, Sinv, SinvLd, C, h, substeps, Xhat, Yhat)
    for a in range(nb):
        out[a] = Xhat[0, a]
    o = nb
    for j in range(p):
        out[o + j] = Yhat[0, j]
        out[o + p + j] = Y[0, j] - Yhat[0, j]
    o += 2 * p
    for a in range(f0, f1):
        out[o + a - f0] = Xhat[0, a]
    o += f1 - f0
    for i in range(N):
        out[o + i] = W[0, i]


_STEP_CLASS: list = []


def _observer_step_class():
    # fdi_monitor.observers imports this module: its result class is fetched once, lazily
    if not _STEP_CLASS:
        from fdi_monitor.observers import ObserverStep

        _STEP_CLASS.append(ObserverStep)
    return _STEP_CLASS[0]


# ----------------------------------------------------------------------------------------
# the observer
# ----------------------------------------------------------------------------------------
class DescriptorObserver:
    """Implementable fuzzy descriptor observer (16) (docs/method.md §5.5), PMID (any q) or corrected PD.

    Parameters
    ----------
    model : TSDescriptorModel
        The plant model (rule weights come from its memberships, scheduled on ``y``).
    gains : DescriptorGains
        ``S``, ``L̄_d``, ``L_p^i`` (from
        :func:`fdi_monitor.synthesis.descriptor_lmi.design_descriptor_observer`).
    sample_time : float
        Gyro sample time ``T_s`` in s (> 0).
    substeps : int
        RK4 steps per sample (≥ 1; 1 is enough when ``r T_s ≪ 1``).
    x0 : array or None
        Initial augmented estimate ``x̂_0`` (default 0, docs/method.md §5.1).

    Implements the protocol of CONTRACTS.md "Observers"; ``fault_signal`` is ``f̂`` (fault
    units, N·m for the satellite); ``residual`` is ``y − C x̂``.
    """

    kind = "descriptor"

    def __init__(self, model: TSDescriptorModel, gains: DescriptorGains, sample_time: float,
                 substeps: int = 1, x0: Sequence[float] | None = None):
        if not isinstance(model, TSDescriptorModel):
            raise TypeError(f"`model`: expected a TSDescriptorModel, got {type(model).__name__}")
        if not isinstance(gains, DescriptorGains):
            raise TypeError(f"`gains`: expected DescriptorGains, got {type(gains).__name__}")
        sample_time = float(sample_time)
        if not (sample_time > 0 and math.isfinite(sample_time)):
            raise ValueError(f"`sample_time` = {sample_time}: must be a positive number of seconds")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"`substeps` = {substeps!r}: must be an integer ≥ 1")
        self.model = model
        self.gains = gains
        self.aug = build_augmented(model, gains.structure, gains.q)
        nb, p = self.aug.n_bar, model.n_outputs
        if gains.S.shape != (nb, nb):
            raise ValueError(f"gains `S`: shape {gains.S.shape}, expected ({nb}, {nb}) for structure "
                             f"{gains.structure!r} with q = {gains.q} on this model")
        if gains.L_d.shape != (nb, p):
            raise ValueError(f"gains `L_d`: shape {gains.L_d.shape}, expected ({nb}, {p})")
        if len(gains.L_p) != model.n_rules:
            raise ValueError(f"gains `L_p`: {len(gains.L_p)} matrices, the model has {model.n_rules} rules")
        # S must be consistent with the model: S = Ē + L̄_d C̄
        if not np.allclose(gains.S, self.aug.E + gains.L_d @ self.aug.C, rtol=1e-9, atol=1e-9):
            raise ValueError("gains `S` != Ē + L̄_d C̄ for this model: gains designed for another model?")
        self.sample_time = sample_time
        self.substeps = int(substeps)
        self.output_names = tuple(model.output_names)
        self.fault_names = tuple(model.fault_names)
        Sinv = np.linalg.inv(gains.S)
        self._Sinv = np.ascontiguousarray(Sinv)
        self._SinvLd = np.ascontiguousarray(Sinv @ gains.L_d)
        Ac = [Ai - Li @ self.aug.C for Ai, Li in zip(self.aug.A, gains.L_p)]
        self._Acl = np.ascontiguousarray(np.stack([a @ Sinv for a in Ac]))
        self._Ly = np.ascontiguousarray(np.stack([a @ self._SinvLd + Li for a, Li in zip(Ac, gains.L_p)]))
        self._Bu = np.ascontiguousarray(self.aug.B)
        self._C = np.ascontiguousarray(self.aug.C)
        self._fsl = self.aug.fault_slice
        self._step_args = self._fused_step_args()
        self._m, self._p = model.n_inputs, model.n_outputs
        self._x0_default = np.zeros(nb) if x0 is None else np.asarray(x0, dtype=float).reshape(nb)
        self.reset()

    # -- protocol ------------------------------------------------------------------------
    @property
    def n_bar(self) -> int:
        return self.aug.n_bar

    def reset(self, u0=None, y0=None) -> None:
        """Restart.  With ``y0`` the state part starts at ``C⁺ y0`` (warm start), faults at 0;
        otherwise ``x̂_0`` is the constructor's ``x0`` (default 0).  ``ξ`` is set from the first
        output sample (``ξ_0 = S x̂_0 − L̄_d y_0``)."""
        self._x0 = self._x0_default.copy()
        if y0 is not None:
            y0 = np.asarray(y0, dtype=float).reshape(-1)
            self._x0[:self.aug.n] = np.linalg.pinv(self.model.C) @ y0
        self._xi = np.zeros(self.n_bar)
        self._started = False

    def _start(self, y0: np.ndarray) -> None:
        self._xi = self.gains.S @ self._x0 - self.gains.L_d @ y0
        self._started = True

    def _check_uy(self, U, Y):
        U = np.ascontiguousarray(np.asarray(U, dtype=float))
        Y = np.ascontiguousarray(np.asarray(Y, dtype=float))
        if U.ndim == 1:
            U = U.reshape(-1, self.model.n_inputs)
        if Y.ndim == 1:
            Y = Y.reshape(-1, self.model.n_outputs)
        if U.shape[1] != self.model.n_inputs:
            raise ValueError(f"`u`: {U.shape[1]} inputs per sample, expected {self.model.n_inputs}")
        if Y.shape[1] != self.model.n_outputs:
            raise ValueError(f"`y`: {Y.shape[1]} outputs per sample, expected {self.model.n_outputs}")
        if U.shape[0] != Y.shape[0]:
            raise ValueError(f"`U` has {U.shape[0]} samples but `Y` has {Y.shape[0]}")
        return U, Y

    def _advance(self, U, Y):
        if not self._started:
            self._start(Y[0])
        W = np.ascontiguousarray(self.model.weights(Y))
        K = Y.shape[0]
        Xhat = np.empty((K, self.n_bar))
        Yhat = np.empty((K, self.model.n_outputs))
        _descriptor_kernel(self._xi, W, U, Y, self._Acl, self._Ly, self._Bu, self._Sinv,
                           self._SinvLd, self._C, self.sample_time / self.substeps, self.substeps,
                           Xhat, Yhat)
        F = Xhat[:, self._fsl].copy()
        return Xhat, Yhat, Y - Yhat, F, W

    def _fused_step_args(self):
        """``(fmem, imem)`` for :func:`_descriptor_step` and the output layout; None for a
        membership kind it does not know (then ``step`` takes the batch path)."""
        mem = self.model.memberships
        nb, p, m, N = self.aug.n_bar, self.model.n_outputs, self.model.n_inputs, self.model.n_rules
        if isinstance(mem, BoxMemberships):
            box, idx, lo, inv_width = 1, mem._idx, mem._lo, mem._inv_width
            plus = mem._plus.astype(np.int64)
        elif isinstance(mem, SingleRule) and N == 1:
            box, idx, lo, inv_width, plus = 0, np.zeros(0, np.int64), np.zeros(0), np.zeros(0), \
                np.zeros((1, 0), np.int64)
        else:
            return None
        fsl = self._fsl
        if fsl.step not in (None, 1):
            return None
        f0, f1 = (fsl.start or 0), (fsl.stop if fsl.stop is not None else nb)
        d = int(len(idx))
        imem = np.concatenate([np.array([box, N, nb, p, m, d, self.substeps, f0, f1], np.int64),
                               np.asarray(idx, np.int64).reshape(-1), plus.reshape(-1)])
        fmem = np.concatenate([np.asarray(lo, float).reshape(-1), np.asarray(inv_width, float).reshape(-1)]
                              + [a.reshape(-1) for a in (self._Acl, self._Ly, self._Bu, self._Sinv,
                                                         self._SinvLd, self._C)]
                              + [np.array([self.sample_time / self.substeps])])
        nf = f1 - f0
        edges = np.cumsum([0, nb, p, p, nf, N])
        layout = (int(edges[-1]),) + tuple(slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]))
        return (np.ascontiguousarray(fmem), np.ascontiguousarray(imem)), layout

    def step(self, u, y):
        """One sample: returns the :class:`~fdi_monitor.observers.ObserverStep` at this sample
        and advances the internal state ``ξ`` to the next sample."""
        ObserverStep = _observer_step_class()
        U = np.asarray(u, dtype=float).reshape(1, -1)
        Y = np.asarray(y, dtype=float).reshape(1, -1)
        if U.shape[1] != self._m or Y.shape[1] != self._p:
            U, Y = self._check_uy(U, Y)      # raises the explanatory error
        if self._step_args is None:
            X, Yh, R, F, W = self._advance(U, Y)
            return ObserverStep(X[0], Yh[0], F[0], R[0], F[0].copy(), W[0])
        if not self._started:
            self._start(Y[0])
        (fmem, imem), (size, sx, sy, sr, sf, sw) = self._step_args
        out = np.empty(size)
        # one compiled call per sample (weights + observer), the batch path's kernels
        _descriptor_step(self._xi, U, Y, fmem, imem, out)
        f = out[sf]
        return ObserverStep(out[sx], out[sy], f, out[sr], f.copy(), out[sw])

    def run_batch(self, U, Y):
        """All samples at once (same kernel, same numbers as the step loop); continues from the
        current state."""
        from fdi_monitor.observers import ObserverBatch

        U, Y = self._check_uy(U, Y)
        X, Yh, R, F, W = self._advance(U, Y)
        return ObserverBatch(X, Yh, F, R, F.copy(), W)

    def get_state(self) -> dict:
        return {"kind": self.kind, "xi": self._xi.tolist(), "started": bool(self._started),
                "x0": self._x0.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        xi = np.asarray(state["xi"], dtype=float).reshape(-1)
        if xi.size != self.n_bar:
            raise ValueError(f"state `xi`: {xi.size} values, expected {self.n_bar}")
        self._xi = xi.copy()
        self._started = bool(state.get("started", True))
        if "x0" in state:
            self._x0 = np.asarray(state["x0"], dtype=float).reshape(self.n_bar)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], base_dir: Path | str = ".") -> "DescriptorObserver":
        """``cfg``: ``{kind: descriptor, model: <T-S model YAML>, gains: <gains YAML>,
        sample_time: <s>, substeps: 1, x0: null}``; paths relative to ``base_dir``."""
        base_dir = Path(base_dir)
        for key in ("model", "gains", "sample_time"):
            if key not in cfg:
                raise ValueError(f"descriptor observer config: `{key}` is missing")
        unknown = set(cfg) - {"kind", "model", "gains", "sample_time", "substeps", "x0"}
        if unknown:
            raise ValueError(f"descriptor observer config: unknown key(s) {sorted(unknown)}")

        def _path(v):
            pth = Path(v)
            return pth if pth.is_absolute() else base_dir / pth

        model = TSDescriptorModel.load(_path(cfg["model"]))
        gains = DescriptorGains.load(_path(cfg["gains"]))
        return cls(model, gains, float(cfg["sample_time"]), int(cfg.get("substeps", 1)), cfg.get("x0"))


def _register() -> None:
    from fdi_monitor.observers import register

    register("descriptor", DescriptorObserver)


_register()
