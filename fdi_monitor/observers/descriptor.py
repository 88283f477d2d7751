"""Fuzzy descriptor PMID (any q ≥ 1) and corrected PD observers (seed 001; SPEC C.3-C.7).

Pieces, all generic (any :class:`~fdi_monitor.ts_model.TSDescriptorModel`, singular E or not):

* :func:`augment_pmid` — augmentation (14)-(15) with ``q`` integral actions:
  ``x̄ = [x; φ_1; …; φ_q]``, ``φ_j = f^{(q−j)}`` (so ``φ_q = f``), ``Ē = diag(E, I, …, I)``,
  ``Ā_i`` with ``F`` acting on ``φ_q`` and the chain ``φ̇_j = φ_{j−1}``, ``M̄ = [D̄, G]``.
* :func:`augment_pd` — the corrected PD of SPEC C.7: ``x_a = f``, ``ẋ_a = −x_a + (f + ḟ)``,
  ``Ē = diag(E, I)``, ``Ā_i = [A_i F; 0 −I]``, ``M̄ = diag(D, I)``.
* :func:`literal_pd_check` — the paper's literal PD (26)-(28) (``Ē = diag(E, 0)``): it can
  never be built because ``rank [Ē; C̄] < n̄`` makes ``S = Ē + L̄_d C̄`` singular for *every*
  ``L_d``; the function always raises :class:`DescriptorRankError` with that explanation.
* :func:`derivative_gain` — ``L̄_d`` by the SVD construction (22)-(23) (SPEC C.4) when ``Ē``
  is singular; when ``Ē`` is nonsingular (22) gives 0 and the documented choice
  ``L̄_d = ρ_d [C⁺; 0]`` is used (SPEC C.4, E.15).  Returns ``S = Ē + L̄_d C̄``.
* :func:`check_rank_conditions` — (19)-(20) of the paper with errors that say which condition
  fails, for which rule and at which ``s``.
* :class:`DescriptorGains` — gains file (YAML) and :class:`DescriptorObserver` — the
  implementable observer (16) of SPEC C.5, registered as observer kind ``"descriptor"``.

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
(SPEC C.5) with ``x̂_0 = 0`` or, with a warm start ``reset(y0=...)``, ``x̂_0 = [C⁺ y_0; 0]``.

The step and the batch path run the same compiled kernel (numba), so they give identical
numbers; the rule weights come from the same elementwise numpy code for one row or many.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fdi_monitor.plaindata import load_yaml, to_plain, write_yaml

from fdi_monitor.ts_model import BoxMemberships, SingleRule, TSDescriptorModel, _box_weights

try:  # numba is an install requirement; the pure-python fallback keeps imports working
    from numba import njit
except ImportError:  # pragma: no cover
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

__all__ = ["DescriptorRankError", "AugmentedDescriptor", "augment_pmid", "augment_pd",
           "augment_pd_literal", "literal_pd_check", "derivative_gain", "check_rank_conditions",
           "check_augmented", "DescriptorGains", "DescriptorObserver", "GAINS_FORMAT"]

GAINS_FORMAT = "fdi_monitor/descriptor_gains"
GAINS_FORMAT_VERSION = 1


class DescriptorRankError(ValueError):
    """A rank condition of the descriptor observer fails; the message names the condition,
    the rule and the rank found.  ``details`` holds the figures as plain data."""

    def __init__(self, message: str, details: Mapping[str, Any] | None = None):
        super().__init__(message)
        self.details = dict(details or {})


def _rank(M: np.ndarray, rtol: float = 1e-9) -> int:
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > rtol * max(1.0, s[0])))


# ----------------------------------------------------------------------------------------
# augmentations
# ----------------------------------------------------------------------------------------
@dataclass
class AugmentedDescriptor:
    """``Ē dx̄/dt = Σ w_i Ā_i x̄ + B̄ u + M̄ d̄``, ``y = C̄ x̄``; ``f̂ = x̄[fault_slice]``.

    Attributes
    ----------
    structure : str
        ``"pmid"``, ``"pd"`` (corrected, SPEC C.7) or ``"pd_literal"`` (paper (26)-(28)).
    q : int
        Number of integral actions (PMID), 1 for PD.
    n, k : int
        Plant state and fault dimensions.
    E, A, B, C, M : arrays
        Augmented matrices; ``A`` is a list (one per rule); ``M`` is the input matrix of the
        exogenous signal ``d̄`` in the error dynamics (``[D̄, G]`` for PMID, ``diag(D, I)`` for PD).
    fault_slice : slice
        Where the fault estimate sits in ``x̄``.
    fault_scale : (k, k) array
        ``f̂ = fault_scale @ x̄[fault_slice]`` (``F⁻¹`` for the literal PD, else identity).
    """

    structure: str
    q: int
    n: int
    k: int
    E: np.ndarray
    A: list
    B: np.ndarray
    C: np.ndarray
    M: np.ndarray
    fault_slice: slice
    fault_scale: np.ndarray

    @property
    def n_bar(self) -> int:
        return self.E.shape[0]


def augment_pmid(model: TSDescriptorModel, q: int = 1) -> AugmentedDescriptor:
    """Augmentation (14)-(15) with ``q ≥ 1`` integral actions (SPEC C.3).

    ``x̄ = [x; φ_1; …; φ_q]``, ``φ_j = f^{(q−j)}``; ``M̄ = [D̄, G]`` with ``G`` injecting
    ``f^{(q)}`` into ``φ̇_1``.
    """
    if not isinstance(q, (int, np.integer)) or isinstance(q, bool) or q < 1:
        raise ValueError(f"`q` = {q!r}: the number of integral actions must be an integer ≥ 1")
    q = int(q)
    n, k, p, m = model.n, model.n_faults, model.n_outputs, model.n_inputs
    nb = n + q * k
    E = np.eye(nb)
    E[:n, :n] = model.E
    As = []
    for Ai in model.A:
        A = np.zeros((nb, nb))
        A[:n, :n] = Ai
        A[:n, n + (q - 1) * k:] = model.F          # F acts on φ_q = f
        for j in range(1, q):                       # φ̇_{j+1} = φ_j
            A[n + j * k:n + (j + 1) * k, n + (j - 1) * k:n + j * k] = np.eye(k)
        As.append(A)
    B = np.vstack([model.B, np.zeros((q * k, m))])
    C = np.hstack([model.C, np.zeros((p, q * k))])
    D = np.vstack([model.D, np.zeros((q * k, model.n_disturbances))])
    G = np.zeros((nb, k))
    G[n:n + k] = np.eye(k)
    M = np.hstack([D, G])
    return AugmentedDescriptor("pmid", q, n, k, E, As, B, C, M,
                               slice(n + (q - 1) * k, n + q * k), np.eye(k))


def augment_pd(model: TSDescriptorModel) -> AugmentedDescriptor:
    """Corrected PD observer structure (SPEC C.7): ``x_a = f``, ``ẋ_a = −x_a + (f + ḟ)``.

    ``Ē = diag(E, I_k)``, ``Ā_i = [A_i F; 0 −I]``, ``B̄ = [B; 0]``, ``M̄ = diag(D, I_k)``
    (``d̄ = [d; f + ḟ]``), ``C̄ = [C 0]``.
    """
    n, k, p, m = model.n, model.n_faults, model.n_outputs, model.n_inputs
    nb = n + k
    E = np.eye(nb)
    E[:n, :n] = model.E
    As = []
    for Ai in model.A:
        A = np.zeros((nb, nb))
        A[:n, :n] = Ai
        A[:n, n:] = model.F
        A[n:, n:] = -np.eye(k)
        As.append(A)
    nd = model.n_disturbances
    M = np.zeros((nb, nd + k))
    M[:n, :nd] = model.D
    M[n:, nd:] = np.eye(k)
    return AugmentedDescriptor("pd", 1, n, k, E, As, np.vstack([model.B, np.zeros((k, m))]),
                               np.hstack([model.C, np.zeros((p, k))]), M, slice(n, n + k), np.eye(k))


def augment_pd_literal(model: TSDescriptorModel) -> AugmentedDescriptor:
    """The paper's literal PD structure (26)-(28): ``x_a = F f``, ``Ē = diag(E, 0)``,
    ``Ā_i = [A_i I; 0 −I]``, ``C̄ = [C 0]``.  Only for :func:`literal_pd_check`."""
    n, k, p, m = model.n, model.n_faults, model.n_outputs, model.n_inputs
    nb = 2 * n          # x_a = F f lives in R^n, as in the paper
    E = np.zeros((nb, nb))
    E[:n, :n] = model.E
    As = []
    for Ai in model.A:
        A = np.zeros((nb, nb))
        A[:n, :n] = Ai
        A[:n, n:] = np.eye(n)
        A[n:, n:] = -np.eye(n)
        As.append(A)
    nd = model.n_disturbances
    M = np.vstack([model.D, np.zeros((n, nd))])
    scale = np.linalg.pinv(model.F)
    return AugmentedDescriptor("pd_literal", 1, n, k, E, As, np.vstack([model.B, np.zeros((n, m))]),
                               np.hstack([model.C, np.zeros((p, n))]), M, slice(n, 2 * n), scale)


def literal_pd_check(model: TSDescriptorModel, trials: int = 100, seed: int = 0) -> None:
    """Try to build the paper's literal PD observer (26)-(28); it always fails.

    With ``Ē = diag(E, 0)`` and ``C̄ = [C 0]`` the last ``n`` columns of both ``Ē`` and ``C̄``
    are zero, so ``S = Ē + L̄_d C̄`` has ``n`` zero columns for *every* ``L_d``: the algebraic
    equation (28) ``S x̂ = ξ + L̄_d y`` cannot be solved for ``x̂``.  The function shows it
    (``rank [Ē; C̄]`` and the smallest singular value of ``S`` over ``trials`` random ``L_d``
    drawn with ``seed``) and raises :class:`DescriptorRankError`; use :func:`augment_pd`
    (the corrected PD of SPEC C.7) instead.

    Raises
    ------
    DescriptorRankError
        Always for this structure; ``details`` has ``rank``, ``n_bar``, ``min_sigma_S``.
    """
    aug = augment_pd_literal(model)
    nb, p = aug.n_bar, aug.C.shape[0]
    r = _rank(np.vstack([aug.E, aug.C]))
    rng = np.random.default_rng(seed)
    sig = min(float(np.linalg.svd(aug.E + rng.normal(scale=10.0, size=(nb, p)) @ aug.C,
                                  compute_uv=False)[-1]) for _ in range(int(trials)))
    if r < nb:
        raise DescriptorRankError(
            f"literal PD observer (paper eqs. 26-28) cannot be built: rank [Ē; C̄] = {r} < "
            f"n̄ = {nb}, because Ē = diag(E, 0) and C̄ = [C 0] have zero columns for the "
            f"auxiliary state x_a = F f. Hence S = Ē + L̄_d C̄ is singular for every L_d "
            f"(smallest singular value of S over {trials} random L_d: {sig:.3g}) and eq. (28) "
            f"cannot give x̂. Use the corrected PD of SPEC C.7 (augment_pd / structure 'pd').",
            {"rank": r, "n_bar": nb, "min_sigma_S": sig, "trials": int(trials)})
    return None  # pragma: no cover - unreachable for this structure


# ----------------------------------------------------------------------------------------
# derivative gain and rank conditions
# ----------------------------------------------------------------------------------------
def derivative_gain(E: np.ndarray, C: np.ndarray, rho_d: float = 1.0,
                    n_plant: int | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Derivative gain ``L̄_d`` and ``S = Ē + L̄_d C̄`` (SPEC C.4, eqs. 22-23).

    Singular ``Ē`` (rank m < n̄): ``Ē = U diag(Σ_m, 0) Vᵀ``, ``C̄ V = [C_1 C_2]``,
    ``L̄_d = U [0; ρ_d (C_2ᵀC_2)⁻¹ C_2ᵀ]``; needs ``rank C_2 = n̄ − m`` (impulse observability,
    i.e. ``rank [Ē; C̄] = n̄``).  Nonsingular ``Ē``: (22) gives 0, so the documented choice
    ``L̄_d = ρ_d C̄⁺`` restricted to the plant rows is used (``[ρ_d C⁺; 0]``; ``ρ_d = 0`` gives the
    PMI observer).  ``n_plant`` is the number of plant states (rows that get ``ρ_d C⁺``; the
    augmented fault rows get 0); default: all rows.

    Returns
    -------
    L_d : (n̄, p), S : (n̄, n̄), info : dict (method, rank_E, cond_S)

    Raises
    ------
    DescriptorRankError
        ``rank [Ē; C̄] < n̄`` (S would be singular for every ``L_d``) or S singular.
    ValueError
        ``rho_d`` not a finite number (``> 0`` required for singular ``Ē``).
    """
    E = np.asarray(E, dtype=float)
    C = np.asarray(C, dtype=float)
    nb, p = E.shape[0], C.shape[0]
    rho_d = float(rho_d)
    if not math.isfinite(rho_d) or rho_d < 0:
        raise ValueError(f"`rho_d` = {rho_d}: must be a finite number ≥ 0")
    U, s, Vt = np.linalg.svd(E)
    m = int(np.sum(s > 1e-9 * max(1.0, s[0] if s.size else 1.0)))
    if m < nb:
        r = _rank(np.vstack([E, C]))
        if r < nb:
            raise DescriptorRankError(
                f"derivative gain (22): rank [Ē; C̄] = {r} < n̄ = {nb} (rank C_2 = "
                f"{r - m} < n̄ − rank Ē = {nb - m}): the system is not impulse observable, so "
                "S = Ē + L̄_d C̄ is singular for every L_d", {"rank": r, "n_bar": nb, "rank_E": m})
        if rho_d <= 0:
            raise ValueError(f"`rho_d` = {rho_d}: must be > 0 when Ē is singular (eq. 22)")
        C2 = (C @ Vt.T)[:, m:]
        low = rho_d * np.linalg.solve(C2.T @ C2, C2.T)
        L_d = U @ np.vstack([np.zeros((m, p)), low])
        method = "svd (22)-(23)"
    else:
        # (22) gives L_d = 0 for nonsingular Ē; documented choice [ρ_d C⁺; 0] (SPEC C.4)
        n_plant = nb if n_plant is None else int(n_plant)
        L_d = np.zeros((nb, p))
        L_d[:n_plant] = rho_d * np.linalg.pinv(C[:, :n_plant])
        method = "rho_d C+ (nonsingular E)"
    S = E + L_d @ C
    sv = np.linalg.svd(S, compute_uv=False)
    if sv[-1] <= 1e-12 * max(1.0, sv[0]):
        raise DescriptorRankError(f"derivative gain: S = Ē + L̄_d C̄ is singular (σ_min = {sv[-1]:.3g}) "
                                  f"for rho_d = {rho_d}; choose another rho_d", {"sigma_min": sv[-1]})
    return L_d, S, {"method": method, "rank_E": m, "cond_S": float(sv[0] / sv[-1]), "rho_d": rho_d}


