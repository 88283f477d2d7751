"""LMI gain synthesis for the PI multiobserver ([DFIM] eqs. 17–19, docs/method.md §4.2, §4).

Augmented error dynamics (docs/method.md §4.1): ``e_a(k+1) = (A_a − K_a C_a(k)) e_a(k) + [0; I] Δf(k)``
with ``A_a = [A E; 0 I]``, ``C_a(k) = Σ_i V_i C_{a,i}``, vertex matrices
``C_{a,i} = [0 … C_i … 0, M]`` and ``K_a = [K_P; K_I]``.

Designs (all return ``(PIGains, Certificate)``):

:func:`design_decay`
    LMI (17) in the exact discrete Schur form with a common ``P``::

        [(2α−1)P             A_aᵀP − C_{a,i}ᵀGᵀ]
        [P A_a − G C_{a,i}   −P                ]  ≺ 0  (every vertex i),   P ⪰ I,   K_a = P⁻¹G

    i.e. ``V(k+1) < (1−2α) V(k)`` at every vertex.  ``alpha="max"`` bisects for the largest
    feasible α; ``alpha_fraction`` takes a fraction of it.
:func:`design_h2` (default design)
    Common-``P`` H2 bound from ``w = [Δf; w_v v]`` (fault increments and sensor noise scaled
    by ``w_v = σ_v/σ_Δf``) to ``z = ε`` (fault-estimation error), minimising ``trace Z``.
    Optional extension (``w_x > 0``): a state disturbance ``d`` (model error, unmeasured load)
    entering the local-model states, ``w = [Δf; w_x d; w_v v]`` — a Kalman-like design whose
    gains correct the local-model states by the measurements (``K_P ≠ 0``).
:func:`check_gains`
    Largest α for which given gains (e.g. the published ones, eq. 36) admit a common ``P``.

Necessary bound (docs/method.md §4.2, new finding): at vertex ``i`` the states of the other local models
are unobservable, so their eigenvalues stay in the closed loop and LMI (17) is feasible only
if ``α < (1 − max_j ρ(A_j)²)/2`` (:func:`necessary_alpha_bound`).  Requests above it raise
:class:`SynthesisError` with the bound in the message; the paper's "0 < α < 0.5" is
infeasible for its own models (bound 9.995·10⁻⁴).

When every ``A_i``, ``C_i``, ``E_i`` and ``M`` is square diagonal, the problem splits into one
small problem per output channel (state ``(x_{1,c} … x_{N,c}, f_c)``, docs/method.md §4.2); each is solved
separately and the certificate is recomputed with numpy on the *full* augmented system from
the assembled gains and block-assembled ``P``.

Solvers: cvxpy with Clarabel, falling back to SCS.  Nothing from the solver is trusted: every
certificate eigenvalue is recomputed from the returned gains.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import scipy.linalg

from fdi_monitor.gains import PIGains, is_decoupled
from fdi_monitor.multimodel import DecoupledMultiModel
from fdi_monitor.synthesis.certificate import Certificate, SynthesisError, lmi_max_eig

__all__ = ["necessary_alpha_bound", "augmented_system", "channel_systems", "design_decay",
           "design_h2", "check_gains", "disturbance_input", "max_decay_rate", "decay_certificate_eigs",
           "certified_decay_rate", "closed_loop_vertices", "h2_norms", "AugmentedSystem",
           "PAPER_ALPHA_NOTE", "design_h2_sensor_faults"]

PAPER_ALPHA_NOTE = ("the paper's '0 < α < 0.5' is infeasible for its own (published) local models, "
                    "whose bound is (1 − 0.999²)/2 = 9.995e-4 (docs/method.md §4.2, §4)")
MARGIN = 1e-7          # strict-inequality margin (times I) in the LMIs
SOLVERS = ("CLARABEL", "SCS")


@dataclass
class AugmentedSystem:
    """``A_a`` (na × na), vertex output matrices ``Cs[i]`` (p × na), disturbance input
    ``Bd = [0; I]`` (na × l) and fault-error output ``Cz = [0 I]`` (l × na)."""

    Aa: np.ndarray
    Cs: list[np.ndarray]
    Bd: np.ndarray
    Cz: np.ndarray
    n_state: int          # n (model states); the last l coordinates are the fault

    @property
    def na(self) -> int:
        return self.Aa.shape[0]


# ----------------------------------------------------------------------------------------
# Problem construction
# ----------------------------------------------------------------------------------------
def necessary_alpha_bound(model: DecoupledMultiModel) -> tuple[float, float, int]:
    """``((1 − max_j ρ(A_j)²)/2, max_j ρ(A_j), argmax j)`` (docs/method.md §4.2).  With one local model
    every state is observable at the single vertex and the bound is 0.5."""
    rhos = [lm.spectral_radius() for lm in model.models]
    j = int(np.argmax(rhos))
    if model.n_models == 1:
        return 0.5, rhos[0], 0
    return (1.0 - rhos[j] ** 2) / 2.0, float(rhos[j]), j


def augmented_system(model: DecoupledMultiModel) -> AugmentedSystem:
    """The full augmented system of docs/method.md §4.1."""
    st = model.stacked()
    n, l = st["A"].shape[0], model.n_faults
    Aa = np.block([[st["A"], st["E"]], [np.zeros((l, n)), np.eye(l)]])
    Cs = [np.hstack([st["Cv"][i], model.M]) for i in range(model.n_models)]
    Bd = np.vstack([np.zeros((n, l)), np.eye(l)])
    Cz = np.hstack([np.zeros((l, n)), np.eye(l)])
    return AugmentedSystem(Aa, Cs, Bd, Cz, n)


def channel_systems(model: DecoupledMultiModel) -> list[AugmentedSystem]:
    """Per-channel problems when the model decouples (docs/method.md §4.2): channel c has state
    ``(x_{1,c} … x_{N,c}, f_c)``, ``A_c = [diag(a_{i,c})  e_c; 0 1]``, ``C_{c,i} = [c_{i,c} e_iᵀ, m_c]``."""
    if not is_decoupled(model):
        raise ValueError("channel_systems: the model is not channel-diagonal (docs/method.md §4.2)")
    N, p = model.n_models, model.n_outputs
    out = []
    for c in range(p):
        Aa = np.zeros((N + 1, N + 1))
        for i, lm in enumerate(model.models):
            Aa[i, i] = lm.A[c, c]
            Aa[i, N] = lm.E[c, c]
        Aa[N, N] = 1.0
        Cs = []
        for i, lm in enumerate(model.models):
            Ci = np.zeros((1, N + 1))
            Ci[0, i] = lm.C[c, c]
            Ci[0, N] = model.M[c, c]
            Cs.append(Ci)
        Bd = np.zeros((N + 1, 1))
        Bd[N, 0] = 1.0
        Cz = Bd.T.copy()
        out.append(AugmentedSystem(Aa, Cs, Bd, Cz, N))
    return out


def _channel_index(model: DecoupledMultiModel, c: int) -> np.ndarray:
    """Indices in the full augmented state of channel c's coordinates."""
    N, p = model.n_models, model.n_outputs
    return np.array([i * p + c for i in range(N)] + [N * p + c])


