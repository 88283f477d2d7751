"""Adaptive PI multiobserver for a decoupled multi-model with unknown inputs (docs/method.md §4.1, §4.7).

Equations ([DFIM] eq. 13 with known validities, eq. 32 with adaptive ones; docs/method.md §4.1)::

    ŷ_i(k)    = C_i x̂_i(k) + M f̂(k)
    ŷ(k)      = Σ_i V_i(k) ŷ_i(k)
    x̂_i(k+1) = A_i x̂_i(k) + B_i u(k) + D_i + E_i f̂(k) + K_Pi (y(k) − ŷ(k))
    f̂(k+1)   = f̂(k) + K_I (y(k) − ŷ(k))

Residual (docs/method.md §4.7, implementable form): ``R(k) = y(k) − Σ_i V_i(k) C_i x̂_i(k)`` (→ M f in
steady state).  ``fault_signal = M f̂`` (sensor units) when ``M`` is square, else ``f̂``.

Validities ``V(k)`` come from one of three sources (``validity=``):

``"given"``
    passed by the caller with every sample (``step(u, y, validities=V)``; ``run_batch(U, Y, V)``);
``"membership"``
    the model's :class:`~fdi_monitor.multimodel.GaussianValidity` evaluated on ``[u(k), y(k)]``
    (measured output; docs/method.md §3.4);
``"adaptive"``
    eq. (31) as reconstructed in docs/method.md §4.6, computed from the fault-compensated residuals of
    the sub-observers, with every safeguard of docs/method.md §4.6: output scale ``σ``, denominator guard
    (hold the previous V̂ and count it), optional first-order low-pass of V̂, warm start.

Implementations
---------------
:func:`reference_step` is a plain, readable transcription of eq. (32) with numpy products per
local model.  It is the oracle the tests compare every fast path with.  The fast paths are numba
kernels sharing one per-sample routine between streaming and batch use (so ``step`` in a loop
and ``run_batch`` give the same numbers):

* ``"decoupled"`` — when every ``A_i``, ``C_i``, ``E_i``, ``K_Pi``, ``K_I`` and ``M`` is square
  diagonal (docs/method.md §4.2 channel decoupling, eq. 33 "bank of observers"): per-channel scalar
  recursions;
* ``"general"`` — any heterogeneous, coupled, higher-order local models (padded blocks).

``backend="auto"`` picks ``"decoupled"`` when the structure allows it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fdi_monitor.gains import PI_GAINS_FORMAT as GAINS_FORMAT
from fdi_monitor.gains import PI_GAINS_FORMAT_VERSION as GAINS_FORMAT_VERSION
from fdi_monitor.gains import PIGains, is_decoupled
from fdi_monitor.multimodel import DecoupledMultiModel
from fdi_monitor.observers import _pi_kernels as _k
from fdi_monitor.observers import ObserverBatch, ObserverStep, register

__all__ = ["PIGains", "AdaptiveValidityOptions", "PIMultiObserver", "reference_step",
           "adaptive_validities_reference", "is_decoupled", "GAINS_FORMAT"]


VALIDITY_MODES = ("given", "membership", "adaptive")
ADAPTIVE_FORMS = ("exponential", "simple", "reinforced")
WARM_STARTS = ("steady_state", "output", "zero")
BACKENDS = ("auto", "decoupled", "general", "reference")


# ----------------------------------------------------------------------------------------
# Adaptive validity options
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AdaptiveValidityOptions:
    """Parameters of the adaptive validities (docs/method.md §4.6).

    Parameters
    ----------
    sigma : array (p,)
        Output scales σ_j: ``ρ_i = ‖diag(σ)⁻¹ r_i‖``.  Safeguard 1: σ must be large compared
        with the residual of the correct model (docs/method.md §4: ``30·[20, 5, 10]`` works on the
        published models, ``[20, 5, 10]`` diverges).
    form : {"exponential", "simple", "reinforced"}
        ``"exponential"``: eq. (31) reconstructed,
        ``V̂_i = Π_{j≠i}(1 − e^{−ρ_j²}) / Σ_l Π_{j≠l}(1 − e^{−ρ_j²})``;
        ``"simple"``: eq. (30) normalised, ``(1 − ρ_i/Σρ)/(N − 1)``;
        ``"reinforced"``: Ksouri-Lahmari's reinforced form of (30),
        ``v'_i Π_{j≠i}(1 − v'_j)`` normalised.
    denominator_floor : float
        Safeguard 2: when the normalising denominator is below this, the previous V̂ is held
        (and counted in the state's ``n_held``).
    filter_tau : float
        Optional first-order low-pass of V̂ with time constant ``filter_tau`` seconds
        (``0`` = none): ``V̂ ← V̂_prev + λ (V̂_raw − V̂_prev)``, ``λ = 1 − exp(−T_s/τ)``.
    compensate_fault : bool
        Use the fault-compensated sub-observer residuals ``r_i = y − C_i x̂_i − M f̂`` (eq. 29,
        default) or the uncompensated ``y − C_i x̂_i`` ("measured residual" of docs/method.md §4).
    """

    sigma: np.ndarray
    form: str = "exponential"
    denominator_floor: float = 1e-12
    filter_tau: float = 0.0
    compensate_fault: bool = True

    def __post_init__(self):
        sigma = np.atleast_1d(np.asarray(self.sigma, dtype=float))
        if sigma.ndim != 1 or not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
            raise ValueError(f"`adaptive.sigma` = {self.sigma!r}: expected a vector of positive output scales")
        object.__setattr__(self, "sigma", sigma)
        if self.form not in ADAPTIVE_FORMS:
            raise ValueError(f"`adaptive.form` = {self.form!r}: expected one of {ADAPTIVE_FORMS}")
        if not (self.denominator_floor >= 0 and math.isfinite(self.denominator_floor)):
            raise ValueError(f"`adaptive.denominator_floor` = {self.denominator_floor}: expected a number ≥ 0")
        if not (self.filter_tau >= 0 and math.isfinite(self.filter_tau)):
            raise ValueError(f"`adaptive.filter_tau` = {self.filter_tau}: expected a time constant ≥ 0 s")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, p: int) -> "AdaptiveValidityOptions":
        d = dict(d or {})
        if "sigma" not in d:
            raise ValueError("`adaptive.sigma` is missing: the output scales of docs/method.md §4.6 (one per output) "
                             "must be chosen for the model (large compared with the correct model's residual)")
        unknown = set(d) - {"sigma", "form", "denominator_floor", "filter_tau", "compensate_fault"}
        if unknown:
            raise ValueError(f"`adaptive`: unknown keys {sorted(unknown)}")
        sigma = np.atleast_1d(np.asarray(d.pop("sigma"), dtype=float))
        if sigma.size == 1:
            sigma = np.full(p, float(sigma[0]))
        return cls(sigma=sigma, **d)

    def to_dict(self) -> dict:
        return {"sigma": self.sigma.tolist(), "form": self.form,
                "denominator_floor": float(self.denominator_floor), "filter_tau": float(self.filter_tau),
                "compensate_fault": bool(self.compensate_fault)}


# ----------------------------------------------------------------------------------------
# Reference implementation (oracle)
# ----------------------------------------------------------------------------------------
def adaptive_validities_reference(y: np.ndarray, local_outputs: Sequence[np.ndarray],
                                  opts: AdaptiveValidityOptions, v_prev: np.ndarray,
                                  sample_time: float) -> tuple[np.ndarray, bool]:
    """Adaptive validities of docs/method.md §4.6 from the sub-observer outputs ``ŷ_i`` (eq. 29).

    Returns ``(V̂, held)``; ``held`` is True when the denominator guard kept ``v_prev``.
    ``local_outputs`` must already include ``M f̂`` if the residual is fault-compensated.
    """
    N = len(local_outputs)
    if N == 1:
        return np.ones(1), False
    rho2 = np.array([np.sum(((y - yi) / opts.sigma) ** 2) for yi in local_outputs])
    if opts.form == "exponential":
        q = -np.expm1(-rho2)                         # 1 − exp(−ρ_j²), accurate for small ρ
        num = np.array([np.prod(np.delete(q, i)) for i in range(N)])
        den = num.sum()
    elif opts.form == "simple":
        rho = np.sqrt(rho2)
        den = rho.sum()
        num = (den - rho) / (N - 1)                  # (1 − ρ_i/Σρ)/(N−1) · Σρ
    else:  # reinforced
        rho = np.sqrt(rho2)
        s = rho.sum()
        if s < opts.denominator_floor:
            return v_prev.copy(), True
        vs = (1.0 - rho / s) / (N - 1)
        num = np.array([vs[i] * np.prod(1.0 - np.delete(vs, i)) for i in range(N)])
        den = num.sum()
    if not den >= opts.denominator_floor or den == 0.0:   # guard (also catches NaN)
        return v_prev.copy(), True
    raw = num / den
    if opts.filter_tau > 0:
        lam = 1.0 - math.exp(-sample_time / opts.filter_tau)
        return v_prev + lam * (raw - v_prev), False
    return raw, False


def reference_step(model: DecoupledMultiModel, gains: PIGains, state: Mapping[str, Any],
                   u: np.ndarray, y: np.ndarray, validity: str = "membership",
                   adaptive: AdaptiveValidityOptions | None = None,
                   validities: np.ndarray | None = None) -> tuple[ObserverStep, dict]:
    """One sample of the PI multiobserver, eq. (32) / docs/method.md §4.1, written plainly.

    Parameters
    ----------
    state : mapping
        ``{"x": [x̂_i (n_i,)], "f": f̂ (l,), "v_prev": V̂(k−1) (N,), "n_held": int, "k": int}``.
    u, y : arrays (m,), (p,)
        Input and measured output at sample k.
    validity, adaptive, validities
        Validity source (module docstring), adaptive options, and V(k) for ``"given"``.

    Returns
    -------
    (ObserverStep, new_state)
        Estimates at sample k and the state for sample k+1.
    """
    u = np.atleast_1d(np.asarray(u, dtype=float))
    y = np.atleast_1d(np.asarray(y, dtype=float))
    x = [np.asarray(xi, dtype=float) for xi in state["x"]]
    f = np.asarray(state["f"], dtype=float)
    v_prev = np.asarray(state["v_prev"], dtype=float)
    n_held = int(state["n_held"])
    M = model.M

    Cx = [lm.C @ xi for lm, xi in zip(model.models, x)]      # C_i x̂_i
    Mf = M @ f                                              # M f̂
    if validity == "given":
        V = np.asarray(validities, dtype=float)
    elif validity == "membership":
        V = model.validity.validities(u[None, :], y[None, :])[0]
    elif validity == "adaptive":
        local = [c + Mf for c in Cx] if adaptive.compensate_fault else Cx   # eq. (29)
        V, held = adaptive_validities_reference(y, local, adaptive, v_prev, model.sample_time)
        n_held += int(held)
    else:
        raise ValueError(f"`validity` = {validity!r}: expected one of {VALIDITY_MODES}")

    y_hat = sum(V[i] * (Cx[i] + Mf) for i in range(model.n_models))
    innovation = y - y_hat
    residual = y - sum(V[i] * Cx[i] for i in range(model.n_models))      # docs/method.md §4.7
    fault_signal = Mf if M.shape[0] == M.shape[1] else f.copy()

    x_next = [lm.A @ xi + lm.B @ u + lm.D + lm.E @ f + K @ innovation
              for lm, xi, K in zip(model.models, x, gains.K_P)]
    f_next = f + gains.K_I @ innovation

    out = ObserverStep(x_hat=np.concatenate(x), y_hat=y_hat, f_hat=f.copy(), residual=residual,
                       fault_signal=fault_signal, validities=np.array(V, dtype=float))
    new_state = {"x": x_next, "f": f_next, "v_prev": np.array(V, dtype=float), "n_held": n_held,
                 "k": int(state["k"]) + 1}
    return out, new_state


# ----------------------------------------------------------------------------------------
# The observer
# ----------------------------------------------------------------------------------------
class PIMultiObserver:
    """Adaptive PI multiobserver (docs/method.md §4.1) with the streaming protocol of CONTRACTS.md.

    Parameters
    ----------
    model : DecoupledMultiModel
        Local models ``(A_i, B_i, C_i, D_i, E_i)``, ``M``, sample time and (optionally) the
        membership validity function.
    gains : PIGains
        ``K_Pi`` and ``K_I`` (e.g. from :func:`fdi_monitor.synthesis.pi_lmi.design_h2`).
    validity : {"membership", "adaptive", "given"} or None
        Validity source; ``None`` → ``"membership"`` if the model has a validity function,
        else ``"adaptive"``.
    adaptive : AdaptiveValidityOptions or mapping, optional
        Required for ``validity="adaptive"`` (at least ``sigma``).
    warm_start : {"steady_state", "output", "zero"}
        How :meth:`reset` initialises x̂ from the first sample (docs/method.md §4.6 safeguard 3):
        each local model's equilibrium for ``u0``; that equilibrium shifted so that
        ``C_i x̂_i = y0`` (least squares); or zero.  ``f̂(0) = 0`` in every case.
    initial_validities : array (N,), optional
        V̂(0) (held value of the guard and start of the low-pass); default: memberships at the
        first sample if the model has them, else the adaptive validities at the first sample,
        else uniform.
    backend : {"auto", "decoupled", "general", "reference"}
        Implementation (module docstring).  ``"reference"`` runs :func:`reference_step`.
    fault_names : sequence of str, optional
        Names of the fault channels (default: the output names when ``M`` is square).
    """

    kind = "pi_multiobserver"

    def __init__(self, model: DecoupledMultiModel, gains: PIGains, validity: str | None = None,
                 adaptive: AdaptiveValidityOptions | Mapping | None = None,
                 warm_start: str = "steady_state", initial_validities: Sequence[float] | None = None,
                 backend: str = "auto", fault_names: Sequence[str] | None = None):
        if not isinstance(model, DecoupledMultiModel):
            raise TypeError(f"`model`: expected a DecoupledMultiModel, got {type(model).__name__}")
        if not isinstance(gains, PIGains):
            raise TypeError(f"`gains`: expected PIGains, got {type(gains).__name__}")
        gains.check(model)
        if validity is None:
            validity = "membership" if model.validity is not None else "adaptive"
        if validity not in VALIDITY_MODES:
            raise ValueError(f"`validity` = {validity!r}: expected one of {VALIDITY_MODES}")
        if validity == "membership" and model.validity is None:
            raise ValueError("`validity` = 'membership': the model has no validity function; "
                             "use 'adaptive' or 'given'")
        if validity == "adaptive":
            if adaptive is None:
                raise ValueError("`adaptive`: options (at least `sigma`) are required for validity='adaptive'")
            if isinstance(adaptive, Mapping):
                adaptive = AdaptiveValidityOptions.from_dict(adaptive, model.n_outputs)
            if not isinstance(adaptive, AdaptiveValidityOptions):
                raise TypeError(f"`adaptive`: expected AdaptiveValidityOptions or a mapping, "
                                f"got {type(adaptive).__name__}")
            if adaptive.sigma.size != model.n_outputs:
                raise ValueError(f"`adaptive.sigma`: {adaptive.sigma.size} scales, expected {model.n_outputs} "
                                 f"(one per output)")
        elif isinstance(adaptive, Mapping):
            adaptive = AdaptiveValidityOptions.from_dict(adaptive, model.n_outputs)
        if warm_start not in WARM_STARTS:
            raise ValueError(f"`warm_start` = {warm_start!r}: expected one of {WARM_STARTS}")
        if backend not in BACKENDS:
            raise ValueError(f"`backend` = {backend!r}: expected one of {BACKENDS}")
        decoupled = is_decoupled(model, gains)
        if backend == "auto":
            backend = "decoupled" if decoupled else "general"
        if backend == "decoupled" and not decoupled:
            raise ValueError("`backend` = 'decoupled': the model/gains are not channel-diagonal "
                             "(A_i, C_i, E_i, M, K_Pi, K_I must be square diagonal); use 'general'")
        self.model = model
        self.gains = gains
        self.validity = validity
        self.adaptive = adaptive
        self.warm_start = warm_start
        self.backend = backend
        N, p, l = model.n_models, model.n_outputs, model.n_faults
        self._square_m = model.M.shape[0] == model.M.shape[1]
        if fault_names is None:
            fault_names = model.output_names if self._square_m else tuple(f"f{j}" for j in range(l))
        if len(fault_names) != l:
            raise ValueError(f"`fault_names`: {len(fault_names)} names, expected {l}")
        self.output_names = tuple(model.output_names)
        self.fault_names = tuple(fault_names)
        self.sample_time = float(model.sample_time)
        self._dims = model.state_dims
        self._offsets = np.concatenate([[0], np.cumsum(self._dims)]).astype(int)
        self._n = int(self._offsets[-1])
        self._ls = p if self._square_m else l            # length of fault_signal
        if initial_validities is not None:
            v0 = np.asarray(initial_validities, dtype=float).reshape(-1)
            if v0.size != N or np.any(v0 < 0) or not np.isclose(v0.sum(), 1.0):
                raise ValueError(f"`initial_validities`: expected {N} non-negative numbers summing to 1")
            self._v0 = v0
        else:
            self._v0 = None
        self._nwork = _k.work_size(N, p, max(self._dims))
        self._width = _k.out_size(self._n, p, l, self._ls, N)
        self._sl = self._slices()
        self._buflen = self._width + self._nwork          # streaming buffer: output row + work
        self._given = validity == "given"
        self._ref = backend == "reference"
        self._vg_dummy = np.full(N, 1.0 / N)
        fp, ip = self._pack()
        ip[_k.H_NWORK] = self._nwork
        # one array for the streaming kernels: [len st, len fp, len ip, 0 | st | fp | ip bits]
        ns = self._n + l + N + 2
        self._mem = np.concatenate([[ns, fp.size, ip.size, 0.0], np.zeros(ns), fp, ip.view(np.float64)])
        self._st = self._mem[4:4 + ns]                       # views: state, parameters, header
        self._fp = self._mem[4 + ns:4 + ns + fp.size]
        self._ip = self._mem[4 + ns + fp.size:].view(np.int64)
        if backend == "decoupled":
            # the batch kernel compiled for these model sizes is fetched on first run_batch
            self._kstep, self._kstep_v, self._kbatch = _k.step_diag, _k.step_diag_v, None
        else:
            self._kstep, self._kstep_v, self._kbatch = _k.step_general, _k.step_general_v, _k.batch_general
        self.reset()

    # -- packing for the kernels -----------------------------------------------------------
    def _pack(self) -> tuple[np.ndarray, np.ndarray]:
        model, gains = self.model, self.gains
        N, p, m, l = model.n_models, model.n_outputs, model.n_inputs, model.n_faults
        val = model.validity
        d = len(val.signals) if val is not None else 0
        ad = self.adaptive
        nmax = max(self._dims)
        H = _k.HEADER
        ip = np.zeros(H + 2 * N + 1 + 2 * d, dtype=np.int64)
        ip[[_k.H_N, _k.H_P, _k.H_M, _k.H_L, _k.H_NMAX, _k.H_NTOT, _k.H_D]] = [N, p, m, l, nmax, self._n, d]
        ip[_k.H_MODE] = _k.MODE[self.validity]
        ip[_k.H_FORM] = _k.FORM[ad.form] if ad is not None else 0
        ip[_k.H_COMP] = int(ad.compensate_fault) if ad is not None else 1
        ip[_k.H_FILT] = int(ad is not None and ad.filter_tau > 0)
        ip[_k.H_SQM] = int(self._square_m)
        ip[H:H + N] = self._dims
        ip[H + N:H + 2 * N + 1] = self._offsets
        if val is not None:
            is_y, idx = val.signal_index()
            ip[H + 2 * N + 1:H + 2 * N + 1 + d] = is_y.astype(int)
            ip[H + 2 * N + 1 + d:] = idx
        if self.backend == "decoupled":
            dyn = [np.array([np.diag(lm.A) for lm in model.models]),
                   np.array([lm.B for lm in model.models]),
                   np.array([np.diag(lm.C) for lm in model.models]),
                   np.array([lm.D for lm in model.models]),
                   np.array([np.diag(lm.E) for lm in model.models]),
                   np.array([np.diag(k) for k in gains.K_P]),
                   np.diag(gains.K_I), np.diag(model.M)]
        else:
            def pad(mats, rows, cols):
                out = np.zeros((N, rows, cols))
                for i, a in enumerate(mats):
                    out[i, :a.shape[0], :a.shape[1]] = a
                return out
            dyn = [pad([lm.A for lm in model.models], nmax, nmax),
                   pad([lm.B for lm in model.models], nmax, m),
                   pad([lm.C for lm in model.models], p, nmax),
                   pad([lm.D[:, None] for lm in model.models], nmax, 1)[:, :, 0],
                   pad([lm.E for lm in model.models], nmax, l),
                   pad(gains.K_P, nmax, p), gains.K_I, model.M]
        isig = 1.0 / ad.sigma if ad is not None else np.ones(p)      # kernels multiply by 1/σ
        lam = 1.0 - math.exp(-self.model.sample_time / ad.filter_tau) if (ad is not None and ad.filter_tau > 0) else 1.0
        floor = ad.denominator_floor if ad is not None else 0.0
        if val is not None:
            vparts = [val.centres, val.z_min, val.z_max]
            galpha = val.alpha
        else:
            vparts = []
            galpha = 0.0
        fp = np.concatenate([np.ravel(a) for a in dyn] + [isig] + [np.ravel(a) for a in vparts]
                            + [np.array([floor, lam, galpha])])
        return np.ascontiguousarray(fp, dtype=float), ip

    def _slices(self):
        p, l, N = self.model.n_outputs, self.model.n_faults, self.model.n_models
        o1 = self._n
        o2 = o1 + p
        o3 = o2 + l
        o4 = o3 + p
        o5 = o4 + self._ls
        return (slice(0, o1), slice(o1, o2), slice(o2, o3), slice(o3, o4), slice(o4, o5),
                slice(o5, o5 + N))

    # -- protocol -----------------------------------------------------------------------
    @property
    def n_models(self) -> int:
        return self.model.n_models

    @property
    def structure(self) -> str:
        """``"decoupled"`` when docs/method.md §4.2's channel decoupling applies, else ``"general"``."""
        return "decoupled" if is_decoupled(self.model, self.gains) else "general"

    def reset(self, u0: np.ndarray | None = None, y0: np.ndarray | None = None) -> None:
        """Restart; with ``u0`` (and ``y0``) warm-start x̂ and V̂ from the first sample
        (docs/method.md §4.6 safeguard 3).  Without arguments x̂ = 0, f̂ = 0, V̂ uniform."""
        model = self.model
        N, l = model.n_models, model.n_faults
        xs = [np.zeros(n) for n in self._dims]
        if u0 is not None:
            u0 = self._vec(u0, model.n_inputs, "u0")
            y0 = self._vec(y0, model.n_outputs, "y0") if y0 is not None else None
            if self.warm_start in ("steady_state", "output"):
                for i, lm in enumerate(model.models):
                    try:
                        xs[i] = lm.steady_state(u0)
                    except np.linalg.LinAlgError:
                        raise ValueError(f"warm start: local model {i} has an eigenvalue at 1 "
                                         f"(no equilibrium); use warm_start='output' or 'zero'") from None
                    if self.warm_start == "output" and y0 is not None:
                        xs[i] = xs[i] + np.linalg.pinv(lm.C) @ (y0 - lm.C @ xs[i])
        f = np.zeros(l)
        v = np.full(N, 1.0 / N)
        if self._v0 is not None:
            v = self._v0.copy()
        elif u0 is not None and y0 is not None:
            if model.validity is not None:
                v = model.validity.validities(u0[None, :], y0[None, :])[0]
            elif self.adaptive is not None:
                local = [lm.C @ x for lm, x in zip(model.models, xs)]
                a0 = AdaptiveValidityOptions(self.adaptive.sigma, self.adaptive.form,
                                             self.adaptive.denominator_floor, 0.0)
                v, _ = adaptive_validities_reference(y0, local, a0, v, model.sample_time)
        self._st[:] = 0.0
        self._st[:self._n] = np.concatenate(xs) if xs else []
        self._st[self._n:self._n + l] = f
        self._st[self._n + l:self._n + l + N] = v

    @staticmethod
    def _vec(v, size: int, name: str) -> np.ndarray:
        if type(v) is np.ndarray and v.dtype == np.float64 and v.ndim == 1 and v.shape[0] == size \
                and v.flags.c_contiguous:
            return v
        arr = np.ascontiguousarray(np.asarray(v, dtype=float).reshape(-1))
        if arr.shape[0] != size:
            raise ValueError(f"`{name}`: {arr.shape[0]} values, expected {size}")
        return arr

    def step(self, u: np.ndarray, y: np.ndarray, validities: np.ndarray | None = None) -> ObserverStep:
        """Process sample k: ``u`` (m,), ``y`` (p,) [, V(k) for validity='given'].  Returns the
        estimates at k; the internal state advances to k+1."""
        if self._given:
            if validities is None:
                raise ValueError("`validities`: required with validity='given'")
            vg = validities
        else:
            vg = self._vg_dummy
        if self._ref:
            m = self.model
            return self._reference(self._vec(u, m.n_inputs, "u"), self._vec(y, m.n_outputs, "y"),
                                   self._vec(vg, m.n_models, "validities"))
        buf = np.empty(self._buflen)
        try:
            # fast path: the compiled signatures accept C-contiguous float64 vectors only
            rc = self._kstep_v(self._mem, u, y, vg, buf) if self._given else self._kstep(self._mem, u, y, buf)
        except TypeError:
            m = self.model
            u, y = self._vec(u, m.n_inputs, "u"), self._vec(y, m.n_outputs, "y")
            if self._given:
                rc = self._kstep_v(self._mem, u, y, self._vec(vg, m.n_models, "validities"), buf)
            else:
                rc = self._kstep(self._mem, u, y, buf)
        if rc:
            self._size_error(u, y, vg)
        s = self._sl
        return ObserverStep(buf[s[0]], buf[s[1]], buf[s[2]], buf[s[3]], buf[s[4]], buf[s[5]])

    def _size_error(self, u, y, vg):
        m = self.model
        for name, size, arr in (("u", m.n_inputs, u), ("y", m.n_outputs, y), ("validities", m.n_models, vg)):
            if np.size(arr) != size:
                raise ValueError(f"`{name}`: {np.size(arr)} values, expected {size}")
        raise ValueError("step: input sizes rejected by the kernel")

    def _reference(self, u, y, vg) -> ObserverStep:
        st = self._unpack_state()
        out, new = reference_step(self.model, self.gains, st, u, y, self.validity, self.adaptive, vg)
        self._pack_state(new)
        return out

    def _unpack_state(self) -> dict:
        n, l, N = self._n, self.model.n_faults, self.model.n_models
        st = self._st
        return {"x": [st[self._offsets[i]:self._offsets[i + 1]].copy() for i in range(N)],
                "f": st[n:n + l].copy(), "v_prev": st[n + l:n + l + N].copy(),
                "n_held": int(st[n + l + N]), "k": int(st[n + l + N + 1])}

    def _pack_state(self, s: Mapping[str, Any]) -> None:
        n, l, N = self._n, self.model.n_faults, self.model.n_models
        self._st[:n] = np.concatenate([np.asarray(x, dtype=float) for x in s["x"]])
        self._st[n:n + l] = s["f"]
        self._st[n + l:n + l + N] = s["v_prev"]
        self._st[n + l + N] = s["n_held"]
        self._st[n + l + N + 1] = s["k"]

    def run_batch(self, U: np.ndarray, Y: np.ndarray, V: np.ndarray | None = None) -> ObserverBatch:
        """Process a whole record: ``U`` (K, m), ``Y`` (K, p) [, ``V`` (K, N) for 'given'].
        Same numbers as calling :meth:`step` K times (and the state ends at K)."""
        model = self.model
        U = np.ascontiguousarray(np.asarray(U, dtype=float))
        Y = np.ascontiguousarray(np.asarray(Y, dtype=float))
        if U.ndim == 1:
            U = U.reshape(-1, 1) if model.n_inputs == 1 else U.reshape(1, -1)
        if Y.ndim != 2 or Y.shape[1] != model.n_outputs:
            raise ValueError(f"`Y`: shape {Y.shape}, expected (K, {model.n_outputs})")
        K = Y.shape[0]
        if U.shape != (K, model.n_inputs):
            raise ValueError(f"`U`: shape {U.shape}, expected ({K}, {model.n_inputs})")
        N = model.n_models
        if self.validity == "given":
            if V is None:
                raise ValueError("`V`: required with validity='given'")
            VG = np.ascontiguousarray(np.asarray(V, dtype=float))
            if VG.shape != (K, N):
                raise ValueError(f"`V`: shape {VG.shape}, expected ({K}, {N})")
        else:
            VG = self._vg_dummy.reshape(1, N) if self.backend != "reference" else None
        if self.backend == "reference":
            steps = [self._reference(U[k], Y[k], VG[k] if self.validity == "given" else None)
                     for k in range(K)]
            if not steps:
                return self._empty_batch()
            return ObserverBatch.from_steps(steps)
        # one interleaved row per sample (sequential writes); the fields are column views
        OUT = np.empty((K, self._width))
        if self._kbatch is None:
            # decoupled: the streaming kernel compiled with the model sizes as constants (same
            # numbers, ≈ 1.5× faster: LLVM unrolls the per-model and per-channel loops)
            ip = self._ip
            self._kbatch = _k.batch_diag_sized(ip[_k.H_N], ip[_k.H_P], ip[_k.H_M])
        self._kbatch(self._fp, self._ip, self._st, U, Y, VG, OUT, np.zeros(self._nwork))
        sl = self._sl
        return ObserverBatch(OUT[:, sl[0]], OUT[:, sl[1]], OUT[:, sl[2]], OUT[:, sl[3]], OUT[:, sl[4]],
                             OUT[:, sl[5]])

    def _empty_batch(self) -> ObserverBatch:
        m = self.model
        return ObserverBatch(np.zeros((0, self._n)), np.zeros((0, m.n_outputs)), np.zeros((0, m.n_faults)),
                             np.zeros((0, m.n_outputs)), np.zeros((0, self._ls)), np.zeros((0, m.n_models)))

    # -- state --------------------------------------------------------------------------
    @property
    def n_held(self) -> int:
        """How many samples the adaptive-validity guard held V̂ (docs/method.md §4.6 safeguard 2)."""
        return int(self._st[self._n + self.model.n_faults + self.model.n_models])

    def get_state(self) -> dict:
        """Plain-data state: x̂(k), f̂(k), V̂(k−1), guard counter and sample count."""
        s = self._unpack_state()
        return {"kind": self.kind, "x_hat": np.concatenate(s["x"]).tolist(), "f_hat": s["f"].tolist(),
                "validities": s["v_prev"].tolist(), "n_held": s["n_held"], "k": s["k"]}

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore a state from :meth:`get_state` (checks every length)."""
        n, l, N = self._n, self.model.n_faults, self.model.n_models
        for key, size in (("x_hat", n), ("f_hat", l), ("validities", N)):
            if key not in state:
                raise ValueError(f"state: `{key}` is missing")
            if len(state[key]) != size:
                raise ValueError(f"state: `{key}` has {len(state[key])} values, expected {size}")
        x = np.asarray(state["x_hat"], dtype=float)
        self._st[:n] = x
        self._st[n:n + l] = np.asarray(state["f_hat"], dtype=float)
        self._st[n + l:n + l + N] = np.asarray(state["validities"], dtype=float)
        self._st[n + l + N] = float(state.get("n_held", 0))
        self._st[n + l + N + 1] = float(state.get("k", 0))

    # -- construction from files ------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], base_dir: str | Path = ".") -> "PIMultiObserver":
        """Build from ``{kind: pi_multiobserver, model: FILE, gains: FILE|{K_P, K_I}, validity,
        adaptive: {sigma, form, denominator_floor, filter_tau, compensate_fault}, warm_start,
        initial_validities, backend, fault_names}``; paths relative to ``base_dir``."""
        base_dir = Path(base_dir)
        cfg = dict(cfg)
        known = {"kind", "model", "gains", "validity", "adaptive", "warm_start", "initial_validities",
                 "backend", "fault_names"}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"observer config: unknown keys {sorted(unknown)} (expected {sorted(known)})")
        if cfg.get("kind", cls.kind) != cls.kind:
            raise ValueError(f"observer config: `kind` = {cfg['kind']!r}, expected {cls.kind!r}")
        for key in ("model", "gains"):
            if key not in cfg:
                raise ValueError(f"observer config: `{key}` is missing")
        model = cfg["model"]
        if isinstance(model, (str, Path)):
            model = DecoupledMultiModel.load(_resolve(model, base_dir))
        elif isinstance(model, Mapping):
            model = DecoupledMultiModel.from_dict(model)
        gains = cfg["gains"]
        if isinstance(gains, (str, Path)):
            gains = PIGains.load(_resolve(gains, base_dir))
        elif isinstance(gains, Mapping):
            gains = PIGains.from_dict({"format": GAINS_FORMAT, "format_version": GAINS_FORMAT_VERSION,
                                       **gains})
        return cls(model, gains, validity=cfg.get("validity"), adaptive=cfg.get("adaptive"),
                   warm_start=cfg.get("warm_start", "steady_state"),
                   initial_validities=cfg.get("initial_validities"),
                   backend=cfg.get("backend", "auto"), fault_names=cfg.get("fault_names"))


def _resolve(path: str | Path, base_dir: Path) -> Path:
    p = Path(path)
    if not p.is_absolute():
        p = base_dir / p
    if not p.is_file():
        # shipped presets may be named without a directory
        from fdi_monitor.resources import config_path

        try:
            return config_path(Path(path).name)
        except FileNotFoundError:
            raise FileNotFoundError(f"{p}: file not found (relative paths are relative to {base_dir})") from None
    return p


register(PIMultiObserver.kind, PIMultiObserver)
