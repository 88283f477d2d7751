"""LMI (21)/(30) for the fuzzy descriptor PMID / PD observers, with a disk pole region
([SAT]; docs/method.md §5.6, §5.7).

For every rule ``i``, with a common ``P = Pᵀ ≻ 0``, free ``Y_i`` and ``S = Ē + L̄_d C̄`` fixed
beforehand by the derivative gain (docs/method.md §5.4)::

    [ He(P S⁻¹Ā_i) − C̄ᵀY_iᵀ − Y_i C̄ + C_zᵀC_z    P S⁻¹M̄ ]
    [ M̄ᵀS⁻ᵀP                                     −γ² I   ]  ≺ 0                       (21)

    [ −r P                         P(S⁻¹Ā_i − c I) − Y_i C̄ ]
    [ (P(S⁻¹Ā_i − c I) − Y_i C̄)ᵀ   −r P                    ]  ⪯ 0        (disk |λ − c| ≤ r)

and ``L_p^i = S P⁻¹ Y_i``.  (21) gives ``‖z‖₂ < γ ‖d̄‖₂`` for the error dynamics
``ė = S⁻¹ Σ w_i (Ā_i − L_p^i C̄) e + S⁻¹ M̄ d̄``; the disk (Chilali & Gahinet 1996) bounds the
gains, without which minimising γ drives them to infinity.  Both constraints are affine in
the rule matrix with a common P, so every convex blend of the rules satisfies them too.
(30) is the same LMI with the PD structure's ``M̄`` (docs/method.md §5.7).

Objectives: ``"gamma"`` minimises ``γ²``; ``"trace"`` fixes ``γ`` and minimises ``trace P``.
Performance output ``z``: ``"state"`` (``C_z = I``, the paper's ``z = e``) or ``"fault"``
(``C_z`` selects the fault-estimate error).

The solver's answer is not trusted: the returned :class:`Certificate` holds the largest
eigenvalue of each vertex LMI (21) rebuilt with numpy from the *returned* ``L_p^i`` and ``P``
(``Y_i = P S⁻¹ L_p^i``), the disk LMI eigenvalues, and the closed-loop poles per rule.
"""
from __future__ import annotations

import math
import time

import numpy as np

from fdi_monitor.augmented import (AugmentedDescriptor, build_augmented, check_augmented, check_rank_conditions,
                                   derivative_gain)
from fdi_monitor.gains import DescriptorGains
from fdi_monitor.synthesis.certificate import Certificate, SynthesisError, lmi_max_eig
from fdi_monitor.ts_model import TSDescriptorModel

__all__ = ["design_descriptor_observer", "descriptor_lmi_matrices", "certify_descriptor_gains"]

_OK = ("optimal", "optimal_inaccurate")


def _perf_matrix(aug: AugmentedDescriptor, performance: str) -> np.ndarray:
    if performance == "state":
        return np.eye(aug.n_bar)
    if performance == "fault":
        Cz = np.zeros((aug.k, aug.n_bar))
        Cz[:, aug.fault_slice] = np.eye(aug.k)
        return Cz
    raise ValueError(f"`performance` = {performance!r}: must be 'state' (z = e) or 'fault'")


def descriptor_lmi_matrices(aug: AugmentedDescriptor, S: np.ndarray, L_p: list, P: np.ndarray,
                            gamma: float, radius: float, disk_center: float = 0.0,
                            performance: str = "state") -> tuple[list, list]:
    """Vertex LMI (21) and disk LMI matrices rebuilt from gains with numpy (no solver).

    Returns ``(hinf, disk)``: lists of symmetric matrices, one per rule (``≺ 0`` / ``⪯ 0``
    means the design holds)."""
    Sinv = np.linalg.inv(S)
    Cz = _perf_matrix(aug, performance)
    SM = Sinv @ aug.M
    hinf, disk = [], []
    for Ai, Li in zip(aug.A, L_p):
        PA = P @ (Sinv @ (Ai - Li @ aug.C))            # = P S⁻¹Ā_i − Y_i C̄ with Y_i = P S⁻¹ L_p^i
        top = PA + PA.T + Cz.T @ Cz
        PM = P @ SM
        H = np.block([[top, PM], [PM.T, -gamma ** 2 * np.eye(SM.shape[1])]])
        X = PA - disk_center * P
        Dk = np.block([[-radius * P, X], [X.T, -radius * P]])
        hinf.append(0.5 * (H + H.T))
        disk.append(0.5 * (Dk + Dk.T))
    return hinf, disk