def _finite_gen_eigs(A: np.ndarray, E: np.ndarray) -> np.ndarray:
    from scipy.linalg import eigvals

    lam = eigvals(A, E)
    return lam[np.isfinite(lam)]


def check_rank_conditions(model: TSDescriptorModel) -> dict:
    """Conditions (19)-(20) of the paper (SPEC C.5) for the PMID observer.

    * (19a) ``rank [E; C] = n`` — needed for S to be nonsingular;
    * (19b) ``rank [sE − A_i; C] = n`` at every finite generalised eigenvalue ``s`` of
      ``(A_i, E)`` (so for all ``s``), every rule;
    * (20)  ``rank [A_i F; C 0] = n + k`` every rule (the integrators added for the fault
      stay observable; needs ``p ≥ k``).

    Returns a report ``{"rank_EC": .., "rank_fault": [..], "checked_modes": ..}``.

    Raises
    ------
    DescriptorRankError naming the condition, the rule and the value of ``s``.
    """
    n, k = model.n, model.n_faults
    E, C, F = model.E, model.C, model.F
    r = _rank(np.vstack([E, C]))
    if r < n:
        raise DescriptorRankError(f"rank condition (19): rank [E; C] = {r} < n = {n}: S = Ē + L̄_d C̄ "
                                  "is singular for every L_d (not impulse observable)",
                                  {"condition": "19a", "rank": r, "n": n})
    modes = 0
    fault_ranks = []
    for i, Ai in enumerate(model.A):
        for s in _finite_gen_eigs(Ai, E):
            rs = _rank(np.vstack([s * E - Ai, C.astype(complex)]))
            modes += 1
            if rs < n:
                raise DescriptorRankError(
                    f"rank condition (19): rule {i}: rank [sE − A_i; C] = {rs} < n = {n} at "
                    f"s = {s:.6g}: this mode is unobservable from y", {"condition": "19b", "rule": i,
                                                                      "s": complex(s), "rank": rs})
        rf = _rank(np.block([[Ai, F], [C, np.zeros((C.shape[0], k))]]))
        fault_ranks.append(rf)
        if rf < n + k:
            raise DescriptorRankError(
                f"rank condition (20): rule {i}: rank [A_i F; C 0] = {rf} < n + k = {n + k}: the "
                f"{k} fault(s) cannot be estimated from the {C.shape[0]} output(s) (needs p ≥ k and "
                "no invariant zero at s = 0)", {"condition": "20", "rule": i, "rank": rf})
    return {"rank_EC": r, "rank_fault": fault_ranks, "checked_modes": modes}


