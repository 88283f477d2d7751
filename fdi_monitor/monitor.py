"""FaultMonitor: observer → residual evaluation → isolation, one object (CONTRACTS.md "Monitor").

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
    estimate: {lowpass_tau: [0.2, 0.2, 0.1]}   # optional: reported fault estimate (s)
    validity: {envelope: from_model, margin: 0.3, hold_s: 1.0}   # optional: docs/validity.md

See docs/seed000.md for every key.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from fdi_monitor.evaluation import FaultEstimateFilter, ResidualEvaluator, SignatureIsolator
from fdi_monitor.evaluation import _kernels as _kern
from fdi_monitor.evaluation._kernels import evaluate_one, lowpass
from fdi_monitor.plaindata import check_header

__all__ = ["FaultMonitor", "MonitorStep", "MonitorBatch", "FlatStepper", "load_monitor",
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
        (SPEC B.11's signed ``LPF_τ(M f̂)``); ``None`` (default): ``fault_estimate`` is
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
                                f"CONTRACTS.md)")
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
            if not isinstance(estimate, FaultEstimateFilter):
                raise TypeError(f"`estimate`: expected a FaultEstimateFilter or None, got {type(estimate).__name__}")
            if estimate.n_channels != p:
                raise ValueError(f"`estimate`: {estimate.n_channels} channels, the evaluator has {p}")
        self.estimate = estimate
        self._p = p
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

        The evaluation chain is one compiled call (``ResidualEvaluator.step_pattern``) and
        the isolation a table lookup by the detection pattern it returns: the per-sample
        cost is dominated by the observer (docs/nodes.md, benchmarks)."""
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        y = np.ascontiguousarray(y, dtype=float).reshape(-1)
        guard = self.validity
        if guard is not None:
            u, y, token = guard.step_input(u, y)
        obs = self.observer.step(u, y)
        asarray = np.asarray
        x = np.ascontiguousarray(getattr(obs, self.source), dtype=float)
        ev = self.evaluator
        if x.shape != (self._p,) or u.shape[0] <= ev._u_col:
            # the slow path raises the evaluator's error naming the bad size
            s, thr, d, lv, pat = ev.step_pattern(self._signal(obs), u)
        else:
            # inlined ResidualEvaluator.step_pattern (sizes checked just above)
            F, I, B = ev._fused()
            s, thr, d, lv, pat = evaluate_one(x, u if ev._u_col >= 0 else x, F, I, B)
        fs = asarray(obs.fault_signal)
        est = self.estimate
        if est is None:
            fe = fs
        elif fs.shape == (self._p,):
            # inlined FaultEstimateFilter.step: the batch kernel on a block of one sample
            fe = lowpass(np.ascontiguousarray(fs, dtype=float).reshape(1, -1), est._a, est._y)[0]
        else:
            fe = est.step(fs)   # raises naming the size
        iso = self.isolator
        ms = MonitorStep(float(t), asarray(obs.x_hat), asarray(obs.y_hat), asarray(obs.f_hat),
                         asarray(obs.residual), fs, fe, asarray(obs.validities),
                         s, thr, d, lv, list(iso._iso_lists[pat]), list(iso._cand_lists[pat]),
                         iso._unexpl_list[pat])
        return ms if guard is None else guard.step_output(ms, token, iso)

    def flat_stepper(self, products: Sequence[tuple[str | None, int, float]]) -> "FlatStepper | None":
        """A :class:`FlatStepper` of this monitor returning ``products`` (see there), or None
        when the observer has no ``step_into`` (then :meth:`step` is the only path)."""
        return FlatStepper.create(self, products)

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
        fe = fs if self.estimate is None else self.estimate.batch(fs)
        iso = self.isolator
        mb = MonitorBatch(t, x_hat, y_hat, f_hat, residual, fs, fe, validities, S, T, D, L,
                          iso._iso_table[P], iso._cand_table[P], iso._unexpl_table[P])
        return mb if guard is None else guard.batch_output(mb, info, iso)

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