def _assemble(model: DecoupledMultiModel, Ks: list[np.ndarray], Ps: list[np.ndarray]):
    """Full gains and block-assembled P from per-channel (K_c, P_c)."""
    N, p = model.n_models, model.n_outputs
    na = N * p + p
    P = np.zeros((na, na))
    KP = [np.zeros((p, p)) for _ in range(N)]
    KI = np.zeros((p, p))
    for c in range(p):
        idx = _channel_index(model, c)
        P[np.ix_(idx, idx)] = Ps[c]
        for i in range(N):
            KP[i][c, c] = Ks[c][i, 0]
        KI[c, c] = Ks[c][N, 0]
    return KP, KI, P


def _split_gains(model: DecoupledMultiModel, Ka: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    offs = np.concatenate([[0], np.cumsum(model.state_dims)]).astype(int)
    n = int(offs[-1])
    return [Ka[offs[i]:offs[i + 1]] for i in range(model.n_models)], Ka[n:]


def _gains_matrix(gains: PIGains) -> np.ndarray:
    return np.vstack(list(gains.K_P) + [gains.K_I])


# ----------------------------------------------------------------------------------------
# numpy recomputation (certificates)
# ----------------------------------------------------------------------------------------
def closed_loop_vertices(sys: AugmentedSystem, Ka: np.ndarray) -> list[np.ndarray]:
    """``A_a − K_a C_{a,i}`` for every vertex."""
    return [sys.Aa - Ka @ Ci for Ci in sys.Cs]


def decay_certificate_eigs(sys: AugmentedSystem, Ka: np.ndarray, P: np.ndarray, alpha: float) -> list[float]:
    """Largest eigenvalue of each vertex LMI (17) rebuilt from ``K_a`` and ``P`` (G = P K_a)."""
    out = []
    for Acl in closed_loop_vertices(sys, Ka):
        PA = P @ Acl
        L = np.block([[(2 * alpha - 1) * P, PA.T], [PA, -P]])
        out.append(lmi_max_eig(L))
    return out


def certified_decay_rate(sys: AugmentedSystem, Ka: np.ndarray, P: np.ndarray) -> float:
    """Largest α with ``A_clᵀ P A_cl ⪯ (1−2α) P`` at every vertex, for this ``P``."""
    worst = 0.0
    for Acl in closed_loop_vertices(sys, Ka):
        lam = scipy.linalg.eigh(Acl.T @ P @ Acl, P, eigvals_only=True)
        worst = max(worst, float(lam[-1]))
    return (1.0 - worst) / 2.0


def disturbance_input(sys: AugmentedSystem, Ka: np.ndarray, w_v: float,
                      w_x: np.ndarray | None = None) -> np.ndarray:
    """``B_w`` of the H2 design: ``[[0; I], −w_v K_a]`` (docs/method.md §4.2), or with a state-disturbance
    weight ``w_x`` (one per model state, zeros allowed) ``[[0; I], [diag(w_x); 0], −w_v K_a]``."""
    cols = [sys.Bd]
    if w_x is not None:
        cols.append(np.vstack([np.diag(np.asarray(w_x, dtype=float)), np.zeros((sys.na - sys.n_state, sys.n_state))]))
    cols.append(-w_v * Ka)
    return np.hstack(cols)


def h2_norms(sys: AugmentedSystem, Ka: np.ndarray, w_v: float, w_x: np.ndarray | None = None) -> list[float]:
    """H2 norm from ``[Δf; w_x d; w_v v]`` (``w_x=None``: ``[Δf; w_v v]``) to ``ε`` of each
    frozen vertex (inf if unstable)."""
    out = []
    for Acl in closed_loop_vertices(sys, Ka):
        if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1.0:
            out.append(float("inf"))
            continue
        Bw = disturbance_input(sys, Ka, w_v, w_x)
        W = scipy.linalg.solve_discrete_lyapunov(Acl, Bw @ Bw.T)
        out.append(float(math.sqrt(max(np.trace(sys.Cz @ W @ sys.Cz.T), 0.0))))
    return out


def _spectral_radii(sys: AugmentedSystem, Ka: np.ndarray) -> list[float]:
    return [float(np.max(np.abs(np.linalg.eigvals(A)))) for A in closed_loop_vertices(sys, Ka)]


# ----------------------------------------------------------------------------------------
# cvxpy problems
# ----------------------------------------------------------------------------------------
def _sym(M):
    return 0.5 * (M + M.T)


class _DecayProblem:
    """LMI (17) for one augmented system with α as a cvxpy Parameter (reused in bisection).

    ``fixed_K`` given: only ``P`` is a variable (gain check)."""

    def __init__(self, sys: AugmentedSystem, fixed_K: np.ndarray | None = None, margin: float = MARGIN):
        import cvxpy as cp

        na, p = sys.na, sys.Cs[0].shape[0]
        self.sys = sys
        self.alpha = cp.Parameter(nonneg=True, value=0.0)
        self.P = cp.Variable((na, na), symmetric=True)
        self.fixed_K = fixed_K
        self.G = None if fixed_K is not None else cp.Variable((na, p))
        cons = [self.P >> np.eye(na)]
        for Ci in sys.Cs:
            if fixed_K is None:
                PA = self.P @ sys.Aa - self.G @ Ci
            else:
                PA = self.P @ (sys.Aa - fixed_K @ Ci)
            L = cp.bmat([[(2 * self.alpha - 1) * self.P, PA.T], [PA, -self.P]])
            cons.append(_sym(L) << -margin * np.eye(2 * na))
        self.problem = cp.Problem(cp.Minimize(0), cons)

    def solve(self, alpha: float, solvers: Sequence[str] = SOLVERS):
        """Returns (feasible-by-recomputation, Ka, P, solver, status, max_eigs)."""
        self.alpha.value = float(alpha)
        solver, status = _solve(self.problem, solvers)
        P = self.P.value
        if P is None:
            return False, None, None, solver, status, []
        P = 0.5 * (P + P.T)
        if self.fixed_K is None:
            if self.G.value is None:
                return False, None, None, solver, status, []
            Ka = np.linalg.solve(P, self.G.value)
        else:
            Ka = self.fixed_K
        eigs = decay_certificate_eigs(self.sys, Ka, P, alpha)
        ok = status in ("optimal", "optimal_inaccurate") and max(eigs) < 0.0
        return ok, Ka, P, solver, status, eigs


class _FixedGainDecay:
    """With ``K_a`` fixed, LMI (17) is equivalent (Schur) to ``A_clᵀ P A_cl − (1−2α) P ≺ 0``,
    linear in ``P`` and half the size: used to certify given gains and to re-certify a
    synthesis whose solver returned an inaccurate ``P``."""

    def __init__(self, sys: AugmentedSystem, K: np.ndarray, margin: float = MARGIN):
        import cvxpy as cp

        na = sys.na
        self.sys, self.K = sys, K
        self.alpha = cp.Parameter(nonneg=True, value=0.0)
        self.P = cp.Variable((na, na), symmetric=True)
        cons = [self.P >> np.eye(na)]
        for Acl in closed_loop_vertices(sys, K):
            cons.append(_sym(Acl.T @ self.P @ Acl - (1 - 2 * self.alpha) * self.P) << -margin * np.eye(na))
        self.problem = cp.Problem(cp.Minimize(0), cons)

    def solve(self, alpha: float, solvers: Sequence[str] = SOLVERS):
        self.alpha.value = float(alpha)
        solver, status = _solve(self.problem, solvers)
        if self.P.value is None:
            return False, self.K, None, solver, status, []
        P = 0.5 * (self.P.value + self.P.value.T)
        eigs = decay_certificate_eigs(self.sys, self.K, P, alpha)
        return status in ("optimal", "optimal_inaccurate") and max(eigs) < 0.0, self.K, P, solver, status, eigs


def _fixed_gain_h2(sys: AugmentedSystem, K: np.ndarray, w_v: float, alpha: float, margin: float,
                   solvers: Sequence[str], w_x: np.ndarray | None = None):
    """H2 analysis of fixed gains: minimise ``trace(B_wᵀ P B_w)`` subject to
    ``A_clᵀ P A_cl − (1−2α) P + C_zᵀ C_z ≺ 0`` at every vertex (the Schur-reduced form of the
    synthesis LMIs).  Returns (P, Z, solver, status) with ``Z = B_wᵀ P B_w + margin I``."""
    import cvxpy as cp

    na = sys.na
    Bw = disturbance_input(sys, K, w_v, w_x)
    P = cp.Variable((na, na), symmetric=True)
    cons = [_sym(Acl.T @ P @ Acl - (1 - 2 * alpha) * P + sys.Cz.T @ sys.Cz) << -margin * np.eye(na)
            for Acl in closed_loop_vertices(sys, K)]
    prob = cp.Problem(cp.Minimize(cp.trace(Bw.T @ P @ Bw)), cons)
    solver, status = _solve(prob, solvers)
    if P.value is None:
        return None, None, solver, status
    Pv = 0.5 * (P.value + P.value.T)
    Z = Bw.T @ Pv @ Bw
    Z = 0.5 * (Z + Z.T) + 10 * margin * np.eye(Z.shape[0])
    return Pv, Z, solver, status


def _solve(problem, solvers: Sequence[str]) -> tuple[str, str]:
    """Solve with the first solver that returns an (inaccurate-)optimal status."""
    import cvxpy as cp

    last = ("none", "not solved")
    for name in solvers:
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": we recompute the certificate ourselves
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=name, **({"max_iters": 20000, "eps": 1e-9} if name == "SCS" else {}))
        except (cp.error.SolverError, ArithmeticError, ValueError) as exc:
            last = (name, f"solver error: {exc}".splitlines()[0][:200])
            continue
        last = (name, str(problem.status))
        # a clean verdict (solved, or proven infeasible) ends the search; the fallback
        # solver is for solver failures and inaccurate infeasibility claims only
        if problem.status in ("optimal", "optimal_inaccurate", "infeasible", "unbounded"):
            break
    return last