def check_augmented(aug: AugmentedDescriptor) -> dict:
    """Generic guard on the augmented pencil: ``rank [Ē; C̄] = n̄`` and
    ``rank [sĒ − Ā_i; C̄] = n̄`` at every finite generalised eigenvalue of ``(Ā_i, Ē)``."""
    nb = aug.n_bar
    r = _rank(np.vstack([aug.E, aug.C]))
    if r < nb:
        raise DescriptorRankError(f"augmented system ({aug.structure}): rank [Ē; C̄] = {r} < n̄ = {nb}",
                                  {"rank": r, "n_bar": nb})
    for i, Ai in enumerate(aug.A):
        for s in _finite_gen_eigs(Ai, aug.E):
            rs = _rank(np.vstack([s * aug.E - Ai, aug.C.astype(complex)]))
            if rs < nb:
                raise DescriptorRankError(
                    f"augmented system ({aug.structure}): rule {i}: rank [sĒ − Ā_i; C̄] = {rs} < {nb} "
                    f"at s = {s:.6g}: unobservable mode", {"rule": i, "s": complex(s), "rank": rs})
    return {"rank_EC": r}


def build_augmented(model: TSDescriptorModel, structure: str, q: int = 1) -> AugmentedDescriptor:
    """Augmented system for ``structure`` ∈ {"pmid", "pd"} (``"pd_literal"`` → the check)."""
    if structure == "pmid":
        return augment_pmid(model, q)
    if structure == "pd":
        return augment_pd(model)
    if structure == "pd_literal":
        literal_pd_check(model)
    raise ValueError(f"`structure` = {structure!r}: must be 'pmid' or 'pd' "
                     "('pd_literal' is ill-posed, see literal_pd_check)")