def certify_descriptor_gains(aug: AugmentedDescriptor, gains: DescriptorGains, radius: float,
                             disk_center: float = 0.0, performance: str = "state",
                             solver: str = "numpy", status: str = "check",
                             tolerance: float = 1e-9) -> Certificate:
    """Independent check of gains against (21) + disk: eigenvalues with numpy."""
    if gains.P is None or gains.gamma is None:
        raise ValueError("certify: gains need `P` and `gamma`")
    hinf, disk = descriptor_lmi_matrices(aug, gains.S, gains.L_p, gains.P, gains.gamma, radius,
                                         disk_center, performance)
    v = [lmi_max_eig(H) for H in hinf]
    # the disk LMI is non-strict; scale its tolerance with ‖P‖ (its entries are r·P)
    dscale = max(1.0, radius * float(np.linalg.norm(gains.P, 2)))
    dv = [lmi_max_eig(Dk) for Dk in disk]
    Sinv = np.linalg.inv(gains.S)
    poles = [np.linalg.eigvals(Sinv @ (Ai - Li @ aug.C)) for Ai, Li in zip(aug.A, gains.L_p)]
    pmin = float(np.linalg.eigvalsh(0.5 * (gains.P + gains.P.T))[0])
    ok = (status in _OK or status == "check") and max(v) < -tolerance and \
        max(dv) <= 1e-7 * dscale and pmin > 0
    return Certificate(
        method=f"descriptor_hinf_disk_{gains.structure}", solver=solver, status=status,
        feasible=bool(ok), vertex_max_eig=v, gamma=float(gains.gamma), tolerance=tolerance,
        extra={"disk_max_eig": dv, "disk_tolerance": 1e-7 * dscale, "P_min_eig": pmin,
               "max_abs_pole": float(max(np.max(np.abs(pl)) for pl in poles)),
               "max_real_pole": float(max(np.max(pl.real) for pl in poles)),
               "max_gain_norm": float(max(np.linalg.norm(L, 2) for L in gains.L_p)),
               "radius": float(radius), "disk_center": float(disk_center),
               "performance": performance})