def _bound_message(model: DecoupledMultiModel, what: str, channel_bounds: Sequence[float] | None = None) -> str:
    bound, rho, j = necessary_alpha_bound(model)
    msg = (f"{what}: a necessary condition is α < (1 − max_j ρ(A_j)²)/2 = {bound:.6g} for this model "
           f"(max_j ρ(A_j) = {rho:.6g}, local model index {j}, 0-based); at vertex i the states of the other local models "
           f"are unobservable, so their eigenvalues stay in the closed loop (docs/method.md §4.2)")
    if channel_bounds is not None:
        msg += "; per-channel bounds " + ", ".join(f"{b:.6g}" for b in channel_bounds)
    return msg + ". Note: " + PAPER_ALPHA_NOTE


def _channel_bound(sys: AugmentedSystem) -> float:
    n = sys.n_state
    if len(sys.Cs) == 1:
        return 0.5
    rho = float(np.max(np.abs(np.diag(sys.Aa)[:n])))
    return (1.0 - rho ** 2) / 2.0


def _bisect(prob: _DecayProblem, hi: float, rtol: float, solvers) -> tuple[float, Any]:
    """Largest feasible α in [0, hi) by bisection; returns (α, solve result at α)."""
    res = prob.solve(0.0, solvers)
    if not res[0]:
        return -1.0, res
    lo, best = 0.0, res
    # The necessary bound is often tight (docs/method.md §4): try just below it first.
    top = hi * (1.0 - rtol)
    r = prob.solve(top, solvers)
    if r[0]:
        return top, r
    hi = top
    while hi - lo > rtol * max(hi, 1e-12):
        mid = 0.5 * (lo + hi)
        r = prob.solve(mid, solvers)
        if r[0]:
            lo, best = mid, r
        else:
            hi = mid
    return lo, best