__all__.append("build_augmented")


# ----------------------------------------------------------------------------------------
# gains file
# ----------------------------------------------------------------------------------------
@dataclass
class DescriptorGains:
    """Gains of a descriptor observer (SPEC C.5): ``S``, ``L̄_d`` and per-rule ``L_p^i``
    (augmented, ``n̄ × p``: rows ``[L_p; L_i^1; …; L_i^q]``), plus the design's ``P``, ``γ``
    and a summary of how they were obtained (``design``)."""

    structure: str
    q: int
    rho_d: float
    S: np.ndarray
    L_d: np.ndarray
    L_p: list
    P: np.ndarray | None = None
    gamma: float | None = None
    design: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.structure not in ("pmid", "pd"):
            raise ValueError(f"gains `structure` = {self.structure!r}: must be 'pmid' or 'pd'")
        self.S = np.asarray(self.S, dtype=float)
        self.L_d = np.asarray(self.L_d, dtype=float)
        self.L_p = [np.asarray(L, dtype=float) for L in self.L_p]
        if self.P is not None:
            self.P = np.asarray(self.P, dtype=float)
        nb = self.S.shape[0]
        if self.S.shape != (nb, nb):
            raise ValueError(f"gains `S`: shape {self.S.shape} is not square")
        if self.L_d.ndim != 2 or self.L_d.shape[0] != nb:
            raise ValueError(f"gains `L_d`: shape {self.L_d.shape}, expected ({nb}, p)")
        for i, L in enumerate(self.L_p):
            if L.shape != self.L_d.shape:
                raise ValueError(f"gains `L_p[{i}]`: shape {L.shape}, expected {self.L_d.shape}")

    def to_dict(self) -> dict:
        return {"format": GAINS_FORMAT, "format_version": GAINS_FORMAT_VERSION,
                "structure": self.structure, "q": int(self.q), "rho_d": float(self.rho_d),
                "gamma": None if self.gamma is None else float(self.gamma),
                "S": self.S.tolist(), "L_d": self.L_d.tolist(),
                "L_p": [L.tolist() for L in self.L_p],
                "P": None if self.P is None else self.P.tolist(),
                "design": to_plain(self.design)}

    def save(self, path: str | Path, header: str = "") -> None:
        write_yaml(path, self.to_dict(), header, width=160)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "DescriptorGains":
        if not isinstance(d, Mapping) or d.get("format") != GAINS_FORMAT:
            raise ValueError(f"gains file: `format` must be {GAINS_FORMAT!r}")
        if d.get("format_version") != GAINS_FORMAT_VERSION:
            raise ValueError(f"gains file: `format_version` = {d.get('format_version')!r}: expected "
                             f"{GAINS_FORMAT_VERSION}")
        for key in ("structure", "S", "L_d", "L_p"):
            if key not in d:
                raise ValueError(f"gains file: `{key}` is missing")
        return cls(structure=d["structure"], q=int(d.get("q", 1)), rho_d=float(d.get("rho_d", 0.0)),
                   S=d["S"], L_d=d["L_d"], L_p=list(d["L_p"]), P=d.get("P"), gamma=d.get("gamma"),
                   design=dict(d.get("design") or {}))

    @classmethod
    def load(cls, path: str | Path) -> "DescriptorGains":
        return load_yaml(path, cls.from_dict)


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


