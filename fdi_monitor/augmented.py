"""Augmented descriptor systems of a T-S model for the PMID and PD observers of paper [SAT]
(eqs. (14)-(15), (22)-(23), (26)-(28)), the derivative gain and the rank conditions (19)-(20).

Pieces, all generic (any :class:`~fdi_monitor.ts_model.TSDescriptorModel`, singular E or not):

* :func:`augment_pmid` — augmentation (14)-(15) with ``q`` integral actions:
  ``x̄ = [x; φ_1; …; φ_q]``, ``φ_j = f^{(q−j)}`` (so ``φ_q = f``), ``Ē = diag(E, I, …, I)``,
  ``Ā_i`` with ``F`` acting on ``φ_q`` and the chain ``φ̇_j = φ_{j−1}``, ``M̄ = [D̄, G]``.
* :func:`augment_pd` — the corrected PD (docs/method.md §5.7): ``x_a = f``,
  ``ẋ_a = −x_a + (f + ḟ)``, ``Ē = diag(E, I)``, ``Ā_i = [A_i F; 0 −I]``, ``M̄ = diag(D, I)``.
* :func:`literal_pd_check` — the paper's literal PD (26)-(28) (``Ē = diag(E, 0)``): it can
  never be built because ``rank [Ē; C̄] < n̄`` makes ``S = Ē + L̄_d C̄`` singular for *every*
  ``L_d``; the function always raises :class:`DescriptorRankError` with that explanation.
* :func:`derivative_gain` — ``L̄_d`` by the SVD construction (22)-(23) when ``Ē`` is singular;
  when ``Ē`` is nonsingular (22) gives 0 and ``L̄_d = ρ_d [C⁺; 0]`` is used
  (docs/method.md §5.4).  Returns ``S = Ē + L̄_d C̄``.
* :func:`check_rank_conditions` — (19)-(20) of the paper with errors that say which condition
  fails, for which rule and at which ``s``.

They sit below both :mod:`fdi_monitor.synthesis.descriptor_lmi` and
:mod:`fdi_monitor.observers.descriptor` (which re-exports them).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from fdi_monitor.ts_model import TSDescriptorModel

__all__ = ["DescriptorRankError", "AugmentedDescriptor", "augment_pmid", "augment_pd",
           "augment_pd_literal", "literal_pd_check", "derivative_gain", "check_rank_conditions",
           "check_augmented", "build_augmented"]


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
        ``"pmid"``, ``"pd"`` (corrected, docs/method.md §5.7) or ``"pd_literal"`` (paper (26)-(28)).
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
    """Augmentation (14)-(15) with ``q ≥ 1`` integral actions (docs/method.md §5.3).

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
    """Corrected PD observer structure (docs/method.md §5.7): ``x_a = f``, ``ẋ_a = −x_a + (f + ḟ)``.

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
    (the corrected PD of docs/method.md §5.7) instead.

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
            f"cannot give x̂. Use the corrected PD of docs/method.md §5.7 (augment_pd / structure 'pd').",
            {"rank": r, "n_bar": nb, "min_sigma_S": sig, "trials": int(trials)})
    return None  # pragma: no cover - unreachable for this structure


# ----------------------------------------------------------------------------------------
# derivative gain and rank conditions
# ----------------------------------------------------------------------------------------
def derivative_gain(E: np.ndarray, C: np.ndarray, rho_d: float = 1.0,
                    n_plant: int | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Derivative gain ``L̄_d`` and ``S = Ē + L̄_d C̄`` (docs/method.md §5.4, eqs. 22-23).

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
        # (22) gives L_d = 0 for nonsingular Ē; documented choice [ρ_d C⁺; 0] (docs/method.md §5.4)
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
    """Conditions (19)-(20) of the paper (docs/method.md §5.5) for the PMID observer.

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