_FLAT_FIELDS = ("x_hat", "y_hat", "f_hat", "residual", "fault_signal", "validities")


class FlatStepper:
    """:meth:`FaultMonitor.step` for a caller that wants a few numbers per sample.

    Two compiled calls (the observer's ``step_into`` and
    :func:`~fdi_monitor.evaluation._kernels.monitor_tail`) with the very kernels of
    :meth:`FaultMonitor.step`, so the monitor state advances exactly as there and the numbers
    are the same bit for bit; what it saves is the result objects (``ObserverStep``,
    ``MonitorStep``, about twenty arrays per sample) that a per-sample caller mostly does not
    read.  :meth:`monitor_step` makes the :class:`MonitorStep` of a sample afterwards, for the
    callers that do.

    Parameters
    ----------
    monitor : FaultMonitor
    products : sequence of (field, index, factor)
        The numbers :meth:`step` returns: ``factor · field[index]`` with ``field`` one of
        ``x_hat, y_hat, f_hat, residual, fault_signal, validities, evaluation, threshold,
        fault_estimate``; ``field`` None gives exactly 0.0.

    Notes
    -----
    The caller writes the sample into :attr:`u` and :attr:`y` (reused buffers, model units)
    and calls :meth:`step`; checks on sizes and values are the caller's (this is the
    per-sample path of a caller that has validated its input, e.g. the observer node's fast
    lane).
    """

    def __init__(self, monitor: "FaultMonitor", layout: tuple, products, n_inputs: int, n_outputs: int):
        self.monitor = monitor
        obs = monitor.observer
        self.observer = obs
        self._step_into = obs.step_into
        self.n_obs, sl = layout
        self._slices = dict(zip(_FLAT_FIELDS, sl))
        p = monitor._p
        self.u = np.zeros(n_inputs)
        self.y = np.zeros(n_outputs)
        ev = monitor.evaluator
        src = self._slices[monitor.source]
        fs = self._slices["fault_signal"]
        offs = {name: sl.start for name, sl in self._slices.items()}
        n_obs = self.n_obs
        offs.update(evaluation=n_obs, threshold=n_obs + p, fault_estimate=n_obs + 2 * p)
        idx, scale = [], []
        for name, i, factor in products:
            if name is None:
                idx.append(-1)
                scale.append(0.0)
                continue
            if name not in offs:
                raise ValueError(f"FlatStepper: unknown field {name!r}")
            size = (self._slices[name].stop - self._slices[name].start) if name in self._slices else p
            if not 0 <= int(i) < size:
                raise ValueError(f"FlatStepper: {name}[{i}] out of range ({size} values)")
            idx.append(offs[name] + int(i))
            scale.append(float(factor))
        K = _kern
        self.meta = np.zeros(K.T_HEADER + len(idx), dtype=np.int64)
        self.meta[[K.T_P, K.T_SRC, K.T_FS, K.T_USE_U, K.T_EST, K.T_NPROD]] = [
            p, src.start, fs.start, int(ev._u_col >= 0), int(monitor.estimate is not None), len(idx)]
        self.meta[K.T_HEADER:] = idx
        self.scale = np.array(scale, dtype=float)
        self.n_rec = 4 * p + 1
        self._vals = np.zeros(len(idx) + 1)
        self._dummy = np.zeros(p)

    @classmethod
    def create(cls, monitor: "FaultMonitor", products) -> "FlatStepper | None":
        """The stepper, or None when the observer or the monitor's layout do not allow it."""
        obs = monitor.observer
        layout = getattr(obs, "flat_layout", None)
        if monitor.validity is not None:
            return None   # the validity rule runs in FaultMonitor.step only
        if layout is None or not hasattr(obs, "step_into"):
            return None
        p = monitor._p
        sl = dict(zip(_FLAT_FIELDS, layout[1]))
        for name in (monitor.source, "fault_signal"):
            if sl[name].stop - sl[name].start != p:
                return None   # the monitor's step raises its size error there
        if monitor.estimate is not None and monitor.estimate.n_channels != p:
            return None
        model = getattr(obs, "model", None)
        m = getattr(model, "n_inputs", None)
        n_out = getattr(model, "n_outputs", None)
        if m is None or n_out is None or m <= monitor.evaluator._u_col:
            return None
        return cls(monitor, layout, products, int(m), int(n_out))

    def step(self) -> tuple[np.ndarray, np.ndarray, list]:
        """One sample (from :attr:`u`, :attr:`y`) → ``(obs, rec, values)``: the observer's
        flat outputs, the evaluation record (see ``monitor_tail``) and the products as
        Python floats followed by the level code (a float, ``Σ_j level_j 3^j``)."""
        obs = np.empty(self.n_obs)
        self._step_into(self.u, self.y, obs)
        mon = self.monitor
        F, I, B = mon.evaluator._fused()
        est = mon.estimate
        # the filter's arrays are read per call: a reset of the filter may replace them
        a, y_state = (self._dummy, self._dummy) if est is None else (est._a, est._y)
        rec = np.empty(self.n_rec)
        _kern.monitor_tail(obs, self.u, F, I, B, a, y_state, self.meta, self.scale, rec, self._vals)
        return obs, rec, self._vals.tolist()

    def monitor_step(self, t: float, obs: np.ndarray, rec: np.ndarray) -> MonitorStep:
        """The :class:`MonitorStep` :meth:`FaultMonitor.step` returned for this sample."""
        sl = self._slices
        p = self.monitor._p
        level = rec[3 * p:4 * p].astype(np.int8)
        pat = int(rec[4 * p])
        iso = self.monitor.isolator
        fs = obs[sl["fault_signal"]]
        if sl["fault_signal"] == sl["f_hat"]:
            fs = fs.copy()   # as the observer's step: its own array
        fe = fs if self.monitor.estimate is None else rec[2 * p:3 * p]
        return MonitorStep(float(t), obs[sl["x_hat"]], obs[sl["y_hat"]], obs[sl["f_hat"]],
                           obs[sl["residual"]], fs, fe, obs[sl["validities"]], rec[0:p], rec[p:2 * p],
                           level == 2, level, list(iso._iso_lists[pat]), list(iso._cand_lists[pat]),
                           iso._unexpl_list[pat])