@njit(cache=True, fastmath=False)
def _descriptor_step_flat(xi, u, y, fmem, imem, out):
    """:func:`_descriptor_step` for one sample given as vectors ``u`` (m,), ``y`` (p,)."""
    _descriptor_step(xi, u.reshape((1, u.shape[0])), y.reshape((1, y.shape[0])), fmem, imem, out)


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
    """Implementable fuzzy descriptor observer (16) (SPEC C.5), PMID (any q) or corrected PD.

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
        Initial augmented estimate ``x̂_0`` (default 0, SPEC C.9).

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

    def error_matrices(self) -> np.ndarray:
        """``S⁻¹(Ā_i − L_p^i C̄)`` per rule (the error dynamics of SPEC C.5)."""
        return np.stack([self._Sinv @ (Ai - Li @ self.aug.C) for Ai, Li in zip(self.aug.A, self.gains.L_p)])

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

    @property
    def flat_layout(self) -> tuple | None:
        """``(size, slices)`` of :meth:`step_into`'s buffer: its length and the slices of
        ``x_hat, y_hat, f_hat, residual, fault_signal, validities`` in it (``f_hat`` and
        ``fault_signal`` are the same numbers); None without the fused step."""
        if self._step_args is None:
            return None
        size, sx, sy, sr, sf, sw = self._step_args[1]
        return size, (sx, sy, sf, sr, sf, sw)

    def step_into(self, u: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
        """:meth:`step` writing the fields of its result into ``out`` (layout
        :attr:`flat_layout`): the same compiled call, without the result object.  ``u``
        (m,) and ``y`` (p,) must be C-contiguous float64 vectors of the right sizes."""
        if not self._started:
            self._start(y)
        fmem, imem = self._step_args[0]
        _descriptor_step_flat(self._xi, u, y, fmem, imem, out)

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
    try:
        from fdi_monitor.observers import register
    except ImportError:  # pragma: no cover - registry not present
        return
    register("descriptor", DescriptorObserver)


_register()
