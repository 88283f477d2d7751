"""Operating envelope of an identified model: where its data were, and how far a sample is.

A data-driven model is only known to be right near the data it was identified on.  The
:class:`OperatingEnvelope` summarises the identification data in the scheduling space
``x = [u, y]`` (the space of the multi-model's Gaussian validities,
:class:`~fdi_monitor.multimodel.GaussianValidity`) by

* per-variable **ranges** ``[low_j, high_j]`` of every input and output, widened by a
  ``margin`` (a fraction of the span on each side);
* the **cluster support** ``s = max_i μ_i``, ``μ_i = exp(−α ‖z − c_i‖²)``: the largest
  Gaussian validity *before* normalisation (1 at a cluster centre, → 0 far from every centre;
  reported, not used in the decision: the identification data themselves reach
  ``s < 10⁻¹²`` on fast transients);
* a **novelty score**: the Mahalanobis distance to the nearest cluster,
  ``d_i = √((z − m_i)ᵀ S_i⁻¹ (z − m_i))`` with ``m_i``, ``S_i`` the mean and covariance of the
  identification samples nearest to centre ``i``, divided by the ``quantile`` (0.999) of the
  cluster's own distances: ``n = min_i d_i / e_i`` is 1 at the edge of the data.

The per-sample **score** is ``max(max_j r_j, n)`` with the range ratio
``r_j = |x_j − (low_j + high_j)/2| / (span_j/2 + margin·span_j)`` and the novelty divided by
``1 + margin``: ``score ≤ 1`` is *inside*.  The variable that left (the largest ``r_j``, or for
the novelty the coordinate with the largest standardised deviation from the nearest cluster)
is named in the :class:`Assessment` (a variable beyond its range first).

Per sample the envelope is a pure function of ``(u, y)``; the time logic (enter at once,
release after ``hold_s`` inside, with a release level below 1) is the separate
:class:`ValidityGate`.  :meth:`OperatingEnvelope.assess` and
:meth:`OperatingEnvelope.assess_batch` give the same numbers (one vectorised path), and so do
:meth:`ValidityGate.step` and :meth:`ValidityGate.batch` (one compiled kernel).

The envelope is plain data: :meth:`OperatingEnvelope.to_dict` is the optional ``envelope``
section of a multi-model file (docs/validity.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from numba import njit

from fdi_monitor.plaindata import as_matrix, as_vector

__all__ = ["Assessment", "AssessmentBatch", "OperatingEnvelope", "ValidityGate", "ValidityGuard",
           "guard_from_config", "DisturbanceRule", "EnvelopeError", "ENVELOPE_KIND", "OUTSIDE_MESSAGE", "IMPLAUSIBLE_MESSAGE"]

ENVELOPE_KIND = "data_envelope"
ENVELOPE_VERSION = 1


class EnvelopeError(ValueError):
    """An envelope section or argument is malformed; the message names the bad entry."""


@dataclass(frozen=True)
class Assessment:
    """One sample against the envelope.

    inside : bool
        ``score <= 1``.
    score : float
        ``max(range ratio, novelty)``; 1 = edge of the identification data plus margin.
    variable : str or None
        Outside: the variable that left its range (``"i_rq"``) or, when only the novelty is
        beyond 1, the coordinate furthest from the nearest cluster (``"i_rq (novelty)"``).
        Inside: None.
    support : float
        Largest Gaussian membership before normalisation (1 at a cluster centre).
    """

    inside: bool
    score: float
    variable: str | None
    support: float


@dataclass(frozen=True)
class AssessmentBatch:
    """:class:`Assessment` fields stacked over K samples; ``variable_index`` codes the variable
    (−1 inside, ``j`` range of variable j, ``d + j`` novelty along variable j)."""

    inside: np.ndarray
    score: np.ndarray
    variable_index: np.ndarray
    support: np.ndarray
    labels: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.score.shape[0])

    @property
    def variable(self) -> np.ndarray:
        """Variable names (object array, None inside)."""
        names = np.array(list(self.labels) + [None], dtype=object)
        return names[self.variable_index]

    def __getitem__(self, k: int) -> Assessment:
        i = int(self.variable_index[k])
        return Assessment(bool(self.inside[k]), float(self.score[k]), None if i < 0 else self.labels[i],
                          float(self.support[k]))


def _err(msg: str) -> EnvelopeError:
    return EnvelopeError(msg)


class OperatingEnvelope:
    """Ranges, cluster support and novelty of identification data (module docstring).

    Parameters
    ----------
    names : sequence of str
        Variable names, inputs first then outputs (``["f_r", "speed", "i_rd", "i_rq"]``).
    signals : sequence of str
        The same variables as ``"u0"``, ``"y2"`` ... (indices into the input / output vectors).
    low, high : array_like (d,)
        Range of every variable on the identification data (``high > low``); also the min-max
        normalisation of the validity space ``z``.
    centres : array_like (N, d)
        Cluster centres in normalised coordinates (the multi-model's validity centres).
    radius : float
        Chiu radius ``r_a`` of the memberships (``α = 4 / r_a²``).
    means, covariances : array_like (N, d), (N, d, d)
        Mean and covariance (normalised coordinates) of the identification samples nearest
        to each centre.
    edges : array_like (N,)
        ``quantile`` of every cluster's own Mahalanobis distances: 1 on the novelty scale.
    margin : float
        Widening of ranges and novelty edge, fraction (≥ 0) of the span (0.1 = 10 %).
    quantile : float
        Quantile that defined ``edges`` (recorded only).
    n_samples : int
        Number of identification samples summarised (recorded only).
    max_step : array_like (d,), optional
        Largest one-sample change of every variable in the data (the default rate bound of
        :class:`~fdi_monitor.plausibility.PlausibilityCheck` builds on it).

    Raises
    ------
    EnvelopeError
        On an inconsistent size, non-positive span or radius, a negative margin, or a
        covariance that is not positive definite; the message names the entry.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> u = rng.uniform(0, 1, (2000, 1)); y = 2 * u + 0.01 * rng.standard_normal((2000, 1))
    >>> env = OperatingEnvelope.from_data(u, y, [[0.5, 0.5]], 0.5, ("u", "y"))
    >>> env.assess([0.5], [1.0]).inside, env.assess([3.0], [6.0]).variable
    (True, 'u')
    >>> env.assess([0.5], [1.6]).variable       # in both ranges, off the data
    'y (novelty)'
    """

    def __init__(self, names: Sequence[str], signals: Sequence[str], low, high, centres, radius: float,
                 means, covariances, edges, margin: float = 0.1, quantile: float = 0.999,
                 n_samples: int = 0, max_step=None):
        self.names = tuple(str(n) for n in names)
        self.signals = tuple(str(s) for s in signals)
        d = len(self.names)
        if d == 0 or len(self.signals) != d:
            raise _err(f"`signals`: {len(self.signals)} entries for {d} variable names")
        for s in self.signals:
            if len(s) < 2 or s[0] not in "uy" or not s[1:].isdigit():
                raise _err(f"`signals`: entry {s!r} must look like 'u0' or 'y2'")
        self.low = as_vector(low, "envelope.low", d, error=EnvelopeError)
        self.high = as_vector(high, "envelope.high", d, error=EnvelopeError)
        if np.any(self.high <= self.low):
            bad = self.names[int(np.argmax(self.high <= self.low))]
            raise _err(f"`envelope.high` must exceed `envelope.low` for every variable ({bad!r} does not)")
        self.centres = as_matrix(centres, "envelope.centres", (None, d), error=EnvelopeError)
        n_clusters = self.centres.shape[0]
        if not (float(radius) > 0 and math.isfinite(float(radius))):
            raise _err(f"`envelope.radius` = {radius!r}: must be a positive number")
        self.radius = float(radius)
        self.means = as_matrix(means, "envelope.means", (n_clusters, d), error=EnvelopeError)
        cov = np.asarray(covariances, dtype=float)
        if cov.shape != (n_clusters, d, d) or not np.all(np.isfinite(cov)):
            raise _err(f"`envelope.covariances`: shape {cov.shape}, expected ({n_clusters}, {d}, {d}) finite")
        self.covariances = cov
        try:
            chol = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise _err("`envelope.covariances`: every covariance must be positive definite") from None
        self._inv_chol = np.linalg.inv(chol)             # L⁻¹: d² = ‖L⁻¹ (z − m)‖²
        self._std = np.sqrt(np.einsum("nii->ni", cov))   # per-cluster standard deviations
        self.edges = as_vector(edges, "envelope.edges", n_clusters, error=EnvelopeError)
        if np.any(self.edges <= 0):
            raise _err("`envelope.edges`: must be positive")
        margin = float(margin)
        if not (margin >= 0 and math.isfinite(margin)):
            raise _err(f"`margin` = {margin!r}: must be a number >= 0")
        self.margin = margin
        self.quantile = float(quantile)
        self.n_samples = int(n_samples)
        # largest one-sample change of every variable in the data (for plausibility bounds)
        self.max_step = None if max_step is None else as_vector(max_step, "envelope.max_step", d,
                                                                error=EnvelopeError)
        is_y = np.array([s[0] == "y" for s in self.signals])
        self._is_y = is_y
        self._index = np.array([int(s[1:]) for s in self.signals])
        self._span = self.high - self.low
        self._mid = 0.5 * (self.low + self.high)
        self._half = 0.5 * self._span + margin * self._span
        self.labels = self.names + tuple(f"{n} (novelty)" for n in self.names)
        self._m_need = int(self._index[~is_y].max()) + 1 if np.any(~is_y) else 0
        self._p_need = int(self._index[is_y].max()) + 1 if np.any(is_y) else 0
        self._row = np.empty((1, d))
        self._row_out = (np.empty(1), np.empty(1, dtype=np.int64), np.empty(1))
        self._alpha = 4.0 / self.radius ** 2

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_data(cls, u: np.ndarray, y: np.ndarray, centres: np.ndarray, radius: float,
                  names: Sequence[str], signals: Sequence[str] | None = None, margin: float = 0.1,
                  quantile: float = 0.999, low: np.ndarray | None = None,
                  high: np.ndarray | None = None) -> "OperatingEnvelope":
        """Summarise identification data.

        Parameters
        ----------
        u, y : array_like (K, m), (K, p)
            Identification inputs and outputs (finite).
        centres : array_like (N, d)
            Cluster centres in coordinates normalised by ``low``/``high``.
        radius : float
            Membership radius ``r_a``.
        names : sequence of str
            Variable names of the ``d`` coordinates.
        signals : sequence of str, optional
            Coordinates as ``"u0"``/``"y1"``; default all inputs then all outputs.
        margin, quantile : float
            See the class.  ``quantile`` in (0, 1].
        low, high : array_like (d,), optional
            Normalisation (default: the data's min and max, as the clustering uses).

        Returns
        -------
        OperatingEnvelope

        Notes
        -----
        Every sample is assigned to its nearest centre (Euclidean, normalised z, as the hard
        labels of the identification); the covariance of a cluster with fewer than ``2 d``
        samples is the pooled covariance.  A ridge of ``10⁻⁹ + 10⁻⁶ · trace/d`` keeps it
        positive definite.
        """
        u = np.asarray(u, dtype=float)
        y = np.asarray(y, dtype=float)
        u = u.reshape(u.shape[0], -1)
        y = y.reshape(y.shape[0], -1)
        if u.shape[0] != y.shape[0] or u.shape[0] < 2:
            raise _err(f"`u`, `y`: {u.shape[0]} and {y.shape[0]} samples (need the same number, >= 2)")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
            raise _err("`u`, `y`: identification data must be finite")
        if not 0 < float(quantile) <= 1:
            raise _err(f"`quantile` = {quantile!r}: must be in (0, 1]")
        if signals is None:
            signals = [f"u{q}" for q in range(u.shape[1])] + [f"y{j}" for j in range(y.shape[1])]
        X = _raw(u, y, signals)
        lo = X.min(axis=0) if low is None else np.asarray(low, dtype=float)
        hi = X.max(axis=0) if high is None else np.asarray(high, dtype=float)
        Z = (X - lo) / (hi - lo)
        C = np.asarray(centres, dtype=float)
        d = Z.shape[1]
        lab = np.argmin(((Z[:, None, :] - C[None, :, :]) ** 2).sum(axis=2), axis=1)
        pooled = np.cov(Z.T).reshape(d, d)
        means, covs = [], []
        for i in range(C.shape[0]):
            Zi = Z[lab == i]
            if Zi.shape[0] >= 2 * d:
                m, S = Zi.mean(axis=0), np.cov(Zi.T).reshape(d, d)
            else:
                m, S = (Zi.mean(axis=0) if Zi.size else C[i]), pooled
            S = S + (1e-9 + 1e-6 * np.trace(S) / d) * np.eye(d)
            means.append(m)
            covs.append(S)
        env = cls(names, signals, lo, hi, C, radius, np.array(means), np.array(covs), np.ones(C.shape[0]),
                  margin=margin, quantile=quantile, n_samples=Z.shape[0],
                  max_step=np.abs(np.diff(X, axis=0)).max(axis=0))
        dist = env._mahalanobis(Z)
        edges = np.array([np.quantile(dist[lab == i, i], quantile) if np.any(lab == i) else 1.0
                          for i in range(C.shape[0])])
        env.edges = np.maximum(edges, 1e-12)
        return env

    def with_margin(self, margin: float) -> "OperatingEnvelope":
        """A copy with another ``margin`` (the monitor file may override the model's)."""
        return OperatingEnvelope(self.names, self.signals, self.low, self.high, self.centres, self.radius,
                                 self.means, self.covariances, self.edges, margin, self.quantile,
                                 self.n_samples, self.max_step)

    # -- evaluation --------------------------------------------------------------------
    def _mahalanobis(self, Z: np.ndarray) -> np.ndarray:
        D = Z[:, None, :] - self.means[None, :, :]                  # (K, N, d)
        W = np.einsum("nij,knj->kni", self._inv_chol, D)
        return np.sqrt((W ** 2).sum(axis=2))                        # (K, N)

    def assess_batch(self, u: np.ndarray, y: np.ndarray) -> AssessmentBatch:
        """Assess K samples: ``u`` (K, m), ``y`` (K, p) → :class:`AssessmentBatch`.

        Non-finite samples are outside with score ``inf`` (the variable is the first
        non-finite one)."""
        u = np.asarray(u, dtype=float)
        y = np.asarray(y, dtype=float)
        K = y.shape[0] if y.ndim == 2 else 1
        u = u.reshape(K, -1)
        y = y.reshape(K, -1)
        m_need, p_need = self._m_need, self._p_need
        if u.shape[1] < m_need:
            raise _err(f"`u`: {u.shape[1]} inputs, the envelope reads {m_need}")
        if y.shape[1] < p_need:
            raise _err(f"`y`: {y.shape[1]} outputs, the envelope reads {p_need}")
        X = np.ascontiguousarray(_raw(u, y, self.signals))
        score = np.empty(K)
        var = np.empty(K, dtype=np.int64)
        support = np.empty(K)
        _assess(X, self._mid, self._half, self.low, self._span, self.means, self._inv_chol, self.edges,
                self._std, self.centres, self._alpha, self.margin, score, var, support)
        return AssessmentBatch(score <= 1.0, score, var, support, self.labels)

    def assess_row(self, u: np.ndarray, y: np.ndarray) -> tuple[float, int, float]:
        """``(score, variable code, support)`` of one sample: the kernel of
        :meth:`assess_batch` on a block of one, without building result objects (the
        per-sample path of the monitor)."""
        u = np.asarray(u, dtype=float).reshape(-1)
        y = np.asarray(y, dtype=float).reshape(-1)
        if u.shape[0] < self._m_need:
            raise _err(f"`u`: {u.shape[0]} inputs, the envelope reads {self._m_need}")
        if y.shape[0] < self._p_need:
            raise _err(f"`y`: {y.shape[0]} outputs, the envelope reads {self._p_need}")
        _gather(u, y, self._is_y, self._index, self._row[0])
        score, var, support = self._row_out
        _assess(self._row, self._mid, self._half, self.low, self._span, self.means, self._inv_chol, self.edges,
                self._std, self.centres, self._alpha, self.margin, score, var, support)
        return float(score[0]), int(var[0]), float(support[0])

    def assess(self, u: np.ndarray, y: np.ndarray) -> Assessment:
        """One sample ``u`` (m,), ``y`` (p,) → :class:`Assessment` (the batch path on one row)."""
        return self.assess_batch(np.reshape(np.asarray(u, dtype=float), (1, -1)),
                                 np.reshape(np.asarray(y, dtype=float), (1, -1)))[0]


    # -- plain data --------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The ``envelope`` section of a multi-model file (plain lists and numbers)."""
        return {"kind": ENVELOPE_KIND, "version": ENVELOPE_VERSION, "names": list(self.names),
                "signals": list(self.signals), "low": self.low.tolist(), "high": self.high.tolist(),
                "margin": self.margin, "quantile": self.quantile, "n_samples": self.n_samples,
                "radius": self.radius, "centres": self.centres.tolist(),
                "clusters": {"means": self.means.tolist(), "covariances": self.covariances.tolist(),
                             "edges": self.edges.tolist()},
                "max_step": None if self.max_step is None else self.max_step.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "OperatingEnvelope":
        """Inverse of :meth:`to_dict`; raises :class:`EnvelopeError` naming a missing key."""
        if not isinstance(d, Mapping):
            raise _err(f"`envelope`: expected a mapping, got {type(d).__name__}")
        if d.get("kind") != ENVELOPE_KIND:
            raise _err(f"`envelope.kind` = {d.get('kind')!r}: expected {ENVELOPE_KIND!r}")
        if d.get("version") != ENVELOPE_VERSION:
            raise _err(f"`envelope.version` = {d.get('version')!r}: expected {ENVELOPE_VERSION}")
        for key in ("names", "signals", "low", "high", "radius", "centres", "clusters"):
            if key not in d:
                raise _err(f"`envelope.{key}` is missing")
        cl = d["clusters"]
        if not isinstance(cl, Mapping) or any(k not in cl for k in ("means", "covariances", "edges")):
            raise _err("`envelope.clusters`: expected a mapping with means, covariances, edges")
        return cls(d["names"], d["signals"], d["low"], d["high"], d["centres"], d["radius"], cl["means"],
                   cl["covariances"], cl["edges"], margin=d.get("margin", 0.1),
                   quantile=d.get("quantile", 0.999), n_samples=d.get("n_samples", 0),
                   max_step=d.get("max_step"))

    def __repr__(self) -> str:
        return (f"OperatingEnvelope({list(self.names)}, {self.centres.shape[0]} clusters, "
                f"margin={self.margin})")


@njit(cache=True)
def _gather(u, y, is_y, index, row):
    for j in range(row.shape[0]):
        row[j] = y[index[j]] if is_y[j] else u[index[j]]


@njit(cache=True)
def _assess(X, mid, half, low, span, means, inv_chol, edges, std, centres, alpha, margin, score, var, support):
    """Per-sample kernel of :meth:`OperatingEnvelope.assess_batch` (module docstring for the
    quantities); ``inv_chol`` holds the lower-triangular ``L_i⁻¹`` of ``S_i = L_i L_iᵀ``."""
    K, d = X.shape
    N = means.shape[0]
    z = np.empty(d)
    for k in range(K):
        bad = -1
        for j in range(d):
            if not np.isfinite(X[k, j]):
                bad = j
                break
        if bad >= 0:
            score[k] = np.inf
            var[k] = bad
            support[k] = 0.0
            continue
        r_max = -1.0
        r_arg = 0
        for j in range(d):
            r = abs(X[k, j] - mid[j]) / half[j]
            if r > r_max:
                r_max = r
                r_arg = j
            z[j] = (X[k, j] - low[j]) / span[j]
        best = np.inf
        near = 0
        e_min = np.inf
        for i in range(N):
            s2 = 0.0
            e2 = 0.0
            for a in range(d):
                acc = 0.0
                for b in range(a + 1):
                    acc += inv_chol[i, a, b] * (z[b] - means[i, b])
                s2 += acc * acc
                e2 += (z[a] - centres[i, a]) ** 2
            di = math.sqrt(s2) / edges[i]
            if di < best:
                best = di
                near = i
            if e2 < e_min:
                e_min = e2
        nov = best / (1.0 + margin)
        n_arg = 0
        dev_max = -1.0
        for j in range(d):
            dev = abs(z[j] - means[near, j]) / std[near, j]
            if dev > dev_max:
                dev_max = dev
                n_arg = j
        support[k] = math.exp(-alpha * e_min)
        sc = max(r_max, nov)
        score[k] = sc
        if sc <= 1.0:
            var[k] = -1
        elif r_max > 1.0 or r_max >= nov:
            # a variable beyond its range is named first; otherwise the novelty's coordinate
            var[k] = r_arg
        else:
            var[k] = d + n_arg


def _raw(u: np.ndarray, y: np.ndarray, signals: Sequence[str]) -> np.ndarray:
    cols = [(y if s[0] == "y" else u)[:, int(s[1:])] for s in signals]
    return np.column_stack(cols)


# ------------------------------------------------------------------------------------------
# time logic
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def _gate(score, var, release, hold, state, out_valid, out_var):
    """Shared kernel of :meth:`ValidityGate.step` and :meth:`ValidityGate.batch`.

    ``state`` = [valid (0/1), samples inside since the last exit, last variable index]."""
    valid = state[0] != 0
    count = state[1]
    last = state[2]
    for k in range(score.shape[0]):
        s = score[k]
        if not (s <= 1.0):                   # outside (NaN counts as outside)
            valid = False
            count = 0
            last = var[k]
        elif not valid:
            if s <= release:
                count += 1
                if count >= hold:
                    valid = True
                    last = -1
            else:
                count = 0
        out_valid[k] = valid
        out_var[k] = last
    state[0] = 1 if valid else 0
    state[1] = count
    state[2] = last


@njit(cache=True)
def _resume(valid, S, T, D, L, held):
    """Shared kernel of :meth:`ValidityGuard.step_output` and :meth:`ValidityGuard.batch_output`:
    the envelope's rule on the levels ``L`` (K, p, in place).

    ``held[j]`` per channel: 0 free, 1 *held* (WARN), 2 *carried* (ERROR).  A detection
    (``D``) that is ERROR inside validity is carried: it stays ERROR as long as
    the detection lasts, through an envelope excursion too (the latch says the fault is still
    there; lowering it would split one fault into ERROR, WARN, ERROR).  A detection that is on
    while not valid and is not carried (it started outside, or in a gate's release hold) is
    held: WARN while not valid and, once valid again, until a sample whose statistic exceeds
    its threshold, ``S > T`` (a NaN statistic never exceeds), from which it is carried.  The end
    of a detection frees the channel.  So no ERROR episode starts outside validity and an
    excursion never splits one."""
    K, p = L.shape
    for k in range(K):
        for j in range(p):
            if not D[k, j]:
                held[j] = 0
            elif not valid[k]:
                if held[j] != 2:
                    held[j] = 1
            elif held[j] == 1:
                if S[k, j] > T[k, j]:
                    held[j] = 2 if L[k, j] == 2 else 0
            elif L[k, j] == 2:
                held[j] = 2
            else:
                held[j] = 0
            if L[k, j] == 2 and held[j] == 1:
                L[k, j] = 1


class ValidityGate:
    """Hysteresis and hold time on the envelope score.

    The monitor is *valid* until a sample has ``score > 1``; it becomes valid again once the
    score has stayed ``≤ release`` for ``hold_s`` seconds without interruption.  While not
    valid the gate keeps the variable of the last exit, so the warning can name it during the
    hold.

    Parameters
    ----------
    sample_time : float
        Sample time (s).
    hold_s : float
        Release hold time (s), ≥ 0 (0: valid again at the first sample at or below
        ``release``).
    release : float
        Release level in (0, 1].

    Raises
    ------
    ValueError
        Naming the bad argument.
    """

    def __init__(self, sample_time: float, hold_s: float = 1.0, release: float = 0.9):
        if not (float(sample_time) > 0 and math.isfinite(float(sample_time))):
            raise ValueError(f"`sample_time` = {sample_time!r}: must be a positive number of seconds")
        if not (float(hold_s) >= 0 and math.isfinite(float(hold_s))):
            raise ValueError(f"`hold_s` = {hold_s!r}: must be a number of seconds >= 0")
        if not 0 < float(release) <= 1:
            raise ValueError(f"`release` = {release!r}: must be in (0, 1]")
        self.sample_time = float(sample_time)
        self.hold_s = float(hold_s)
        self.release = float(release)
        self.hold_samples = max(1, int(round(self.hold_s / self.sample_time)))
        self._state = np.zeros(3, dtype=np.int64)
        self._in = (np.empty(1), np.empty(1, dtype=np.int64))
        self._out = (np.empty(1, dtype=np.bool_), np.empty(1, dtype=np.int64))
        self.reset()

    def reset(self) -> None:
        """Valid, no variable."""
        self._state[:] = (1, 0, -1)

    @property
    def valid(self) -> bool:
        return bool(self._state[0])

    def get_state(self) -> list[int]:
        return [int(v) for v in self._state]

    def set_state(self, state: Sequence[int]) -> None:
        if len(state) != 3:
            raise ValueError(f"`state`: {len(state)} entries, expected 3 (valid, count, variable)")
        self._state[:] = [int(v) for v in state]

    def batch(self, score: np.ndarray, variable_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scores (K,) and variable codes (K,) → ``valid`` (K,) bool and the reported variable
        code (K,) (−1 while valid); continues from the current state."""
        score = np.ascontiguousarray(score, dtype=float).reshape(-1)
        var = np.ascontiguousarray(variable_index, dtype=np.int64).reshape(-1)
        if var.shape != score.shape:
            raise ValueError(f"`variable_index`: shape {var.shape}, `score` has {score.shape}")
        valid = np.empty(score.shape[0], dtype=np.bool_)
        out_var = np.empty(score.shape[0], dtype=np.int64)
        _gate(score, var, self.release, self.hold_samples, self._state, valid, out_var)
        return valid, out_var

    def step(self, score: float, variable_index: int) -> tuple[bool, int]:
        """One sample (the batch kernel on a block of one)."""
        s_in, v_in = self._in
        s_in[0] = score
        v_in[0] = variable_index
        valid, var = self._out
        _gate(s_in, v_in, self.release, self.hold_samples, self._state, valid, var)
        return bool(valid[0]), int(var[0])


# ------------------------------------------------------------------------------------------
# an unmeasured input with a known direction in the fault signals (the DFIM's load)
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def _disturbance(FS, S, T, D, L, direction, alpha, noise_perp, consistency, cone, bound, hold, level,
                 onset, tr_sign, tr_min, tr_bound, tr_hold, v, ep, up, gate, out_level, out_suspended, out_proj):
    """Shared kernel of :meth:`DisturbanceRule.step` and :meth:`DisturbanceRule.batch`.

    ``v`` (p,) the low-passed fault signal; ``ep`` (p,) 1 while channel ``j`` is in a detection
    episode; ``up`` (p,) samples left of channel ``j``'s ERROR after its last exceedance the
    disturbance does not explain (0: none, the ERROR is lowered; a transient channel: 1 while its
    ERROR is on); ``gate`` (p,) samples left of a transient channel's step window."""
    K, p = FS.shape
    for k in range(K):
        a = 0.0
        raw = 0.0
        for j in range(p):
            v[j] += alpha * (FS[k, j] - v[j])
            a += direction[j] * v[j]
            raw += direction[j] * FS[k, j]
        out_proj[k] = a
        # a step of the disturbance: its projection ahead of its own low pass
        step = raw - a
        sus = False
        for j in range(p):
            lv = L[k, j]
            if direction[j] == 0.0 and tr_sign[j] != 0.0:
                # a channel the disturbance reaches only while it changes (the speed at a load
                # step): an exceedance of at most tr_bound x threshold within tr_hold of a step
                # of the expected sign does not start an ERROR; an ERROR that is on stays to
                # the end of the detection episode
                if abs(step) >= tr_min and tr_sign[j] * v[j] * step > 0.0:
                    gate[j] = tr_hold + 1
                if not D[k, j]:
                    up[j] = 0
                elif up[j] == 0 and S[k, j] > onset * T[k, j] and not (gate[j] > 0 and S[k, j] <= tr_bound * T[k, j]):
                    up[j] = 1
                if gate[j] > 0:
                    gate[j] -= 1
                if D[k, j] and up[j] == 0 and lv == 2:
                    lv = 1
                    sus = True
            elif direction[j] == 0.0 or not D[k, j]:
                ep[j] = 0
                up[j] = 0
            else:
                ep[j] = 1
                if S[k, j] > level * T[k, j]:
                    # the disturbance fitted to this channel and to those not under an
                    # unexplained alarm of their own (a faulty sensor says nothing of it)
                    num = 0.0
                    den = 0.0
                    for i in range(p):
                        if direction[i] != 0.0 and (i == j or up[i] == 0):
                            num += direction[i] * v[i]
                            den += direction[i] * direction[i]
                    aj = num / den
                    perp = 0.0
                    for i in range(p):
                        if direction[i] != 0.0 and (i == j or up[i] == 0):
                            e = v[i] - aj * direction[i]
                            perp += e * e
                    explained = aj > 0.0 and aj <= bound and math.sqrt(perp) <= consistency * noise_perp + cone * aj
                    # an unexplained sample starts an ERROR only where it would have started a
                    # detection by itself (above onset × threshold); above level × threshold
                    # it keeps an ERROR that is on
                    if not explained and (up[j] > 0 or S[k, j] > onset * T[k, j]):
                        up[j] = hold + 1
                if up[j] > 0:
                    up[j] -= 1
                if up[j] == 0 and lv == 2:
                    lv = 1
                    sus = True
            out_level[k, j] = lv
        out_suspended[k] = sus


def _transient_section(cfg: Any, direction: np.ndarray, sample_time: float) -> dict:
    """Check a ``disturbance.transient`` section ``{sign, min_step, bound, hold_s}``."""
    if not isinstance(cfg, Mapping):
        raise ValueError(f"`disturbance.transient`: expected a mapping, got {type(cfg).__name__}")
    keys = {"sign", "min_step", "bound", "hold_s"}
    if set(cfg) != keys:
        raise ValueError(f"`disturbance.transient`: unknown key(s) {sorted(set(cfg) - keys)}, "
                         f"missing {sorted(keys - set(cfg))}")
    sign = np.asarray(cfg["sign"], dtype=float).reshape(-1)
    if sign.shape != direction.shape or not np.all(np.isin(sign, (-1.0, 0.0, 1.0))):
        raise ValueError(f"`disturbance.transient.sign` = {sign.tolist()}: expected {direction.size} entries "
                         f"of -1, 0 or 1")
    if np.any((sign != 0) & (direction != 0)):
        raise ValueError("`disturbance.transient.sign`: only channels the direction does not reach (d_j = 0) "
                         "can be gated by the step")
    out = {"sign": [float(x) for x in sign]}
    for key, low in (("min_step", 0.0), ("bound", 0.0), ("hold_s", 0.0)):
        val = cfg[key]
        if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and val >= low):
            raise ValueError(f"`disturbance.transient.{key}` = {val!r}: expected a number >= {low:g}")
        out[key] = float(val)
    if out["bound"] < 1.0:
        raise ValueError(f"`disturbance.transient.bound` = {out['bound']!r}: a fraction of the threshold >= 1")
    return out


class DisturbanceRule:
    """Sensor-fault ERRORs that an unmeasured input explains are reported as outside validity.

    An unmeasured input (the DFIM's load torque) moves the observer's fault signals along a
    fixed direction ``d`` (unit, ``d_j = 0`` on the channels it does not reach), identified on
    fault-free data.  Per sample, with ``v`` the fault signal low-passed with ``tau``:

    * projection ``a = dᵀ v`` (positive: the disturbance beyond the model's operating point)
      and the unexplained part ``e = ‖P (v − a d)‖`` over the channels of ``d``;
    * *explained* when ``0 < a ≤ bound`` and ``e ≤ consistency · noise_perp + cone · a``
      (``noise_perp``: the fault-free standard deviation of ``e``; ``cone``: the direction's
      spread over the disturbance's range, the plant being nonlinear);
    * a detection of a channel ``j`` of ``d`` (latched detection set) is ERROR from a sample
      whose statistic exceeds ``onset_level`` × its threshold while not explained, and stays
      ERROR until ``hold_s`` has passed without an unexplained sample above ``level`` × the
      threshold (or the detection ends; ``level`` and ``hold_s`` are best the latch's
      hysteresis and release time, so that the two agree, ``onset_level`` 1: only a sample
      that would have started a detection by itself starts an ERROR, not the statistic
      between the release level and the threshold during a detection the latch holds from
      an explained exceedance); otherwise its level ERROR is lowered to WARN ("outside model
      validity", variable ``name``).  For that
      test the disturbance is fitted to channel ``j`` and to the channels of ``d`` that have no
      unexplained ERROR of their own (``a_j``, ``e_j`` as above over that subset), so a load
      seen on i_rq during an i_rd sensor fault is still the load's.  ``detected`` and the
      isolation are kept raw;
    * optional ``transient`` part, for channels with ``d_j = 0`` that the disturbance moves
      only while it changes (the DFIM's speed at a load step): with ``step = dᵀ FS − a`` (the
      projection of the unfiltered fault signal ahead of its low pass), a sample with
      ``|step| ≥ min_step`` and ``sign_j · v_j · step > 0`` opens a window of ``hold_s``; an
      exceedance (``onset_level`` × threshold) of at most ``bound`` × the threshold inside the
      window does not start an ERROR (WARN, as above); any other exceedance does, and the
      ERROR then lasts to the end of the detection.

    Cost, by construction: a sensor fault of a channel of ``d`` whose fault-signal vector lies
    along ``+d`` (within ``consistency · noise_perp``) and below ``bound`` is indistinguishable
    from the disturbance and raises WARN, not ERROR: with ``c_j = √(1 − d_j²) − cone·|d_j|``, a
    fault ``f`` on channel ``j`` of the sign that makes ``a > 0`` is explained up to
    ``|f| = consistency · noise_perp / c_j`` (every size below ``bound/|d_j|`` if ``c_j ≤ 0``;
    docs/validity.md).

    Parameters
    ----------
    direction : sequence of float
        ``d`` (p,), normalised here; at least one non-zero entry.
    sample_time, tau : float
        Sample time and low-pass time constant (s, > 0).
    noise_perp, consistency, bound : float
        Positive.
    cone : float
        ≥ 0 (default 0).
    hold_s : float
        ERROR hold after the last unexplained exceedance (s, ≥ 0; default 1.5).
    level : float
        Exceedance level as a fraction of the threshold, in (0, 1] (default 1): unexplained
        samples above it keep an ERROR.
    onset_level : float
        Fraction of the threshold (≥ ``level``, default 1) above which an unexplained sample
        starts an ERROR.
    transient : mapping, optional
        ``{sign, min_step, bound, hold_s}``: ``sign`` (p,) of −1/0/1, non-zero only where
        ``d_j = 0``; ``min_step`` ≥ 0 (fault-signal units); ``bound`` ≥ 1 (fraction of the
        threshold); ``hold_s`` ≥ 0 (s).  None (default): those channels are never changed.
    name : str
        Variable reported as having left the model's validity.

    Raises
    ------
    ValueError
        Naming the bad argument.
    """

    def __init__(self, direction, sample_time: float, tau: float, noise_perp: float, consistency: float,
                 bound: float, name: str = "disturbance", cone: float = 0.0, hold_s: float = 1.5,
                 level: float = 1.0, onset_level: float = 1.0, transient: Mapping[str, Any] | None = None):
        d = np.asarray(direction, dtype=float).reshape(-1)
        if d.size == 0 or not np.all(np.isfinite(d)) or not np.any(d != 0):
            raise ValueError(f"`disturbance.direction` = {d.tolist()}: expected finite numbers, not all zero")
        for nm, val in (("sample_time", sample_time), ("disturbance.tau", tau),
                        ("disturbance.noise_perp", noise_perp), ("disturbance.consistency", consistency),
                        ("disturbance.bound", bound)):
            if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"`{nm}` = {val!r}: expected a positive number")
        if isinstance(cone, bool) or not (isinstance(cone, (int, float)) and math.isfinite(cone) and cone >= 0):
            raise ValueError(f"`disturbance.cone` = {cone!r}: expected a number >= 0")
        self.cone = float(cone)
        if isinstance(hold_s, bool) or not (isinstance(hold_s, (int, float)) and math.isfinite(hold_s) and hold_s >= 0):
            raise ValueError(f"`disturbance.hold_s` = {hold_s!r}: expected seconds >= 0")
        self.hold_s = float(hold_s)
        self.hold_n = int(round(self.hold_s / float(sample_time)))
        if isinstance(level, bool) or not (isinstance(level, (int, float)) and 0 < level <= 1):
            raise ValueError(f"`disturbance.level` = {level!r}: expected a fraction of the threshold in (0, 1]")
        self.level = float(level)
        if isinstance(onset_level, bool) or not (isinstance(onset_level, (int, float)) and math.isfinite(onset_level)
                                                 and onset_level >= self.level):
            raise ValueError(f"`disturbance.onset_level` = {onset_level!r}: expected a fraction of the threshold "
                             f">= `level` ({self.level})")
        self.onset_level = float(onset_level)
        self.direction = d / np.linalg.norm(d)
        self.p = d.size
        self.sample_time, self.tau = float(sample_time), float(tau)
        self.alpha = self.sample_time / (self.tau + self.sample_time)
        self.noise_perp, self.consistency, self.bound = float(noise_perp), float(consistency), float(bound)
        self.name = str(name)
        self.transient = None if transient is None else _transient_section(transient, self.direction,
                                                                             self.sample_time)
        tr = self.transient or {"sign": [0.0] * self.p, "min_step": math.inf, "bound": 0.0, "hold_s": 0.0}
        self._tr_sign = np.asarray(tr["sign"], dtype=float)
        self._tr_min, self._tr_bound = float(tr["min_step"]), float(tr["bound"])
        self._tr_hold = int(round(float(tr["hold_s"]) / self.sample_time))
        self._v = np.zeros(self.p)
        self._ep = np.zeros(self.p, dtype=np.int64)
        self._up = np.zeros(self.p, dtype=np.int64)
        self._gate = np.zeros(self.p, dtype=np.int64)

    def reset(self) -> None:
        self._v[:] = 0.0
        self._ep[:] = 0
        self._up[:] = 0
        self._gate[:] = 0

    def get_state(self) -> dict:
        return {"v": self._v.tolist(), "episode": self._ep.tolist(), "unexplained": self._up.tolist(),
                "step_window": self._gate.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        self._v[:] = np.asarray(state["v"], dtype=float).reshape(self.p)
        self._ep[:] = np.asarray(state["episode"], dtype=np.int64).reshape(self.p)
        self._up[:] = np.asarray(state["unexplained"], dtype=np.int64).reshape(self.p)
        self._gate[:] = np.asarray(state.get("step_window", [0] * self.p), dtype=np.int64).reshape(self.p)

    def batch(self, fault_signal, statistic, threshold, detected, level):
        """Arrays (K, p) → ``(level (K, p), suspended (K,) bool, projection a (K,))``;
        continues from the current state."""
        FS = np.ascontiguousarray(fault_signal, dtype=float)
        if FS.ndim != 2 or FS.shape[1] != self.p:
            raise ValueError(f"`fault_signal`: shape {FS.shape}, expected (K, {self.p})")
        S = np.ascontiguousarray(statistic, dtype=float).reshape(FS.shape)
        T = np.ascontiguousarray(threshold, dtype=float).reshape(FS.shape)
        D = np.ascontiguousarray(detected, dtype=np.bool_).reshape(FS.shape)
        L = np.ascontiguousarray(level).reshape(FS.shape)
        out_level = np.empty_like(L)
        sus = np.empty(FS.shape[0], dtype=np.bool_)
        proj = np.empty(FS.shape[0])
        _disturbance(FS, S, T, D, L, self.direction, self.alpha, self.noise_perp, self.consistency, self.cone,
                     self.bound, self.hold_n, self.level, self.onset_level, self._tr_sign, self._tr_min,
                     self._tr_bound, self._tr_hold, self._v, self._ep, self._up, self._gate, out_level, sus, proj)
        return out_level, sus, proj

    def step(self, fault_signal, statistic, threshold, detected, level):
        """One sample (the batch kernel on a block of one): ``(level (p,), suspended, a)``."""
        lv, sus, proj = self.batch(np.reshape(fault_signal, (1, -1)), np.reshape(statistic, (1, -1)),
                                   np.reshape(threshold, (1, -1)), np.reshape(detected, (1, -1)),
                                   np.reshape(level, (1, -1)))
        return lv[0], bool(sus[0]), float(proj[0])

    def to_config(self) -> dict:
        return {"name": self.name, "direction": self.direction.tolist(), "tau": self.tau,
                "noise_perp": self.noise_perp, "consistency": self.consistency, "cone": self.cone, "bound": self.bound,
                "hold_s": self.hold_s, "level": self.level, "onset_level": self.onset_level,
                **({} if self.transient is None else {"transient": dict(self.transient)})}

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], sample_time: float) -> "DisturbanceRule":
        """From a ``validity.disturbance`` section: ``{name, direction, tau, noise_perp,
        consistency, cone, bound, hold_s, level, onset_level}`` (``name``, ``cone``, ``hold_s``,
        ``level``, ``onset_level`` optional)."""
        if not isinstance(cfg, Mapping):
            raise ValueError(f"`disturbance`: expected a mapping, got {type(cfg).__name__}")
        keys = {"name", "direction", "tau", "noise_perp", "consistency", "cone", "bound", "hold_s", "level",
                "onset_level", "transient"}
        unknown = set(cfg) - keys
        missing = keys - {"name", "cone", "hold_s", "level", "onset_level", "transient"} - set(cfg)
        if unknown or missing:
            raise ValueError(f"`disturbance`: unknown key(s) {sorted(unknown)}, missing {sorted(missing)}")
        return cls(cfg["direction"], sample_time, cfg["tau"], cfg["noise_perp"], cfg["consistency"], cfg["bound"],
                   cfg.get("name", "disturbance"), cfg.get("cone", 0.0), cfg.get("hold_s", 1.5),
                   cfg.get("level", 1.0), cfg.get("onset_level", 1.0), cfg.get("transient"))


# ------------------------------------------------------------------------------------------
# the monitor's use of both: one object, the same rule in step and batch
# ------------------------------------------------------------------------------------------
# the status messages of the two conditions (for the diagnostics of a node)
OUTSIDE_MESSAGE = "outside model validity"
IMPLAUSIBLE_MESSAGE = "implausible measurement"


class ValidityGuard:
    """What :class:`~fdi_monitor.monitor.FaultMonitor` does with an envelope and a
    plausibility check, per sample and per record alike.

    Before the observer: the :class:`~fdi_monitor.plausibility.PlausibilityCheck` replaces
    rejected channels by their last accepted value; the envelope assesses the sample the
    observer will see.  After the evaluation:

    * while the :class:`ValidityGate` says *not valid* (outside, or inside for less than
      ``hold_s``), every channel's level ERROR (2) is lowered to WARN (1): a sensor-fault
      alarm there is not trusted, the condition is reported instead ("outside model
      validity", with score and variable).  ``detected`` (and the isolation derived from it)
      is kept raw.  Except a detection that was already ERROR inside validity: it keeps
      ERROR while the latched detection lasts, through the excursion (one fault, one ERROR
      episode; ``valid`` False still reports the excursion, the status says
      "outside model validity; …" at ERROR);
    * any other detection that was on while not valid stays WARN once the plant is valid again, until
      its statistic exceeds its threshold (or the detection ends): a latch holding a
      detection across the excursion does not raise a second ERROR by itself, only a sample
      that would have started a detection does (the load rule's onset, :class:`DisturbanceRule`;
      docs/detection.md §1);
    * an output channel whose range violation has persisted is detected, ERROR, whatever
      the validity ("implausible measurement": the sensor is faulty), and the isolation is
      recomputed from the detections.

    Parameters
    ----------
    envelope : OperatingEnvelope or None
    gate : ValidityGate or None
        Required with ``envelope``.
    plausibility : PlausibilityCheck or None
    n_channels : int
        Evaluated channels; implausible output ``j`` is evaluated channel ``j`` (only when
        the monitor evaluates one channel per output, as both shipped monitors do).
    disturbance : DisturbanceRule or None
        ERRORs an unmeasured input explains are lowered to WARN (after the envelope's rule,
        before the plausibility's); while it lowers one the monitor is *not valid*, with
        ``validity_variable`` the rule's name and ``validity_score = a / bound``.
    """

    def __init__(self, envelope: OperatingEnvelope | None, gate: ValidityGate | None,
                 plausibility: Any = None, n_channels: int = 0, disturbance: DisturbanceRule | None = None):
        if envelope is not None and gate is None:
            raise ValueError("`gate`: required with an envelope")
        if disturbance is not None and disturbance.p != int(n_channels):
            raise ValueError(f"`disturbance.direction`: {disturbance.p} entries, the monitor evaluates "
                             f"{n_channels} channels")
        self.envelope, self.gate, self.plausibility = envelope, gate, plausibility
        self.disturbance = disturbance
        self.n_channels = int(n_channels)
        self._map_faulty = plausibility is not None and plausibility.p == self.n_channels
        # per channel: 1 while a detection that was on outside validity has not exceeded its
        # threshold since, 2 while a detection published ERROR inside validity lasts
        # (carried through excursions; see _resume)
        self._held = np.zeros(self.n_channels, dtype=np.int8)

    def reset(self) -> None:
        self._held[:] = 0
        if self.gate is not None:
            self.gate.reset()
        if self.plausibility is not None:
            self.plausibility.reset()
        if self.disturbance is not None:
            self.disturbance.reset()

    def get_state(self) -> dict:
        return {"gate": None if self.gate is None else self.gate.get_state(),
                "plausibility": None if self.plausibility is None else self.plausibility.get_state(),
                "disturbance": None if self.disturbance is None else self.disturbance.get_state(),
                "held": self._held.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        # a state saved before the hold existed restarts it clear
        held = state.get("held")
        self._held[:] = 0 if held is None else np.array(held, dtype=np.int8).reshape(self._held.shape)
        if self.gate is not None:
            self.gate.set_state(state["gate"])
        if self.plausibility is not None:
            self.plausibility.set_state(state["plausibility"])
        if self.disturbance is not None and state.get("disturbance") is not None:
            self.disturbance.set_state(state["disturbance"])

    # -- step ----------------------------------------------------------------------------
    def step_input(self, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        """``(u, y)`` → the sample to observe and a token for :meth:`step_output`."""
        detail, faulty = "", ()
        if self.plausibility is not None:
            u, y, detail, faulty = self.plausibility.filter(u, y)
        valid, score, var = True, 0.0, None
        if self.envelope is not None:
            score, code, _ = self.envelope.assess_row(u, y)
            valid, code = self.gate.step(score, code)
            var = None if code < 0 else self.envelope.labels[code]
        return u, y, (valid, score, var, detail, faulty)

    def step_output(self, ms: Any, token: tuple, isolator: Any) -> Any:
        """Apply the rule to a :class:`~fdi_monitor.monitor.MonitorStep` (in place) and return it."""
        valid, score, var, detail, faulty = token
        ms.valid, ms.validity_score, ms.validity_variable = valid, score, var
        ms.plausible, ms.implausible_detail = not detail, detail
        if self.envelope is not None:
            L = np.array(ms.level, dtype=np.int8).reshape(1, -1)
            _resume(np.array([valid]), np.asarray(ms.evaluation, dtype=float).reshape(1, -1),
                    np.asarray(ms.threshold, dtype=float).reshape(1, -1),
                    np.asarray(ms.detected, dtype=np.bool_).reshape(1, -1), L, self._held)
            ms.level = L[0].astype(np.asarray(ms.level).dtype)
        if self.disturbance is not None:
            lv, suspended, proj = self.disturbance.step(ms.fault_signal, ms.evaluation, ms.threshold, ms.detected,
                                                        ms.level)
            ms.level = lv
            if suspended:
                ms.valid, ms.validity_variable = False, self.disturbance.name
                ms.validity_score = max(ms.validity_score, proj / self.disturbance.bound)
        if faulty and self._map_faulty:
            ms.implausible_channels = list(faulty)
            det = np.array(ms.detected, dtype=bool)
            det[list(faulty)] = True
            lv = np.array(ms.level)
            lv[list(faulty)] = 2
            ms.detected, ms.level = det, lv
            iso = isolator.explain(det)
            ms.isolated, ms.candidates, ms.unexplained = iso["isolated"], iso["candidates"], iso["unexplained"]
        return ms

    # -- batch ---------------------------------------------------------------------------
    def batch_input(self, U: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
        """:meth:`step_input` for a record: ``U`` (K, m), ``Y`` (K, p)."""
        K = Y.shape[0]
        info: dict[str, Any] = {"detail": np.full(K, "", dtype=object),
                                "faulty": np.zeros((K, self.n_channels), dtype=bool)}
        if self.plausibility is not None:
            pb = self.plausibility.batch(U, Y)
            U, Y = pb.u, pb.y
            info["detail"] = pb.detail
            if self._map_faulty:
                info["faulty"] = pb.faulty
        if self.envelope is not None:
            a = self.envelope.assess_batch(U, Y)
            valid, code = self.gate.batch(a.score, a.variable_index)
            names = np.array(list(a.labels) + [None], dtype=object)
            info.update(valid=valid, score=a.score, variable=names[code])
        else:
            info.update(valid=np.ones(K, dtype=bool), score=np.zeros(K),
                        variable=np.full(K, None, dtype=object))
        return U, Y, info

    def batch_output(self, mb: Any, info: Mapping[str, Any], isolator: Any) -> Any:
        """Apply the rule to a :class:`~fdi_monitor.monitor.MonitorBatch` (in place)."""
        valid = info["valid"]
        mb.valid, mb.validity_score, mb.validity_variable = valid, info["score"], info["variable"]
        mb.implausible_detail = info["detail"]
        mb.plausible = mb.implausible_detail == ""
        L = np.array(mb.level, dtype=mb.level.dtype)
        if self.envelope is not None:
            L8 = L.astype(np.int8)
            _resume(np.asarray(valid, dtype=np.bool_), np.ascontiguousarray(mb.evaluation, dtype=float),
                    np.ascontiguousarray(mb.threshold, dtype=float),
                    np.ascontiguousarray(mb.detected, dtype=np.bool_), L8, self._held)
            L = L8.astype(mb.level.dtype)
        if self.disturbance is not None:
            L, suspended, proj = self.disturbance.batch(mb.fault_signal, mb.evaluation, mb.threshold, mb.detected, L)
            if suspended.any():
                mb.valid = valid = valid & ~suspended
                var = np.array(mb.validity_variable, dtype=object)
                var[suspended] = self.disturbance.name
                mb.validity_variable = var
                mb.validity_score = np.where(suspended, np.maximum(info["score"], proj / self.disturbance.bound),
                                             info["score"])
        F = info["faulty"]
        mb.implausible_channels = F
        if F.any():
            D = np.asarray(mb.detected, dtype=bool) | F
            L = np.where(F, 2, L).astype(L.dtype)
            iso = isolator.batch(D)
            mb.detected, mb.isolated, mb.candidates, mb.unexplained = (D, iso["isolated"], iso["candidates"],
                                                                       iso["unexplained"])
        mb.level = L
        return mb


def guard_from_config(cfg: Mapping[str, Any] | None, observer: Any, base_dir: Any, n_channels: int,
                      error: type[Exception] = ValueError) -> ValidityGuard | None:
    """The :class:`ValidityGuard` of a monitor file's ``validity`` section (None if absent).

    ``{envelope: from_model | <model or envelope file> | null, margin: 0.1, hold_s: 1.0,
    release: 0.9, plausibility: {span_factor: 10, rate_factor: 10, persist: 20,
    channels: {<name>: {range: [lo, hi], max_rate: r}}} | null, disturbance: {name, direction,
    tau, noise_perp, consistency, cone, bound, hold_s, level} | null}`` (:class:`DisturbanceRule`).  ``from_model`` reads the
    ``envelope`` section of the observer's model; a path (relative to ``base_dir``) a YAML file
    that is a model file with such a section or an envelope section itself.  The plausibility
    limits come from the same envelope's data (docs/validity.md)."""
    if cfg is None:
        return None
    if not isinstance(cfg, Mapping):
        raise error(f"`validity`: expected a mapping, got {type(cfg).__name__}")
    unknown = set(cfg) - {"envelope", "margin", "hold_s", "release", "plausibility", "disturbance"}
    if unknown:
        raise error(f"`validity`: unknown key(s) {sorted(unknown)}")
    src = cfg.get("envelope", "from_model")
    model = getattr(observer, "model", None)
    if src is None:
        section = None
    elif src == "from_model":
        section = getattr(model, "envelope", None)
        if section is None:
            raise error("`validity.envelope` = from_model: the observer's model has no `envelope` section "
                        "(identify it again, or backfill the section: docs/validity.md)")
    else:
        from pathlib import Path

        from fdi_monitor.yamlsafe import ConfigFileError, safe_load_yaml

        path = Path(base_dir) / str(src)
        try:
            doc = safe_load_yaml(path, "`validity.envelope` file")
        except ConfigFileError as exc:
            raise error(str(exc)) from None
        section = doc.get("envelope", doc) if isinstance(doc, Mapping) else doc
    try:
        env = None if section is None else OperatingEnvelope.from_dict(section)
        if env is not None and "margin" in cfg:
            env = env.with_margin(float(cfg["margin"]))
        ts = float(observer.sample_time)
        gate = None if env is None else ValidityGate(ts, float(cfg.get("hold_s", 1.0)),
                                                     float(cfg.get("release", 0.9)))
        plaus = _plausibility_from_config(cfg.get("plausibility", {}), env, model, ts)
        dist = None if cfg.get("disturbance") is None else DisturbanceRule.from_config(cfg["disturbance"], ts)
        return ValidityGuard(env, gate, plaus, n_channels, dist)
    except (EnvelopeError, ValueError, TypeError) as exc:
        raise error(f"`validity`: {exc}") from None


def _plausibility_from_config(cfg: Any, env: OperatingEnvelope | None, model: Any, sample_time: float):
    from fdi_monitor.plausibility import PlausibilityCheck

    if cfg is None or cfg is False:
        return None
    if not isinstance(cfg, Mapping):
        raise ValueError(f"`plausibility`: expected a mapping or null, got {type(cfg).__name__}")
    unknown = set(cfg) - {"span_factor", "rate_factor", "persist", "channels"}
    if unknown:
        raise ValueError(f"`plausibility`: unknown key(s) {sorted(unknown)}")
    in_names = tuple(getattr(model, "input_names", ()) or ())
    out_names = tuple(getattr(model, "output_names", ()) or ())
    if not out_names:
        raise ValueError("`plausibility`: the observer's model names no outputs")
    names = in_names + out_names
    span_factor = float(cfg.get("span_factor", 10.0))
    rate_factor = float(cfg.get("rate_factor", 10.0))
    if not span_factor >= 1 or not rate_factor >= 1:
        raise ValueError("`plausibility.span_factor`, `rate_factor`: must be >= 1")
    low = np.full(len(names), -np.inf)
    high = np.full(len(names), np.inf)
    rate = np.full(len(names), np.inf)
    if env is not None:
        for k, s in enumerate(env.signals):
            j = int(s[1:]) + (len(in_names) if s[0] == "y" else 0)
            if j >= len(names):
                continue
            mid, span = env._mid[k], env._span[k]
            low[j], high[j] = mid - 0.5 * span_factor * span, mid + 0.5 * span_factor * span
            if env.max_step is not None:
                rate[j] = rate_factor * max(env.max_step[k], 1e-9 * span) / sample_time
    check = PlausibilityCheck(in_names, out_names, low, high, rate, sample_time, int(cfg.get("persist", 20)))
    return check.with_overrides(cfg["channels"]) if cfg.get("channels") else check
