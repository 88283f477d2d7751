"""Generic multi-model identification pipeline (docs/method.md §3, §3.5): data in, multi-model out.

1. cluster ``z(k) = [u(k), y(k)]`` (min–max normalised) by Chiu subtractive clustering (docs/method.md §3.1);
2. per cluster and per output, choose the ARX order with the instrumental determinant ratio,
   AIC fallback (docs/method.md §3.2) -- on the samples whose hard label is that cluster;
3. estimate every output equation by membership-weighted RLS (λ = 1 → batch WLS, docs/method.md §3.3);
4. reject local models that are not strictly stable (spectral radius ≥ ``rho_max`` = 0.999,
   docs/method.md §3): lower that output's order, and drop the cluster if first order is still not stable;
5. realise each local model in state space (observer canonical form per output, C_i selecting
   the output states) and combine with Gaussian-membership validities (docs/method.md §3.4).

Nothing here knows about the DFIM: any ``u`` (K, m), ``y`` (K, p) works.  The same pipeline
with one cluster and unit weights gives the *global* model used for comparison (Figure 5).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np

from fdi_monitor.multimodel import DecoupledMultiModel, GaussianValidity, LocalModel

from .arx import OutputStructure, realise, regressors
from .clustering import ClusteringData, ClusteringResult, subtractive_clustering
from .order import OrderEstimate, estimate_order
from .rls import SubsetLeastSquares, weighted_least_squares, weighted_rls

__all__ = ["IdentificationOptions", "IdentificationResult", "identify_multimodel", "identify_global",
           "tune_radius"]


@dataclass(frozen=True)
class IdentificationOptions:
    """Settings of :func:`identify_multimodel` (defaults: docs/method.md §3, §4.9).

    radius : Chiu influence radius r_a (normalised units); 0.15 gives N = 6 on the DFIM data.
    target_clusters : if set, r_a is searched (bisection on a grid) to give this many centres.
    squash, accept, reject, max_points : clustering settings of docs/method.md §3.1 (1.5, 0.5, 0.15, 5000).
    order_method : ``"rdi"`` (RDI with AIC fallback), ``"aic"``, or ``"fixed"``.
    fixed_order : order(s) for ``"fixed"``: an int or one per output.
    m_max : largest order tested (4).  kappa : RDI jump factor (10).
    rdi_form : ``"raw"`` (docs/method.md §3.2 determinant ratio) or ``"canonical"`` (scale-free variant,
        :func:`~fdi_monitor.identification.order.determinant_ratios`).
    order_policy : ``"per_cluster"`` (each cluster keeps its own orders: heterogeneous
        multi-model) or ``"common"`` (per output, the largest order found over clusters).
    coupling : ``"none"`` (decoupled outputs, diagonal structure as in the paper) or ``"aic"``
        (forward selection of other outputs' lags into each equation when AIC improves by more
        than ``coupling_margin``).
    weighting : RLS weights ``"membership"`` (μ_i, docs/method.md §3.3), ``"validity"`` (normalised V_i) or
        ``"hard"`` (1 on the cluster's own samples).
    weight_radius : the membership weights of the estimation use the radius
        ``weight_radius · r_a`` (1 = the validity radius; larger values let every local model
        see more of the transients between operating points).
    lam : RLS forgetting factor; 1 → batch weighted least squares (docs/method.md §3).  P0, w_min: RLS
        initial covariance scale (10⁴) and weight threshold (10⁻³).
    rho_max : local models with spectral radius ≥ rho_max are rejected (0.999).
    skip : samples at the start excluded from every fit (warm-up).
    fault_gain : M = fault_gain · I (0.2, eq. 34).
    """

    radius: float = 0.15
    target_clusters: int | None = None
    squash: float = 1.5
    accept: float = 0.5
    reject: float = 0.15
    max_points: int = 5000
    order_method: str = "rdi"
    fixed_order: Any = None
    m_max: int = 4
    kappa: float = 10.0
    rdi_form: str = "raw"
    order_policy: str = "per_cluster"
    coupling: str = "none"
    coupling_margin: float = 10.0
    weighting: str = "membership"
    weight_radius: float = 1.0
    lam: float = 1.0
    P0: float = 1e4
    w_min: float = 1e-3
    rho_max: float = 0.999
    skip: int = 1000
    fault_gain: float = 0.2

    def __post_init__(self):
        choices = {"order_method": ("rdi", "aic", "fixed"), "order_policy": ("per_cluster", "common"),
                   "coupling": ("none", "aic"), "weighting": ("membership", "validity", "hard"),
                   "rdi_form": ("raw", "canonical")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"IdentificationOptions.{name} = {getattr(self, name)!r}: expected one of {allowed}")
        if not 0 < self.radius <= 1:
            raise ValueError(f"IdentificationOptions.radius = {self.radius}: must be in (0, 1]")
        if not 0 < self.lam <= 1:
            raise ValueError(f"IdentificationOptions.lam = {self.lam}: must be in (0, 1]")
        if not 0 < self.rho_max <= 1:
            raise ValueError(f"IdentificationOptions.rho_max = {self.rho_max}: must be in (0, 1]")
        if int(self.m_max) < 1:
            raise ValueError(f"IdentificationOptions.m_max = {self.m_max}: must be >= 1")
        if self.order_method == "fixed" and self.fixed_order is None:
            raise ValueError("IdentificationOptions.fixed_order is required with order_method='fixed'")
        if self.target_clusters is not None and int(self.target_clusters) < 1:
            raise ValueError(f"IdentificationOptions.target_clusters = {self.target_clusters}: must be >= 1")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class IdentificationResult:
    """Output of :func:`identify_multimodel`: the multi-model, the clustering, the structure
    and order-test record of every local model, and what was rejected."""

    model: DecoupledMultiModel
    clustering: ClusteringResult | None
    structures: list[list[OutputStructure]]
    order_tests: list[list[dict]]
    rejected: list[dict] = field(default_factory=list)
    fit_mse: list[list[float]] = field(default_factory=list)

    def summary(self) -> dict:
        return {"n_models": self.model.n_models,
                "structures": [[s.to_dict() for s in row] for row in self.structures],
                "state_dims": self.model.state_dims,
                "spectral_radius": [lm.spectral_radius() for lm in self.model.models],
                "order_tests": self.order_tests, "rejected": self.rejected,
                "fit_mse": self.fit_mse}


def _as2d(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or not np.all(np.isfinite(a)):
        raise ValueError(f"`{name}`: expected a finite (K, n) array, got shape {a.shape}")
    return a


def tune_radius(z: np.ndarray, target: int, options: IdentificationOptions,
                grid: Sequence[float] | None = None) -> tuple[float, ClusteringResult]:
    """Largest r_a on a grid (0.05…0.6, step 0.01) whose clustering gives ``target`` centres
    (docs/method.md §3.1 step 4: "tune r_a until N = 6"); the closest count if none matches exactly."""
    grid = np.round(np.arange(0.6, 0.0499, -0.01), 4) if grid is None else np.asarray(grid)
    best = None
    data = ClusteringData(z, options.max_points)     # normalised once, distances once, for every r_a
    for r in grid:
        cl = data.cluster(float(r), options.squash, options.accept, options.reject)
        if cl.n_clusters == target:
            return float(r), cl
        if best is None or abs(cl.n_clusters - target) < abs(best[1].n_clusters - target):
            best = (float(r), cl)
    return best


def _weights(mu: np.ndarray, labels: np.ndarray, i: int, how: str, radius_factor: float = 1.0) -> np.ndarray:
    if how == "membership":
        # μ^(1/f²) = exp(−α d² / f²): the membership for the radius f·r_a
        return mu[:, i] ** (1.0 / radius_factor ** 2)
    if how == "validity":
        return mu[:, i] / np.maximum(mu.sum(axis=1), 1e-300)
    return (labels == i).astype(float)


def _subset_columns(j: int, s: OutputStructure, p: int, m: int) -> list[int]:
    """Columns of ``regressors(u, y, j, s)`` inside those of the structure of the same order
    coupling every other output (own lags, other outputs' lags in index order, inputs, constant)."""
    n = s.order
    others = [o for o in range(p) if o != j]
    cols = list(range(n))
    for c in s.coupled:
        start = n * (1 + others.index(c))
        cols += range(start, start + n)
    base = n * p
    cols += range(base, base + n * m)
    if s.affine:
        cols.append(base + n * m)
    return cols


def _fit(u, y, j, s, w, opts: IdentificationOptions, first: int, pool: dict | None = None
         ) -> tuple[np.ndarray, float]:
    """Membership-weighted fit of output ``j`` with structure ``s``.  With λ = 1 and a ``pool``
    (a dict kept for one weight vector), every structure of one order and output is solved
    from one QR of the regressors coupling every other output (:class:`SubsetLeastSquares`:
    the same least-squares problem as :func:`weighted_least_squares`, factored once)."""
    if opts.lam >= 1.0 and pool is not None:
        p, m = y.shape[1], u.shape[1]
        key = (j, s.order, s.affine)
        if key not in pool:
            full = OutputStructure(s.order, tuple(o for o in range(p) if o != j), s.affine)
            pool[key] = SubsetLeastSquares(regressors(u, y, j, full)[first:], y[first:, j], w[first:], opts.w_min)
        return pool[key].solve(_subset_columns(j, s, p, m))
    Phi = regressors(u, y, j, s)[first:]
    target = y[first:, j]
    ww = w[first:]
    if opts.lam >= 1.0:
        return weighted_least_squares(Phi, target, ww, opts.w_min)
    theta, _ = weighted_rls(Phi, target, ww, opts.lam, opts.P0, None, opts.w_min)
    keep = ww >= opts.w_min
    res = target[keep] - Phi[keep] @ theta
    return theta, float((ww[keep] * res ** 2).sum() / ww[keep].sum())


def _aic(mse: float, n_eff: float, n_par: int) -> float:
    return n_eff * math.log(max(mse, 1e-300)) + 2 * n_par


def _choose_coupling(u, y, j, order, w, opts, first, pool: dict | None = None) -> tuple[tuple[int, ...], list]:
    """Forward selection of coupled outputs for equation j by AIC (weighted)."""
    p = y.shape[1]
    n_eff = float(w[first:].sum() ** 2 / max((w[first:] ** 2).sum(), 1e-300))
    chosen: list[int] = []
    _, mse = _fit(u, y, j, OutputStructure(order, ()), w, opts, first, pool)
    best = _aic(mse, n_eff, OutputStructure(order, ()).n_params(u.shape[1]))
    trail = [{"coupled": [], "aic": best}]
    while True:
        cands = [m for m in range(p) if m != j and m not in chosen]
        scores = []
        for m in cands:
            s = OutputStructure(order, tuple(chosen + [m]))
            _, mse = _fit(u, y, j, s, w, opts, first, pool)
            scores.append((_aic(mse, n_eff, s.n_params(u.shape[1])), m))
        if not scores:
            break
        a, m = min(scores)
        if a < best - opts.coupling_margin:
            chosen.append(m)
            best = a
            trail.append({"coupled": list(chosen), "aic": a})
        else:
            break
    return tuple(sorted(chosen)), trail


def _block_radius(lm: LocalModel, structures: list[OutputStructure]) -> list[float]:
    """Spectral radius of each output's diagonal block (exact for decoupled structures)."""
    off = np.concatenate([[0], np.cumsum([s.order for s in structures])]).astype(int)
    return [float(np.max(np.abs(np.linalg.eigvals(lm.A[off[j]:off[j + 1], off[j]:off[j + 1]]))))
            for j in range(len(structures))]


def _fit_local(u, y, w, orders: list[int], opts: IdentificationOptions, first: int, n_faults: int):
    """Fit one local model with the requested per-output orders, then enforce strict stability
    (docs/method.md §3: reject |a| ≥ rho_max): while the realised model has spectral radius ≥ rho_max,
    first drop the cross-output terms of the offending equations, then lower their orders.
    Returns ``(LocalModel, structures, mse per output, notes)``; the caller rejects the model if
    it is still not stable at first order without coupling."""
    p = y.shape[1]
    orders = list(orders)
    allow_coupling = [opts.coupling == "aic"] * p
    notes: list[dict] = []
    pool: dict = {}          # one QR per (output, order) for this weight vector
    while True:
        s_list, th_list, mse_list = [], [], []
        for j in range(p):
            coupled: tuple[int, ...] = ()
            if allow_coupling[j]:
                coupled, _trail = _choose_coupling(u, y, j, orders[j], w, opts, first, pool)
            s = OutputStructure(orders[j], coupled)
            theta, mse = _fit(u, y, j, s, w, opts, first, pool)
            s_list.append(s)
            th_list.append(theta)
            mse_list.append(mse)
        lm = realise(s_list, th_list, u.shape[1], n_faults)
        rho = lm.spectral_radius()
        if rho < opts.rho_max:
            return lm, s_list, mse_list, notes
        # which equations carry the unstable mode: the eigenvector's weight per output block
        vals, vecs = np.linalg.eig(lm.A)
        v = np.abs(vecs[:, int(np.argmax(np.abs(vals)))])
        off = np.concatenate([[0], np.cumsum([s.order for s in s_list])]).astype(int)
        share = [float(v[off[j]:off[j + 1]].sum()) for j in range(p)]
        j = int(np.argmax(share))
        if any(s.coupled for s in s_list):
            k = max((jj for jj in range(p) if s_list[jj].coupled), key=lambda jj: share[jj])
            allow_coupling[k] = False
            notes.append({"output": k, "spectral_radius": rho, "action": "cross-output terms removed"})
        elif orders[j] > 1:
            notes.append({"output": j, "order": orders[j], "spectral_radius": rho,
                          "action": f"order lowered to {orders[j] - 1}"})
            orders[j] -= 1
        elif any(o > 1 for o in orders):
            j = max(range(p), key=lambda jj: orders[jj])
            notes.append({"output": j, "order": orders[j], "spectral_radius": rho,
                          "action": f"order lowered to {orders[j] - 1}"})
            orders[j] -= 1
        else:
            return lm, s_list, mse_list, notes


def _orders_for_cluster(u, y, rows, w, opts: IdentificationOptions) -> tuple[list[int], list[dict]]:
    p = y.shape[1]
    if opts.order_method == "fixed":
        fo = opts.fixed_order
        orders = [int(fo)] * p if np.ndim(fo) == 0 else [int(v) for v in fo]
        if len(orders) != p:
            raise ValueError(f"IdentificationOptions.fixed_order: {len(orders)} orders for {p} outputs")
        return orders, [{"order": o, "method": "fixed"} for o in orders]
    orders, tests = [], []
    for j in range(p):
        est: OrderEstimate = estimate_order(u if u.shape[1] > 1 else u[:, 0], y[:, j], rows, opts.m_max,
                                            opts.kappa, opts.order_method, weights=None,
                                            form=opts.rdi_form)
        orders.append(est.order)
        tests.append(est.to_dict())
    return orders, tests


def _identify(u, y, mu, labels, opts: IdentificationOptions, progress: Callable[[str], None] | None,
              n_faults: int):
    """Local models for the given memberships; returns lists + rejected cluster indices."""
    N = mu.shape[1]
    p = y.shape[1]
    first = max(opts.skip, opts.m_max + 1)
    rows_all = np.arange(first, y.shape[0])
    per_cluster_orders, tests = [], []
    for i in range(N):
        rows = rows_all[labels[rows_all] == i]
        if rows.size < 50 * (2 * opts.m_max + 2):
            # too few samples for a meaningful order test: fall back to first order
            per_cluster_orders.append([1] * p)
            tests.append([{"order": 1, "method": "default", "reason": f"{rows.size} samples in cluster"}] * p)
            continue
        o, t = _orders_for_cluster(u, y, rows, None, opts)
        per_cluster_orders.append(o)
        tests.append(t)
        if progress:
            progress(f"order test cluster {i + 1}/{N}: {o}")
    if opts.order_policy == "common":
        common = [max(o[j] for o in per_cluster_orders) for j in range(p)]
        per_cluster_orders = [list(common) for _ in range(N)]
    models, structures, mses, reject_notes, bad = [], [], [], [], []
    for i in range(N):
        w = _weights(mu, labels, i, opts.weighting, opts.weight_radius)
        lm, s_list, mse_list, notes = _fit_local(u, y, w, per_cluster_orders[i], opts, first, n_faults)
        for note in notes:
            reject_notes.append({"cluster": i, **note})
        if lm.spectral_radius() >= opts.rho_max:
            bad.append(i)
            reject_notes.append({"cluster": i, "spectral_radius": lm.spectral_radius(),
                                 "block_radius": _block_radius(lm, s_list), "action": "cluster dropped"})
        models.append(lm)
        structures.append(s_list)
        mses.append(mse_list)
        if progress:
            progress(f"local model {i + 1}/{N}: orders {[s.order for s in s_list]}, rho = {lm.spectral_radius():.4f}")
    return models, structures, tests, mses, reject_notes, bad


def identify_multimodel(u: np.ndarray, y: np.ndarray, sample_time: float,
                        options: IdentificationOptions | None = None, *,
                        output_names: Sequence[str] = (), output_units: Sequence[str] = (),
                        input_names: Sequence[str] = (), provenance: dict | None = None,
                        progress: Callable[[str], None] | None = None) -> IdentificationResult:
    """Identify a decoupled multi-model from input ``u`` (K, m) and output ``y`` (K, p).

    Returns an :class:`IdentificationResult` whose ``model`` is a
    :class:`~fdi_monitor.multimodel.DecoupledMultiModel` with Gaussian-membership validities on
    ``z = [u, y]`` and ``M = fault_gain · I``; its ``provenance`` records the options, the
    structures, the order tests and anything rejected (plus the caller's ``provenance``).
    """
    opts = IdentificationOptions() if options is None else options
    u = _as2d(u, "u")
    y = _as2d(y, "y")
    if u.shape[0] != y.shape[0]:
        raise ValueError(f"`u` has {u.shape[0]} samples, `y` has {y.shape[0]}")
    K, m = u.shape
    p = y.shape[1]
    if K <= opts.skip + 10 * (2 * opts.m_max + 2):
        raise ValueError(f"identify_multimodel: {K} samples is too few (skip = {opts.skip})")
    z = np.hstack([u, y])
    zfit = z[opts.skip:]
    radius = opts.radius
    if opts.target_clusters is not None:
        radius, cl = tune_radius(zfit, int(opts.target_clusters), opts)
    else:
        cl = subtractive_clustering(zfit, radius, opts.squash, opts.accept, opts.reject, opts.max_points)
    if progress:
        progress(f"clustering: r_a = {radius}, N = {cl.n_clusters}")
    centres = cl.centres
    dropped_all: list[dict] = []
    while True:
        d2 = ((cl.normalise(z)[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
        mu = np.exp(-cl.alpha * d2)
        labels = np.argmin(d2, axis=1)
        models, structures, tests, mses, notes, bad = _identify(u, y, mu, labels, opts, progress, p)
        if not bad:
            break
        if len(bad) == centres.shape[0]:
            raise RuntimeError(f"identify_multimodel: every local model has spectral radius >= "
                               f"{opts.rho_max}; notes: {notes}")
        dropped_all.extend(n for n in notes if n.get("action") == "cluster dropped")
        keep = [i for i in range(centres.shape[0]) if i not in bad]
        centres = centres[keep]
        if progress:
            progress(f"dropped cluster(s) {bad} (not strictly stable); refitting with N = {len(keep)}")
    notes = dropped_all + notes
    signals = tuple(f"u{q}" for q in range(m)) + tuple(f"y{j}" for j in range(p))
    validity = GaussianValidity(centres=centres.copy(), radius=float(radius), z_min=cl.z_min.copy(),
                                z_max=cl.z_max.copy(), signals=signals)
    prov = dict(provenance or {})
    prov["identification"] = {
        "method": "fdi_monitor.identification.identify_multimodel (docs/method.md §3, §3.5)",
        "options": opts.to_dict(), "radius_used": float(radius), "n_samples": int(K),
        "clusters_found": int(cl.n_clusters),
        "structures": [[s.to_dict() for s in row] for row in structures],
        "order_tests": tests, "rejected": notes,
    }
    # where the data were: ranges, clusters and novelty scale (fdi_monitor.envelope)
    from fdi_monitor.envelope import OperatingEnvelope

    names = tuple(input_names or (f"u{q}" for q in range(m))) + tuple(output_names or (f"y{j}" for j in range(p)))
    envelope = OperatingEnvelope.from_data(u[opts.skip:], y[opts.skip:], centres, radius, names, signals,
                                           low=cl.z_min, high=cl.z_max).to_dict()
    model = DecoupledMultiModel(models=models, M=opts.fault_gain * np.eye(p), sample_time=float(sample_time),
                                validity=validity, output_names=tuple(output_names),
                                output_units=tuple(output_units), input_names=tuple(input_names),
                                provenance=prov, envelope=envelope)
    cl_used = replace(cl, centres=centres.copy(), centres_raw=cl.z_min + centres * (cl.z_max - cl.z_min))
    return IdentificationResult(model=model, clustering=cl_used, structures=structures, order_tests=tests,
                                rejected=notes, fit_mse=mses)


def identify_global(u: np.ndarray, y: np.ndarray, sample_time: float, structures: Sequence[OutputStructure],
                    options: IdentificationOptions | None = None, **kw) -> IdentificationResult:
    """Single global model (N = 1, unit weights) with the given per-output structure: the
    comparison model of Figure 5.  Its validity is a single centre (``V ≡ 1``)."""
    opts = IdentificationOptions() if options is None else options
    u = _as2d(u, "u")
    y = _as2d(y, "y")
    p = y.shape[1]
    first = max(opts.skip, opts.m_max + 1)
    w = np.ones(y.shape[0])
    gopts = replace(opts, coupling="aic" if any(s.coupled for s in structures) else "none")
    lm, s_list, mse_list, notes = _fit_local(u, y, w, [s.order for s in structures], gopts, first, p)
    z = np.hstack([u, y])
    lo, hi = z.min(axis=0), z.max(axis=0)
    hi = np.where(hi > lo, hi, lo + 1)
    signals = tuple(f"u{q}" for q in range(u.shape[1])) + tuple(f"y{j}" for j in range(p))
    validity = GaussianValidity(centres=np.full((1, z.shape[1]), 0.5), radius=1.0, z_min=lo, z_max=hi,
                                signals=signals)
    prov = dict(kw.pop("provenance", None) or {})
    prov["identification"] = {"method": "global model (N = 1, unit weights)",
                              "structures": [[s.to_dict() for s in s_list]], "rejected": notes}
    model = DecoupledMultiModel(models=[lm], M=opts.fault_gain * np.eye(p), sample_time=float(sample_time),
                                validity=validity, provenance=prov, **kw)
    return IdentificationResult(model=model, clustering=None, structures=[s_list], order_tests=[],
                                rejected=notes, fit_mse=[mse_list])