def design_descriptor_observer(model: TSDescriptorModel, structure: str = "pmid", q: int = 1,
                               rho_d: float = 1.0, radius: float = 20.0, disk_center: float = 0.0,
                               objective: str = "gamma", gamma: float | None = None,
                               performance: str = "state", p_min: float = 1e-3,
                               margin: float = 1e-7, solver: str = "CLARABEL",
                               check_ranks: bool = True) -> tuple[DescriptorGains, Certificate]:
    """Design a PMID (``structure="pmid"``, ``q ≥ 1``) or corrected PD (``"pd"``) observer.

    Parameters
    ----------
    model : TSDescriptorModel
    structure : {"pmid", "pd"}
        ``"pd_literal"`` raises the explanation of :func:`~fdi_monitor.augmented.literal_pd_check`.
    q : int
        Integral actions (PMID only).
    rho_d : float
        Derivative-gain scale (docs/method.md §5.4); ≥ 0, > 0 for singular E.
    radius, disk_center : float
        Disk pole region ``|λ − c| ≤ r`` in rad/s (default r = 20, c = 0, docs/method.md §5.6).
    objective : {"gamma", "trace"}
        Minimise γ², or fix ``gamma`` and minimise trace P.
    gamma : float or None
        Required with ``objective="trace"``.
    performance : {"state", "fault"}
        ``z = e`` (paper) or the fault-estimate error only.
    p_min : float
        ``P ⪰ p_min I`` (normalisation of the homogeneous LMI).
    margin : float
        Strictness: the solver must put (21) below ``−margin·I``.
    solver : str
        cvxpy solver name (``"CLARABEL"``, ``"SCS"``).
    check_ranks : bool
        Check conditions (19)-(20) (PMID) and the augmented pencil first.

    Returns
    -------
    gains : DescriptorGains
    certificate : Certificate
        ``gamma`` reached, per-vertex LMI eigenvalues recomputed with numpy, poles, timing.

    Raises
    ------
    SynthesisError
        Infeasible, solver failure, or certificate check failed.
    DescriptorRankError
        A rank condition fails (message names it).
    """
    import cvxpy as cp

    if structure not in ("pmid", "pd", "pd_literal"):
        raise ValueError(f"`structure` = {structure!r}: must be 'pmid' or 'pd'")
    if not (math.isfinite(float(radius)) and radius > 0):
        raise ValueError(f"`radius` = {radius}: must be a positive number (rad/s)")
    if objective not in ("gamma", "trace"):
        raise ValueError(f"`objective` = {objective!r}: must be 'gamma' or 'trace'")
    if objective == "trace" and (gamma is None or not gamma > 0):
        raise ValueError(f"`gamma` = {gamma!r}: objective 'trace' needs a fixed γ > 0")
    if not p_min > 0:
        raise ValueError(f"`p_min` = {p_min}: must be > 0")
    t0 = time.perf_counter()
    aug = build_augmented(model, structure, q)
    ranks = {}
    if check_ranks:
        if structure == "pmid":
            ranks = check_rank_conditions(model)
        check_augmented(aug)
    L_d, S, dinfo = derivative_gain(aug.E, aug.C, rho_d, n_plant=model.n)
    nb, p = aug.n_bar, aug.C.shape[0]
    Sinv = np.linalg.inv(S)
    SA = [Sinv @ Ai for Ai in aug.A]
    SM = Sinv @ aug.M
    nd = SM.shape[1]
    Cz = _perf_matrix(aug, performance)

    P = cp.Variable((nb, nb), symmetric=True)
    Ys = [cp.Variable((nb, p)) for _ in aug.A]
    g = cp.Variable(nonneg=True) if objective == "gamma" else float(gamma) ** 2
    cons = [P >> p_min * np.eye(nb)]
    for SAi, Y in zip(SA, Ys):
        PA = P @ SAi - Y @ aug.C
        top = PA + PA.T + Cz.T @ Cz
        PM = P @ SM
        H = cp.bmat([[top, PM], [PM.T, -g * np.eye(nd)]])
        cons.append(0.5 * (H + H.T) << -margin * np.eye(nb + nd))
        X = PA - disk_center * P
        Dk = cp.bmat([[-radius * P, X], [X.T, -radius * P]])
        cons.append(0.5 * (Dk + Dk.T) << 0)
    obj = cp.Minimize(g if objective == "gamma" else cp.trace(P))
    prob = cp.Problem(obj, cons)
    t1 = time.perf_counter()
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise SynthesisError(f"descriptor LMI ({structure}, q={q}): solver {solver} failed: {exc}") from None
    t2 = time.perf_counter()
    status = str(prob.status)
    if status not in _OK or P.value is None:
        raise SynthesisError(f"descriptor LMI ({structure}, q={q}, r={radius}): solver status "
                             f"{status!r} — infeasible for this disk/γ; try a larger `radius` or "
                             "objective 'gamma'")
    Pv = 0.5 * (P.value + P.value.T)
    Pinv = np.linalg.inv(Pv)
    L_p = [S @ Pinv @ Y.value for Y in Ys]
    gam = math.sqrt(float(g.value)) if objective == "gamma" else float(gamma)
    gains = DescriptorGains(structure=structure, q=int(q) if structure == "pmid" else 1,
                            rho_d=float(rho_d), S=S, L_d=L_d, L_p=L_p, P=Pv, gamma=gam)
    cert = certify_descriptor_gains(aug, gains, radius, disk_center, performance, solver=solver,
                                    status=status)
    cert.objective = float(prob.value)
    cert.extra.update({"structure": structure, "q": gains.q, "rho_d": float(rho_d),
                       "derivative_gain": dinfo, "rank_conditions": ranks, "n_rules": len(aug.A),
                       "n_bar": nb, "objective_kind": objective, "p_min": p_min, "margin": margin,
                       "time_build_s": t1 - t0, "time_solve_s": t2 - t1,
                       "time_total_s": time.perf_counter() - t0})
    gains.design = {"method": cert.method, "solver": solver, "status": status, "radius": float(radius),
                    "disk_center": float(disk_center), "objective": objective,
                    "performance": performance, "gamma": gam, "margin": cert.margin,
                    "max_abs_pole": cert.extra["max_abs_pole"],
                    "max_real_pole": cert.extra["max_real_pole"],
                    "max_gain_norm": cert.extra["max_gain_norm"], "feasible": cert.feasible}
    if not cert.feasible:
        raise SynthesisError(f"descriptor LMI ({structure}, q={q}): solver said {status!r} but the "
                             f"independent check failed: max vertex eig {max(cert.vertex_max_eig):.3g}, "
                             f"max disk eig {max(cert.extra['disk_max_eig']):.3g}")
    return gains, cert