# ----------------------------------------------------------------------------------------
# Designs
# ----------------------------------------------------------------------------------------
def _want_channels(model: DecoupledMultiModel, per_channel: str | bool) -> bool:
    dec = is_decoupled(model)
    if per_channel == "auto":
        return dec
    if per_channel and not dec:
        raise SynthesisError("`per_channel` = True: the model does not decouple per channel "
                             "(A_i, C_i, E_i, M must be square diagonal)")
    return bool(per_channel)


def _systems(model, use_channels):
    return channel_systems(model) if use_channels else [augmented_system(model)]


def _finish_decay(model, use_channels, systems, results, alphas, method, t0, extra) -> tuple[PIGains, Certificate]:
    """Assemble gains, recompute the full-system certificate and build the outputs."""
    if use_channels:
        KP, KI, P = _assemble(model, [r[1] for r in results], [r[2] for r in results])
        Ka = np.vstack(KP + [KI])
    else:
        Ka, P = results[0][1], results[0][2]
        KP, KI = _split_gains(model, Ka)
    full = augmented_system(model)
    alpha_common = float(min(alphas))
    eigs = decay_certificate_eigs(full, Ka, P, alpha_common)
    status = ",".join(r[4] for r in results)
    solver = ",".join(sorted({r[3] for r in results}))
    feasible = all(r[0] for r in results) and max(eigs) < 0.0
    bound = necessary_alpha_bound(model)[0]
    extra = dict(extra)
    extra.update({
        "per_channel": use_channels, "necessary_alpha_bound": bound,
        "certified_alpha": certified_decay_rate(full, Ka, P),
        "vertex_spectral_radius": _spectral_radii(full, Ka),
        "runtime_s": time.perf_counter() - t0,
        "P": P.tolist(),      # Lyapunov matrix of the full augmented system, for independent checks
    })
    if use_channels:
        extra["channels"] = [{"name": model.output_names[c], "alpha": float(alphas[c]),
                              "necessary_alpha_bound": _channel_bound(systems[c]),
                              "status": results[c][4], "solver": results[c][3],
                              "vertex_max_eig": [float(e) for e in results[c][5]],
                              "K": results[c][1][:, 0].tolist()} for c in range(len(systems))]
    cert = Certificate(method=method, solver=solver, status=status, feasible=bool(feasible),
                       vertex_max_eig=[float(e) for e in eigs], alpha=alpha_common, tolerance=0.0,
                       extra=extra)
    gains = PIGains(K_P=[np.asarray(k) for k in KP], K_I=np.asarray(KI), method=method,
                    certificate=cert.to_dict())
    return gains, cert


def max_decay_rate(model: DecoupledMultiModel, per_channel: str | bool = "auto", rtol: float = 1e-4,
                   solvers: Sequence[str] = SOLVERS) -> list[float]:
    """Largest feasible α of LMI (17) by bisection (one value per channel, or one value)."""
    use = _want_channels(model, per_channel)
    out = []
    for sys in _systems(model, use):
        hi = _channel_bound(sys) if use else necessary_alpha_bound(model)[0]
        a, _ = _bisect(_DecayProblem(sys), hi, rtol, solvers)
        out.append(a)
    return out


