"""FaultMonitor: observer → residual evaluation → isolation, one object.

``FaultMonitor(observer, evaluator, isolator)`` runs any observer that follows the streaming
protocol of :mod:`fdi_monitor.observers`, evaluates one of its outputs (``fault_signal`` by
default; ``residual`` or ``f_hat`` on request) with a
:class:`~fdi_monitor.evaluation.ResidualEvaluator`, and maps the per-channel detections to
fault indices with a :class:`~fdi_monitor.evaluation.SignatureIsolator`.

Besides the detection source, the monitor reports a *fault estimate* (``fault_estimate``):
the observer's ``fault_signal`` through an optional signed low pass
(:class:`~fdi_monitor.evaluation.FaultEstimateFilter`, section ``estimate``).  Without that
section ``fault_estimate`` is ``fault_signal``.  The evaluation never reads it: smoothing the
reported estimate does not change the detections.

``step(t, u, y)`` and ``run_batch(t, U, Y)`` give the same numbers: the observer guarantees
it for its part (its own contract) and every evaluation stage and the estimate filter run the
same kernel in both paths.

Monitor file (YAML, relative paths relative to the file)::

    format: fdi_monitor/monitor
    format_version: 1
    channels: [speed, i_rd, i_rq]
    observer: {kind: pi_multiobserver, model: dfim_multimodel.yaml, gains: dfim_gains.yaml}
    evaluation: {source: fault_signal, signal: lowpass, tau: 1.0, thresholds: [..],
                 adaptive: {gain: [..], inputs: [0], smooth_tau: .., decay_tau: ..},
                 persistence: {k: 1, n: 1}, hysteresis: 1.0, latch: false, warn_ratio: 0.8}
    isolation: {signature: [[1,0,0],[0,1,0],[0,0,1]], mode: strong}
    estimate: {lowpass_tau: [0.2, 0.2, 0.1]}   # optional: reported fault estimate (s), or
                                                # {kind: jump, ...} (docs/detection.md §3)
    validity: {envelope: from_model, margin: 0.3, hold_s: 1.0}   # optional: docs/validity.md

See docs/seed000.md for every key.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fdi_monitor.evaluation import FaultEstimateFilter, ResidualEvaluator, SignatureIsolator
from fdi_monitor.evaluation.estimate import ESTIMATE_TYPES, estimate_from_config
from fdi_monitor.plaindata import check_header

__all__ = ["FaultMonitor", "MonitorStep", "MonitorBatch", "load_monitor",
           "monitor_from_config", "MonitorFileError", "FORMAT", "FORMAT_VERSION", "SOURCES"]

FORMAT = "fdi_monitor/monitor"
FORMAT_VERSION = 1
SOURCES = ("fault_signal", "residual", "f_hat")
_OBS_FIELDS = ("x_hat", "y_hat", "f_hat", "residual", "fault_signal", "validities")


class MonitorFileError(ValueError):
    """A monitor file is malformed (the message names the key and what was expected)."""


@dataclass(slots=True)
class MonitorStep:
    """One monitored sample: the observer's fields plus the evaluation.

    ``fault_estimate`` is the reported fault estimate (``fault_signal`` through the monitor's
    estimate filter, or ``fault_signal`` itself without one; same shape).
    ``evaluation`` (test statistic), ``threshold``, ``detected`` (bool) and ``level``
    (0 OK / 1 WARN / 2 ERROR) are per evaluated channel; ``isolated`` lists fault indices,
    ``candidates`` the ambiguous ones, ``unexplained`` flags a pattern no fault explains.
    """

    t: float
    x_hat: np.ndarray
    y_hat: np.ndarray
    f_hat: np.ndarray
    residual: np.ndarray
    fault_signal: np.ndarray
    fault_estimate: np.ndarray
    validities: np.ndarray
    evaluation: np.ndarray
    threshold: np.ndarray
    detected: np.ndarray
    level: np.ndarray
    isolated: list[int] = field(default_factory=list)
    candidates: list[int] = field(default_factory=list)
    unexplained: bool = False
    # validity (monitor file section ``validity``, docs/validity.md): ``valid`` False while
    # outside the model's envelope or in its release hold (levels ERROR lowered to WARN then,
    # ``detected`` raw); ``validity_score`` (1 = edge); ``validity_variable`` the one that left
    valid: bool = True
    validity_score: float = 0.0
    validity_variable: str | None = None
    plausible: bool = True
    implausible_detail: str = ""
    implausible_channels: list[int] = field(default_factory=list)
    # noise-adaptive threshold (evaluation key ``noise_adaptive``, docs/speed_channel.md): the
    # fault signal's noise level / its calibrated level per channel (NaN where not adapted),
    # and which channels are above the margin (threshold raised, level at least WARN)
    noise_ratio: np.ndarray | None = None
    noise_high: np.ndarray | None = None


@dataclass
class MonitorBatch:
    """Fields of :class:`MonitorStep` stacked on axis 0; ``isolated`` and ``candidates``
    are (K, l) booleans here, ``unexplained`` (K,)."""

    t: np.ndarray
    x_hat: np.ndarray
    y_hat: np.ndarray
    f_hat: np.ndarray
    residual: np.ndarray
    fault_signal: np.ndarray
    fault_estimate: np.ndarray
    validities: np.ndarray
    evaluation: np.ndarray
    threshold: np.ndarray
    detected: np.ndarray
    level: np.ndarray
    isolated: np.ndarray
    candidates: np.ndarray
    unexplained: np.ndarray
    # validity fields of MonitorStep stacked (None without a ``validity`` section);
    # ``implausible_channels`` is (K, p) bool here
    valid: np.ndarray | None = None
    validity_score: np.ndarray | None = None
    validity_variable: np.ndarray | None = None
    plausible: np.ndarray | None = None
    implausible_detail: np.ndarray | None = None
    implausible_channels: np.ndarray | None = None
    noise_ratio: np.ndarray | None = None   # (K, p), see MonitorStep
    noise_high: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getitem__(self, k: int) -> MonitorStep:
        v = self.validities[k] if self.validities.size else np.zeros(0)
        ms = MonitorStep(float(self.t[k]), self.x_hat[k], self.y_hat[k], self.f_hat[k],
                         self.residual[k], self.fault_signal[k], self.fault_estimate[k], v,
                         self.evaluation[k],
                         self.threshold[k], self.detected[k], self.level[k],
                         np.flatnonzero(self.isolated[k]).tolist(),
                         np.flatnonzero(self.candidates[k]).tolist(), bool(self.unexplained[k]))
        if self.valid is not None:
            ms.valid, ms.validity_score = bool(self.valid[k]), float(self.validity_score[k])
            ms.validity_variable, ms.plausible = self.validity_variable[k], bool(self.plausible[k])
            ms.implausible_detail = str(self.implausible_detail[k])
            ms.implausible_channels = np.flatnonzero(self.implausible_channels[k]).tolist()
        if self.noise_ratio is not None:
            ms.noise_ratio, ms.noise_high = self.noise_ratio[k], self.noise_high[k]
        return ms

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class FaultMonitor:
    """Observer + evaluator + isolator.

    Parameters
    ----------
    observer
        Any object with the observer protocol (``step``, ``run_batch``, ``reset``,
        ``get_state``/``set_state``, ``sample_time``, ``fault_names``).
    evaluator : ResidualEvaluator
        Its channel count must equal the size of the evaluated observer output.
    isolator : SignatureIsolator, optional
        Default: diagonal signature (each channel isolates its own fault), strong mode.
    source : str
        Observer output to evaluate: ``fault_signal`` (default), ``residual`` or ``f_hat``.
    channels : sequence of str, optional
        Names of the evaluated channels (default: the evaluator's).
    estimate : FaultEstimateFilter, optional
        Filter of the observer's ``fault_signal`` giving the reported ``fault_estimate``
        (the signed ``LPF_τ(M f̂)`` of paper [DFIM], docs/seed000.md); ``None`` (default): ``fault_estimate`` is
        ``fault_signal``.  Its channel count must equal the evaluator's.
    validity : fdi_monitor.envelope.ValidityGuard, optional
        Plausibility check and operating envelope applied to every sample (docs/validity.md).
    """

    def __init__(self, observer: Any, evaluator: ResidualEvaluator,
                 isolator: SignatureIsolator | None = None, source: str = "fault_signal",
                 channels: Sequence[str] | None = None, estimate: FaultEstimateFilter | None = None,
                 validity: Any = None):
        for attr in ("step", "run_batch", "reset", "sample_time"):
            if not hasattr(observer, attr):
                raise TypeError(f"`observer`: {type(observer).__name__} lacks `{attr}` (observer protocol, "
                                f"fdi_monitor.observers)")
        if not isinstance(evaluator, ResidualEvaluator):
            raise TypeError(f"`evaluator`: expected a ResidualEvaluator, got {type(evaluator).__name__}")
        if source not in SOURCES:
            raise ValueError(f"`source` = {source!r}: expected one of {SOURCES}")
        self.observer, self.evaluator, self.source = observer, evaluator, source
        p = evaluator.n_channels
        self.isolator = isolator if isolator is not None else SignatureIsolator.diagonal(p)
        if self.isolator.n_residuals != p:
            raise ValueError(f"`isolator`: signature has {self.isolator.n_residuals} residual rows, the "
                             f"evaluator has {p} channels")
        self.channels = tuple(channels) if channels is not None else evaluator.channels
        if len(self.channels) != p:
            raise ValueError(f"`channels`: {len(self.channels)} names for {p} evaluated channels")
        if estimate is not None:
            if not isinstance(estimate, ESTIMATE_TYPES):
                raise TypeError(f"`estimate`: expected a FaultEstimateFilter, a JumpTrackingEstimate or None, "
                                f"got {type(estimate).__name__}")
            if estimate.n_channels != p:
                raise ValueError(f"`estimate`: {estimate.n_channels} channels, the evaluator has {p}")
        self.estimate = estimate
        self.sample_time = float(observer.sample_time)
        if estimate is not None and estimate.sample_time != self.sample_time:
            raise ValueError(f"`estimate`: sample time {estimate.sample_time} s, the observer's is "
                             f"{self.sample_time} s")
        self.fault_names = self.isolator.fault_names
        self.validity = validity

    # -- state -------------------------------------------------------------------------
    def reset(self, u0=None, y0=None) -> None:
        """Reset the observer (warm start from ``u0``, ``y0`` if given), the evaluation and the
        fault-estimate filter (zero state, like the evaluation low pass)."""
        self.observer.reset(u0, y0)
        self.evaluator.reset()
        if self.estimate is not None:
            self.estimate.reset()
        if self.validity is not None:
            self.validity.reset()

    def reset_latches(self, channel: int | None = None) -> None:
        self.evaluator.reset_latches(channel)

    def get_state(self) -> dict:
        state = {"observer": self.observer.get_state(), "evaluator": self.evaluator.get_state()}
        if self.estimate is not None:
            state["estimate"] = self.estimate.get_state()
        if self.validity is not None:
            state["validity"] = self.validity.get_state()
        return state

    def set_state(self, state: Mapping[str, Any]) -> None:
        if self.estimate is not None and "estimate" not in state:
            raise ValueError("`state`: no `estimate` entry, but this monitor has a fault-estimate filter")
        self.observer.set_state(state["observer"])
        self.evaluator.set_state(state["evaluator"])
        if self.estimate is not None:
            self.estimate.set_state(state["estimate"])
        if self.validity is not None and "validity" in state:
            self.validity.set_state(state["validity"])

    # -- processing ----------------------------------------------------------------------
    def _signal(self, obs) -> np.ndarray:
        x = np.asarray(getattr(obs, self.source), dtype=float)
        if x.shape[-1] != self.evaluator.n_channels:
            raise ValueError(f"observer `{self.source}` has {x.shape[-1]} channels, the evaluator "
                             f"{self.evaluator.n_channels}")
        return x

    def step(self, t: float, u: np.ndarray, y: np.ndarray) -> MonitorStep:
        """One sample: observer step, evaluation of its ``source`` output, isolation.

        Parameters
        ----------
        t : float
            Stamp of the sample (s); carried into the result, not used by the recursions.
        u, y : array_like
            Input (m,) and measured output (p_y,) in model units.

        Returns
        -------
        MonitorStep

        Notes
        -----
        Per sample: ``obs = observer.step(u, y)``; ``(s, τ, d, level, pattern) =
        evaluator.step_pattern(obs.<source>, u)``; ``fault_estimate = estimate.step(
        obs.fault_signal, obs.residual, d)`` (the low pass uses the fault signal only, the jump-tracking
        estimate also the residual and the detections); ``isolator.lookup(pattern)``.  :meth:`run_batch`
        runs the same kernels over a block and gives the same numbers.
        """
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        y = np.ascontiguousarray(y, dtype=float).reshape(-1)
        guard = self.validity
        if guard is not None:
            u, y, token = guard.step_input(u, y)
        obs = self.observer.step(u, y)
        s, thr, d, lv, pattern = self.evaluator.step_pattern(self._signal(obs), u)
        fs = np.asarray(obs.fault_signal)
        fe = fs if self.estimate is None else self.estimate.step(fs, obs.residual, d)
        isolated, candidates, unexplained = self.isolator.lookup(int(pattern))
        ms = MonitorStep(float(t), np.asarray(obs.x_hat), np.asarray(obs.y_hat), np.asarray(obs.f_hat),
                         np.asarray(obs.residual), fs, fe, np.asarray(obs.validities),
                         s, thr, d, lv, isolated, candidates, unexplained)
        if self.evaluator.noise is not None:
            ms.noise_ratio = self.evaluator.noise_ratio[0]
            ms.noise_high = ms.noise_ratio > self.evaluator.noise.margin
        return ms if guard is None else guard.step_output(ms, token, self.isolator)

    def run_batch(self, t: np.ndarray, U: np.ndarray, Y: np.ndarray) -> MonitorBatch:
        """A whole record: ``t`` (K,), ``U`` (K, m), ``Y`` (K, p); continues from the
        current state (call :meth:`reset` first for a fresh run)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        U = np.asarray(U, dtype=float)
        U = U.reshape(t.size, -1)
        Y = np.asarray(Y, dtype=float).reshape(t.size, -1)
        guard = self.validity
        if guard is not None:
            U, Y, info = guard.batch_input(U, Y)
        obs = self.observer.run_batch(U, Y)
        S, T, D, L, P = self.evaluator.batch_pattern(self._signal(obs), U)
        x_hat, y_hat, f_hat, residual, fs, validities = (np.asarray(getattr(obs, f)) for f in _OBS_FIELDS)
        fe = fs if self.estimate is None else self.estimate.batch(fs, residual, D)
        isolated, candidates, unexplained = self.isolator.lookup_batch(P)
        mb = MonitorBatch(t, x_hat, y_hat, f_hat, residual, fs, fe, validities, S, T, D, L,
                          isolated, candidates, unexplained)
        if self.evaluator.noise is not None:
            mb.noise_ratio = self.evaluator.noise_ratio
            mb.noise_high = mb.noise_ratio > self.evaluator.noise.margin
        return mb if guard is None else guard.batch_output(mb, info, self.isolator)

    def to_config(self) -> dict:
        """The ``channels``/``evaluation``/``isolation`` sections, and ``estimate`` if the
        monitor has a fault-estimate filter (the observer section is the caller's: it refers
        to files)."""
        cfg = {"channels": list(self.channels),
               "evaluation": {"source": self.source, **self.evaluator.to_config()},
               "isolation": self.isolator.to_config()}
        if self.estimate is not None:
            cfg["estimate"] = self.estimate.to_config()
        return cfg


# The keys each section may hold (a misspelt key must not silently fall back to a default).
_TOP_KEYS = ("format", "format_version", "channels", "observer", "evaluation", "isolation",
             "estimate", "validity", "provenance")
_EVALUATION_KEYS = ("source", "signal", "tau", "window", "window_s", "alpha", "beta", "gamma",
                    "cusum", "drift", "bias", "scale", "prefilter_tau", "thresholds", "adaptive", "noise_adaptive", "hysteresis", "latch",
                    "persistence", "release_after_s", "warn_ratio")
_ISOLATION_KEYS = ("signature", "mode", "nearest")


def _reject_unknown_keys(section: Mapping[str, Any], name: str | None, known: tuple[str, ...]) -> None:
    """Raise :class:`MonitorFileError` naming a key of ``section`` that is not in ``known``."""
    unknown = [k for k in section if k not in known]
    if unknown:
        where = f"section `{name}`" if name else "top level"
        raise MonitorFileError(f"unknown key(s) {', '.join(repr(k) for k in unknown)} at the {where}; "
                               f"known keys: {', '.join(known)}")


def monitor_from_config(cfg: Mapping[str, Any], base_dir: str | Path = ".", observer: Any = None) -> FaultMonitor:
    """Build a :class:`FaultMonitor` from a monitor mapping (see module docstring).

    The optional ``estimate`` section (``{lowpass_tau: τ | [τ_1, …]}``, seconds, or ``{kind:
    jump, ...}``, :func:`~fdi_monitor.evaluation.estimate.estimate_from_config`) adds the
    reported fault estimate; absent or ``null``: ``fault_estimate`` = ``fault_signal``.

    ``observer`` overrides the ``observer`` section (e.g. to wrap an existing object)."""
    check_header(cfg, "monitor file", FORMAT, FORMAT_VERSION, (), error=MonitorFileError)
    _reject_unknown_keys(cfg, None, _TOP_KEYS)
    for section, known in (("evaluation", _EVALUATION_KEYS), ("isolation", _ISOLATION_KEYS)):
        if isinstance(cfg.get(section), Mapping):
            _reject_unknown_keys(cfg[section], section, known)
    channels = cfg.get("channels")
    if not isinstance(channels, list) or not channels or not all(isinstance(c, str) for c in channels):
        raise MonitorFileError("`channels`: expected a non-empty list of channel names")
    for key in ("evaluation",) + (() if observer is not None else ("observer",)):
        if not isinstance(cfg.get(key), Mapping):
            raise MonitorFileError(f"`{key}`: missing or not a mapping")
    if observer is None:
        from fdi_monitor import observers

        observer = observers.create(cfg["observer"], Path(base_dir))
    ev_cfg = dict(cfg["evaluation"])
    source = ev_cfg.pop("source", "fault_signal")
    try:
        evaluator = ResidualEvaluator.from_config(ev_cfg, len(channels), float(observer.sample_time), channels)
        isolator = SignatureIsolator.from_config(cfg.get("isolation"), len(channels),
                                                 fault_names=getattr(observer, "fault_names", None))
        estimate = (None if cfg.get("estimate") is None else
                    estimate_from_config(cfg["estimate"], len(channels), float(observer.sample_time)))
        from fdi_monitor.envelope import guard_from_config

        validity = guard_from_config(cfg.get("validity"), observer, base_dir, len(channels), MonitorFileError)
        return FaultMonitor(observer, evaluator, isolator, source=source, channels=channels, estimate=estimate,
                            validity=validity)
    except (ValueError, TypeError) as exc:
        raise MonitorFileError(f"monitor file: {exc}") from None


def load_monitor(path: str | Path, observer: Any = None) -> FaultMonitor:
    """Load a monitor file (``fdi_monitor/monitor`` v1); relative paths are relative to it."""
    from fdi_monitor.yamlsafe import ConfigFileError, safe_load_yaml

    path = Path(path)
    try:
        data = safe_load_yaml(path, "monitor file")
    except ConfigFileError as exc:
        raise MonitorFileError(str(exc)) from None
    try:
        return monitor_from_config(data, path.parent, observer=observer)
    except MonitorFileError as exc:
        raise MonitorFileError(f"{path}: {exc}") from None