def monitor_from_config(cfg: Mapping[str, Any], base_dir: str | Path = ".", observer: Any = None) -> FaultMonitor:
    """Build a :class:`FaultMonitor` from a monitor mapping (see module docstring).

    The optional ``estimate`` section (``{lowpass_tau: τ | [τ_1, …]}``, seconds) adds the
    reported fault-estimate filter; absent or ``null``: ``fault_estimate`` = ``fault_signal``.

    ``observer`` overrides the ``observer`` section (e.g. to wrap an existing object)."""
    check_header(cfg, "monitor file", FORMAT, FORMAT_VERSION, (), error=MonitorFileError)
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
                    FaultEstimateFilter.from_config(cfg["estimate"], len(channels), float(observer.sample_time)))
        from fdi_monitor.envelope import guard_from_config

        validity = guard_from_config(cfg.get("validity"), observer, base_dir, len(channels), MonitorFileError)
        return FaultMonitor(observer, evaluator, isolator, source=source, channels=channels, estimate=estimate,
                            validity=validity)
    except (ValueError, TypeError) as exc:
        raise MonitorFileError(f"monitor file: {exc}") from None


def load_monitor(path: str | Path, observer: Any = None) -> FaultMonitor:
    """Load a monitor file (``fdi_monitor/monitor`` v1); relative paths are relative to it."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise MonitorFileError(f"{path}: not valid YAML ({exc})") from None
    except OSError as exc:
        raise MonitorFileError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        return monitor_from_config(data, path.parent, observer=observer)
    except MonitorFileError as exc:
        raise MonitorFileError(f"{path}: {exc}") from None