def design_decay(model: DecoupledMultiModel, alpha: float | Sequence[float] | str = "max",
                 alpha_fraction: float | None = None, per_channel: str | bool = "auto",
                 rtol: float = 1e-4, solvers: Sequence[str] = SOLVERS) -> tuple[PIGains, Certificate]:
    """Feasibility design of LMI (17) with decay rate α (docs/method.md §4.2).

    Parameters
    ----------
    alpha : float, sequence of float (one per channel) or "max"
        Requested decay rate; ``"max"`` bisects for the largest feasible α (per channel).
    alpha_fraction : float in (0, 1], optional
        Use this fraction of the bisected maximum (e.g. 0.5 as in docs/method.md §4.9).
    per_channel : "auto", True or False
        Solve one small problem per output channel when the structure decouples.
    rtol : float
        Relative width at which the bisection stops.

    Raises
    ------
    SynthesisError
        α outside ``[0, bound)`` or the LMI infeasible; the message gives the necessary
        bound for the model and notes the paper's infeasible "0 < α < 0.5".
    """
    t0 = time.perf_counter()
    use = _want_channels(model, per_channel)
    systems = _systems(model, use)
    bounds = [_channel_bound(s) if use else necessary_alpha_bound(model)[0] for s in systems]
    cb = bounds if use else None
    if isinstance(alpha, str):
        if alpha != "max":
            raise SynthesisError(f"`alpha` = {alpha!r}: expected a number, a list (one per channel) or 'max'")
        alphas = None
    else:
        alphas = list(np.broadcast_to(np.asarray(alpha, dtype=float), (len(systems),)))
        for a in alphas:
            if not (a >= 0 and math.isfinite(a)):
                raise SynthesisError(f"`alpha` = {a}: must be a decay rate ≥ 0")
        for c, (a, b) in enumerate(zip(alphas, bounds)):
            if a >= b:
                where = f" (channel {model.output_names[c]})" if use else ""
                raise SynthesisError(_bound_message(model, f"LMI (17) infeasible for α = {a:g}{where}", cb))
    if alpha_fraction is not None and not (0 < alpha_fraction <= 1):
        raise SynthesisError(f"`alpha_fraction` = {alpha_fraction}: expected a number in (0, 1]")
    results, used = [], []
    for c, sys in enumerate(systems):
        prob = _DecayProblem(sys)
        if alphas is None or alpha_fraction is not None:
            a_max, best = _bisect(prob, bounds[c], rtol, solvers)
            if a_max < 0:
                raise SynthesisError(_bound_message(model, "LMI (17) infeasible even for α = 0", cb))
            a = a_max if alpha_fraction is None else alpha_fraction * a_max
            if alphas is not None:
                a = min(a, alphas[c])
            res = best if a == a_max else prob.solve(a, solvers)
        else:
            a = alphas[c]
            res = prob.solve(a, solvers)
        if not res[0] and res[1] is not None and res[4] in ("optimal", "optimal_inaccurate"):
            # inaccurate P: re-certify the returned gains with the fixed-gain LMI (linear in P)
            res2 = _FixedGainDecay(sys, res[1]).solve(a, solvers)
            if res2[0]:
                res = res2
        if not res[0]:
            where = f" (channel {model.output_names[c]})" if use else ""
            raise SynthesisError(_bound_message(
                model, f"LMI (17) infeasible for α = {a:g}{where} (solver {res[3]}: {res[4]}, "
                       f"recomputed max eig {max(res[5]) if res[5] else float('nan'):.3g})", cb))
        results.append(res)
        used.append(a)
    return _finish_decay(model, use, systems, results, used, "pi_decay", t0,
                         {"alpha_requested": alpha if not isinstance(alpha, (list, tuple, np.ndarray))
                          else list(alpha), "alpha_fraction": alpha_fraction})


def _state_weight(model: DecoupledMultiModel, w_x) -> np.ndarray | None:
    """``w_x`` (number, or one number per stacked model state) → vector of length n, or None
    when every weight is zero (the plain docs/method.md §4.2 design)."""
    n = int(sum(model.state_dims))
    arr = np.asarray(w_x, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise SynthesisError(f"`w_x`: expected a number or {n} numbers (one per stacked model state, "
                             f"local models {list(model.state_dims)}), got shape {arr.shape}")
    if not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
        raise SynthesisError(f"`w_x` = {w_x!r}: expected finite state-disturbance weights ≥ 0 (σ_d/σ_Δf)")
    return arr if np.any(arr > 0) else None


def design_h2(model: DecoupledMultiModel, w_v: float = 10.0, alpha: float = 0.0,
              per_channel: str | bool = "auto", margin: float = MARGIN,
              solvers: Sequence[str] = SOLVERS, w_x: float | Sequence[float] = 0.0,
              formulation: str = "auto") -> tuple[PIGains, Certificate]:
    """H2 design of docs/method.md §4.2 (the default way to choose gains).

    Minimises a common-``P`` bound ``trace Z`` on the H2 norm from ``w = [Δf; w_v v]`` to the
    fault-estimation error ``z = ε`` over all vertices::

        [(1−2α)P − C_zᵀC_z   (P A_a − G C_{a,i})ᵀ]
        [P A_a − G C_{a,i}    P                  ] ≻ 0,
        [Z      (P B_w)ᵀ]
        [P B_w   P      ] ≻ 0,    P B_w = [P [0; I], −w_v G],    K_a = P⁻¹ G.

    Extension (``w_x > 0``, not in the paper): a state disturbance ``d`` — model error,
    unmeasured load — enters the local-model states, ``x(k+1) = A x + B u + D + E f + d``, so
    the error dynamics of docs/method.md §4.1 become::

        e_a(k+1) = (A_a − K_a C_{a,i}) e_a(k) + [0; I] Δf(k) + [I_n; 0] w_x d(k) − K_a w_v v(k)

    and ``w = [Δf; w_x d; w_v v]``: ``P B_w = [P [0; I], P [diag(w_x); 0], −w_v G]`` in the
    same LMIs (still linear in ``P, G, Z``).  With ``w_x = 0`` this is exactly the design above.
    A state disturbance is best corrected in the states, so the optimum has ``K_P ≠ 0``
    (measurement-corrected, Kalman-like gains); for ``w_x = 0`` and exact models ``K_P = 0``
    (docs/method.md §4.2's structural fact).

    Parameters
    ----------
    w_v : float
        ``σ_v/σ_Δf``: sensor-noise std over fault-increment std; larger → slower, less noisy
        fault estimates (docs/method.md §4: ``w_v = 10`` gives ``K_I ≈ 0.099`` with ``M = 0.2 I``).
    alpha : float
        Optional decay rate imposed at the same time (``0``: stability only); must respect
        the necessary bound.
    w_x : float or sequence of float
        ``σ_d/σ_Δf``: state-disturbance std over fault-increment std, one number for every
        model state or one per stacked model state (``Σ n_i`` numbers, local model 1 first);
        ``0`` (default) = docs/method.md §4.2.

    formulation : "auto", "sensor_faults" or "full"
        ``"sensor_faults"``: the closed-form optimum of :func:`design_h2_sensor_faults` (only
        when every ``E_i = 0``, ``w_x = 0`` and ``α = 0``); ``"full"``: the LMIs above;
        ``"auto"`` (default): the closed form when it applies to a coupled model, else the LMIs.

    The certificate (``extra``: ``P``, ``Z``, ``w_x``) is recomputed with numpy from the
    returned gains: ``vertex_max_eig`` < 0 ⇔ the LMIs hold at every vertex.
    """

    t0 = time.perf_counter()
    if not (w_v > 0 and math.isfinite(w_v)):
        raise SynthesisError(f"`w_v` = {w_v}: expected a positive ratio σ_v/σ_Δf")
    if not (alpha >= 0 and math.isfinite(alpha)):
        raise SynthesisError(f"`alpha` = {alpha}: must be a decay rate ≥ 0")
    if formulation not in ("auto", "sensor_faults", "full"):
        raise SynthesisError(f"`formulation` = {formulation!r}: expected 'auto', 'sensor_faults' or 'full'")
    wx_full = _state_weight(model, w_x)
    use = _want_channels(model, per_channel)
    structured = alpha == 0 and wx_full is None and _sensor_faults_only(model)
    if formulation == "sensor_faults" and not structured:
        raise SynthesisError("`formulation` = 'sensor_faults' needs E_i = 0 for every local model, w_x = 0 "
                             "and alpha = 0")
    if formulation == "sensor_faults" or (formulation == "auto" and structured and not use):
        return design_h2_sensor_faults(model, w_v=w_v)
    import cvxpy as cp
    systems = _systems(model, use)
    bounds = [_channel_bound(s) if use else necessary_alpha_bound(model)[0] for s in systems]
    if alpha >= min(bounds):
        raise SynthesisError(_bound_message(model, f"H2 design with decay rate α = {alpha:g} infeasible",
                                            bounds if use else None))
    Ks, Ps, info = [], [], []
    for c, sys in enumerate(systems):
        na, p = sys.na, sys.Cs[0].shape[0]
        l = sys.Bd.shape[1]
        wx = None if wx_full is None else (wx_full[_channel_index(model, c)[:-1]] if use else wx_full)
        nx = 0 if wx is None else sys.n_state
        P = cp.Variable((na, na), symmetric=True)
        G = cp.Variable((na, p))
        Z = cp.Variable((l + nx + p, l + nx + p), symmetric=True)
        blocks = [P @ sys.Bd]
        if wx is not None:
            blocks.append(P @ np.vstack([np.diag(wx), np.zeros((na - sys.n_state, sys.n_state))]))
        blocks.append(-w_v * G)
        PBw = cp.hstack(blocks)
        cons = [_sym(cp.bmat([[Z, PBw.T], [PBw, P]])) >> margin * np.eye(l + nx + p + na)]
        for Ci in sys.Cs:
            PA = P @ sys.Aa - G @ Ci
            L = cp.bmat([[(1 - 2 * alpha) * P - sys.Cz.T @ sys.Cz, PA.T], [PA, P]])
            cons.append(_sym(L) >> margin * np.eye(2 * na))
        prob = cp.Problem(cp.Minimize(cp.trace(Z)), cons)
        solver, status = _solve(prob, solvers)
        where = f" (channel {model.output_names[c]})" if use else ""
        if P.value is None or G.value is None:
            raise SynthesisError(_bound_message(model, f"H2 design failed{where} (solver {solver}: {status})",
                                                bounds if use else None))
        Pv = 0.5 * (P.value + P.value.T)
        K = np.linalg.solve(Pv, G.value)
        eigs = _h2_eigs(sys, K, Pv, 0.5 * (Z.value + Z.value.T), w_v, alpha, wx)
        Ks.append(K)
        Ps.append(Pv)
        info.append({"solver": solver, "status": status, "trace_Z": float(np.trace(Z.value)),
                     "Z": 0.5 * (Z.value + Z.value.T), "vertex_max_eig": eigs})
    if use:
        KP, KI, Pfull = _assemble(model, Ks, Ps)
        Ka = np.vstack(KP + [KI])
    else:
        Ka, Pfull = Ks[0], Ps[0]
        KP, KI = _split_gains(model, Ka)
    full = augmented_system(model)
    # Certificate on the full system: the H2 LMIs rebuilt from the assembled gains and P.
    # Z of the full problem is the block assembly of the channel Z's (channels decouple);
    # its rows are [Δf (l); d (n, only with w_x); v (p)].
    if use:
        p, l, n = model.n_outputs, model.n_faults, full.n_state
        nx = 0 if wx_full is None else n
        Zfull = np.zeros((l + nx + p, l + nx + p))
        for c in range(p):
            states = list(_channel_index(model, c)[:-1]) if nx else []
            idx = [c] + [l + j for j in states] + [l + nx + c]
            Zfull[np.ix_(idx, idx)] = info[c]["Z"]
    else:
        Zfull = info[0]["Z"]
    eigs = _h2_eigs(full, Ka, Pfull, Zfull, w_v, alpha, wx_full)
    ok = all(i["status"] in ("optimal", "optimal_inaccurate") for i in info) and max(eigs) < 0.0
    source = "synthesis"
    if not ok and all(i["status"] in ("optimal", "optimal_inaccurate") for i in info):
        # the solver's P is slightly outside the strict LMIs (inaccurate solve): re-certify the
        # returned gains with the fixed-gain analysis LMI (linear in P, half the size); a
        # large P (state-disturbance weights: eig(P) up to ~1e4) needs a margin above the
        # solver's relative accuracy, so larger margins are tried after the requested one
        # (a larger margin only loosens the bound trace Z slightly; the test is unchanged)
        for m_fb in sorted({margin, max(margin, 1e-5), max(margin, 1e-3)}):
            P2, Z2, s2, st2 = _fixed_gain_h2(full, Ka, w_v, alpha, m_fb, solvers, wx_full)
            if P2 is None:
                continue
            eigs2 = _h2_eigs(full, Ka, P2, Z2, w_v, alpha, wx_full)
            if max(eigs2) < 0.0:
                Pfull, Zfull, eigs, ok = P2, Z2, eigs2, True
                source = f"fixed-gain H2 analysis ({s2}: {st2}, margin {m_fb:g})"
                break
    norms = h2_norms(full, Ka, w_v, wx_full)
    extra = {"w_v": w_v, "w_x": None if wx_full is None else wx_full.tolist(),
             "alpha_imposed": alpha, "per_channel": use,
             "necessary_alpha_bound": necessary_alpha_bound(model)[0],
             "certified_alpha": certified_decay_rate(full, Ka, Pfull),
             "h2_bound": float(math.sqrt(max(np.trace(Zfull), 0.0))),
             "vertex_h2_norm": norms, "vertex_spectral_radius": _spectral_radii(full, Ka),
             "runtime_s": time.perf_counter() - t0, "P": Pfull.tolist(), "Z": Zfull.tolist(),
             "certificate_source": source}
    if use:
        extra["channels"] = [{"name": model.output_names[c], "status": info[c]["status"],
                              "solver": info[c]["solver"], "trace_Z": info[c]["trace_Z"],
                              "vertex_max_eig": info[c]["vertex_max_eig"], "K": Ks[c][:, 0].tolist()}
                             for c in range(len(systems))]
    cert = Certificate(method="pi_h2", solver=",".join(sorted({i["solver"] for i in info})),
                       status=",".join(i["status"] for i in info), feasible=bool(ok),
                       vertex_max_eig=[float(e) for e in eigs], alpha=extra["certified_alpha"],
                       gamma=extra["h2_bound"], objective=float(np.trace(Zfull)), extra=extra)
    if not ok:
        what = (f"H2 design not certified (status {cert.status}, recomputed max eig {max(eigs):.3g}; "
                f"the solver's answer violates the strict LMIs even after re-solving P for the returned gains)")
        raise SynthesisError(_bound_message(model, what, bounds if use else None) if alpha > 0 else what)
    gains = PIGains(K_P=[np.asarray(k) for k in KP], K_I=np.asarray(KI), method="pi_h2",
                    certificate=cert.to_dict())
    return gains, cert


def _sensor_faults_only(model: DecoupledMultiModel) -> bool:
    """Every ``E_i = 0``: the faults act on the outputs only (sensor faults)."""
    return all(lm.E.size == 0 or not np.any(lm.E) for lm in model.models)


def design_h2_sensor_faults(model: DecoupledMultiModel, w_v: float = 10.0,
                            rel_slack: Sequence[float] | float = (1e-5, 1e-4, 1e-3),
                            ) -> tuple[PIGains, Certificate]:
    """The H2 design of :func:`design_h2` in closed form for sensor faults (every ``E_i = 0``,
    no state disturbance, ``α = 0``), for any output coupling.

    With ``E_i = 0`` the state error is driven by nothing but the gain ``K_P`` itself
    (``e_x(k+1) = (A − K_P C_i) e_x − K_P (M e_f + w_v v)``, zero in the H2 sense when
    ``K_P = 0``), so at every frozen vertex the optimal estimator of ``f`` is the Kalman
    predictor of the fault channel alone, ``f(k+1) = f(k) + Δf``, ``y_f = M f + w_v v``::

        Π = Π − Π Mᵀ (M Π Mᵀ + w_v² I)⁻¹ M Π + I   (DARE),   K_I = Π Mᵀ (M Π Mᵀ + w_v² I)⁻¹,  K_P = 0

    and its squared H2 norm ``trace Π`` is the same at every vertex.  Since the common-``P``
    bound ``trace Z`` of the LMIs can never be below the largest frozen-vertex H2² norm,
    ``trace Π`` is a lower bound on the LMI optimum; the certificate below attains it up to a
    relative slack ``ε`` (the first of ``rel_slack`` that certifies: a smaller slack needs a
    larger β, and below ~10⁻⁵ the certificate drowns in rounding), so these gains are the LMI
    problem's optimum (the reported ``optimality_gap`` is the relative distance of ``trace Z``
    to the bound).

    Certificate (no solver): ``P = blkdiag(β X, (1 + ε) P_f)`` with ``Aᵀ X A − X = −I`` (the
    stacked local models, all Schur), ``A_fᵀ P_f A_f − P_f = −I`` (``A_f = I − K_I M``), and
    ``β`` doubled until the H2 LMIs hold at every vertex; ``Z = B_wᵀ P B_w + 10⁻⁷ I``.
    Everything is recomputed with numpy (``vertex_max_eig``).

    Raises
    ------
    SynthesisError
        Some ``E_i ≠ 0``, a local model not Schur stable, or no DARE solution (``M`` not of full
        column rank).
    """
    t0 = time.perf_counter()
    if not _sensor_faults_only(model):
        raise SynthesisError("design_h2_sensor_faults: some E_i ≠ 0 (faults enter the states); use the LMIs")
    full = augmented_system(model)
    n, p, l = full.n_state, model.n_outputs, model.n_faults
    M = np.asarray(model.M, dtype=float)
    R = w_v ** 2 * np.eye(p)
    try:
        Pi = scipy.linalg.solve_discrete_are(np.eye(l), M.T, np.eye(l), R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SynthesisError(f"design_h2_sensor_faults: no stabilising DARE solution for M ({exc})") from None
    Pi = 0.5 * (Pi + Pi.T)
    KI = Pi @ M.T @ np.linalg.inv(M @ Pi @ M.T + R)
    Ka = np.vstack([np.zeros((n, p)), KI])
    A = full.Aa[:n, :n]
    rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if n else 0.0
    if rho >= 1.0:
        raise SynthesisError(f"design_h2_sensor_faults: a local model is not Schur stable (ρ = {rho:.6g})")
    X = scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(n)) if n else np.zeros((0, 0))
    Af = np.eye(l) - KI @ M
    Pf = scipy.linalg.solve_discrete_lyapunov(Af.T, np.eye(l))
    Bw = disturbance_input(full, Ka, w_v)
    slacks = [float(rel_slack)] if np.ndim(rel_slack) == 0 else [float(e) for e in rel_slack]
    ok = False
    for eps in slacks:
        beta = 1.0
        while beta < 1e12:
            P = scipy.linalg.block_diag(beta * X, (1.0 + eps) * 0.5 * (Pf + Pf.T))
            Z = Bw.T @ P @ Bw
            Z = 0.5 * (Z + Z.T) + 10 * MARGIN * np.eye(Z.shape[0])
            eigs = _h2_eigs(full, Ka, P, Z, w_v, 0.0)
            if max(eigs) < 0.0:
                ok = True
                break
            beta *= 2.0
        if ok:
            break
    lower = float(np.trace(Pi))
    norms = h2_norms(full, Ka, w_v)
    extra = {"w_v": w_v, "w_x": None, "alpha_imposed": 0.0, "per_channel": False,
             "formulation": "sensor faults (E_i = 0, w_x = 0, alpha = 0): K_P = 0, K_I from the fault-channel DARE",
             "necessary_alpha_bound": necessary_alpha_bound(model)[0],
             "certified_alpha": certified_decay_rate(full, Ka, P),
             "h2_bound": float(math.sqrt(max(np.trace(Z), 0.0))), "h2_lower_bound": math.sqrt(lower),
             "optimality_gap": float((np.trace(Z) - lower) / lower), "beta": beta, "slack": eps,
             "vertex_h2_norm": norms, "vertex_spectral_radius": _spectral_radii(full, Ka),
             "runtime_s": time.perf_counter() - t0, "P": P.tolist(), "Z": Z.tolist(),
             "certificate_source": "constructed P (numpy), no solver"}
    cert = Certificate(method="pi_h2", solver="scipy.linalg.solve_discrete_are", status="optimal" if ok else
                       "certificate_failed", feasible=bool(ok), vertex_max_eig=[float(e) for e in eigs],
                       alpha=extra["certified_alpha"], gamma=extra["h2_bound"], objective=float(np.trace(Z)),
                       extra=extra)
    if not ok:
        raise SynthesisError(f"design_h2_sensor_faults: no certificate found (recomputed max eig {max(eigs):.3g} "
                             f"with β = {beta:.3g}); use formulation='full'")
    KP, KI_ = _split_gains(model, Ka)
    gains = PIGains(K_P=[np.asarray(k) for k in KP], K_I=np.asarray(KI_), method="pi_h2",
                    certificate=cert.to_dict())
    return gains, cert


def _h2_eigs(sys: AugmentedSystem, Ka: np.ndarray, P: np.ndarray, Z: np.ndarray, w_v: float,
             alpha: float, w_x: np.ndarray | None = None) -> list[float]:
    """Per vertex: largest eigenvalue of −(H2 LMIs) rebuilt from K_a, P, Z (< 0 ⇔ they hold)."""
    Bw = disturbance_input(sys, Ka, w_v, w_x)
    PBw = P @ Bw
    zeig = lmi_max_eig(-np.block([[Z, PBw.T], [PBw, P]]))
    out = []
    for Acl in closed_loop_vertices(sys, Ka):
        PA = P @ Acl
        L = np.block([[(1 - 2 * alpha) * P - sys.Cz.T @ sys.Cz, PA.T], [PA, P]])
        out.append(max(lmi_max_eig(-L), zeig))
    return out


def check_gains(model: DecoupledMultiModel, gains: PIGains, alpha: float | None = None,
                per_channel: str | bool = "auto", rtol: float = 1e-3,
                solvers: Sequence[str] = SOLVERS) -> Certificate:
    """Certify given gains: find a common ``P`` for LMI (17) with ``K_a`` fixed.

    ``alpha=None`` bisects for the largest certifiable α (per channel; limited above by the
    vertex spectral radii, ``α < (1 − max_i ρ(A_cl,i)²)/2``).  Never raises for an
    infeasible check: the certificate says ``feasible=False``.
    """
    t0 = time.perf_counter()
    gains.check(model)
    use = _want_channels(model, per_channel) and is_decoupled(model, gains)
    full = augmented_system(model)
    Ka_full = _gains_matrix(gains)
    if use:
        systems = channel_systems(model)
        Kcs = []
        for c in range(model.n_outputs):
            Kcs.append(np.array([[gains.K_P[i][c, c]] for i in range(model.n_models)] + [[gains.K_I[c, c]]]))
    else:
        systems, Kcs = [full], [Ka_full]
    results, alphas, limits = [], [], []
    for sys, K in zip(systems, Kcs):
        rho = max(_spectral_radii(sys, K))
        limit = (1 - rho ** 2) / 2 if rho < 1 else 0.0
        limits.append(limit)
        prob = _FixedGainDecay(sys, K)
        if alpha is None:
            if rho >= 1:
                results.append((False, K, None, "none", "unstable vertex", []))
                alphas.append(-1.0)
                continue
            a, res = _bisect(prob, limit, rtol, solvers)
        elif alpha >= limit:
            # necessary: ρ(A_cl,i)² < 1 − 2α at every vertex; no solve needed
            a, res = alpha, (False, K, None, "none", f"α ≥ spectral-radius limit {limit:.6g}", [])
        else:
            a, res = alpha, prob.solve(alpha, solvers)
        results.append(res)
        alphas.append(a)
    ok = all(r[0] for r in results)
    extra = {"per_channel": use, "spectral_radius_alpha_limit": limits, "channel_alpha": alphas,
             "vertex_spectral_radius": _spectral_radii(full, Ka_full),
             "necessary_alpha_bound": necessary_alpha_bound(model)[0]}
    if use:
        extra["slowest_vertex_eigenvalue"] = [max(_spectral_radii(s, K)) for s, K in zip(systems, Kcs)]
    if ok:
        if use:
            _, _, P = _assemble(model, Kcs, [r[2] for r in results])
        else:
            P = results[0][2]
        a_common = float(min(alphas))
        eigs = decay_certificate_eigs(full, Ka_full, P, a_common)
        ok = max(eigs) < 0
        extra["certified_alpha"] = certified_decay_rate(full, Ka_full, P)
        extra["P"] = P.tolist()
    else:
        eigs, a_common = [], None
    extra["runtime_s"] = time.perf_counter() - t0
    return Certificate(method="pi_check", solver=",".join(sorted({r[3] for r in results})),
                       status=",".join(r[4] for r in results), feasible=bool(ok),
                       vertex_max_eig=[float(e) for e in eigs], alpha=a_common, extra=extra)
