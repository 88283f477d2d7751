"""Plausibility of measurements: physical ranges and rates, not only finiteness.

A failing sensor produces values no healthy plant can produce (``1e200`` rpm, a jump of
thousands of amperes in one millisecond).  Fed to an observer, one such value leaves its state
huge or NaN for a long time.  :class:`PlausibilityCheck` rejects, per channel (inputs and
outputs):

* values outside a **plausible range** ``[low_j, high_j]`` (default: the identification data's
  range widened to ``span_factor`` × its span about its centre; 10 × by default, far wider than
  the validity ranges of :class:`~fdi_monitor.envelope.OperatingEnvelope`) and non-finite
  values;
* **rate** violations: ``|x_j(k) − x_j(last accepted)| > max_rate_j · T_s · (k − k_last)``
  (default ``rate_factor`` × the largest one-sample change seen in the identification data).

A rejected channel is replaced by its last accepted value (:attr:`PlausibilityVerdict.u`,
:attr:`PlausibilityVerdict.y`), so what follows never sees it.  Two persistence rules:

* a **range** violation lasting more than ``persist`` consecutive samples on one *output*
  channel is that sensor's fault: :attr:`PlausibilityVerdict.faulty` names it (the monitor
  reports a detection on that channel with reason "implausible measurement") until a value is
  plausible again;
* a **rate** violation whose new values agree with each other (each within the rate bound of
  the previous raw value) for ``persist`` samples is a genuine step (for instance a sensor
  offset that the observer should see): the new level is accepted.

:meth:`PlausibilityCheck.check` (one sample) and :meth:`PlausibilityCheck.batch` (K samples)
give identical results: both run one compiled per-sample kernel.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from numba import njit

__all__ = ["PlausibilityCheck", "PlausibilityVerdict", "PlausibilityBatch", "IMPLAUSIBLE"]

IMPLAUSIBLE = "implausible"


@dataclass(frozen=True)
class PlausibilityVerdict:
    """Result of one :meth:`PlausibilityCheck.check`.

    ok : bool
        Every channel plausible.
    kind : str or None
        ``"implausible"`` when a channel was rejected, else None.
    detail : str
        Reasons, ``"; "``-separated, e.g. ``"y[speed] = 1e+200 outside [-2.4e+03, 2.7e+03]"``.
    u, y : ndarray
        The sample to use downstream (rejected channels hold their last accepted value).
    rejected : tuple of str
        Rejected channels, as ``"u[f_r]"`` / ``"y[speed]"``.
    faulty : tuple of int
        Output channels whose range violation has persisted (``persist`` samples): each is a
        sensor fault ("implausible measurement").
    """

    ok: bool
    kind: str | None
    detail: str
    u: np.ndarray
    y: np.ndarray
    rejected: tuple[str, ...] = ()
    faulty: tuple[int, ...] = ()


@dataclass
class PlausibilityBatch:
    """K verdicts: ``ok`` (K,), ``u`` (K, m), ``y`` (K, p) substituted samples, ``faulty``
    (K, p) bool, ``detail`` (K,) object (``""`` where ok)."""

    ok: np.ndarray
    u: np.ndarray
    y: np.ndarray
    faulty: np.ndarray
    detail: np.ndarray = field(repr=False)


def _bounds(value: Any, name: str, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,) or np.any(np.isnan(arr)):
        raise ValueError(f"`{name}`: expected {size} numbers, got shape {arr.shape}")
    return arr


class PlausibilityCheck:
    """Per-channel range and rate plausibility (module docstring).

    Parameters
    ----------
    input_names, output_names : sequence of str
        Channel names (``m`` inputs, ``p`` outputs).
    low, high : array_like (m + p,)
        Plausible range per channel, inputs first (``high > low``; ``±inf`` allowed).
    max_rate : array_like (m + p,)
        Largest plausible change per second (> 0; ``inf`` disables the rate test).
    sample_time : float
        T_s (s).
    persist : int
        Samples after which a range violation is a sensor fault and a consistent jump is
        accepted (≥ 1; default 20).

    Raises
    ------
    ValueError
        Naming the bad argument.
    """

    def __init__(self, input_names: Sequence[str], output_names: Sequence[str], low, high, max_rate,
                 sample_time: float, persist: int = 20):
        self.input_names = tuple(str(n) for n in input_names)
        self.output_names = tuple(str(n) for n in output_names)
        self.m, self.p = len(self.input_names), len(self.output_names)
        n = self.m + self.p
        if self.p == 0:
            raise ValueError("`output_names`: at least one output channel is required")
        self.low = _bounds(low, "low", n)
        self.high = _bounds(high, "high", n)
        if np.any(self.high <= self.low):
            raise ValueError("`high` must exceed `low` on every channel")
        self.max_rate = _bounds(max_rate, "max_rate", n)
        if np.any(self.max_rate <= 0):
            raise ValueError("`max_rate`: must be > 0 on every channel")
        if not (float(sample_time) > 0 and math.isfinite(float(sample_time))):
            raise ValueError(f"`sample_time` = {sample_time!r}: must be a positive number of seconds")
        self.sample_time = float(sample_time)
        if isinstance(persist, bool) or int(persist) != persist or int(persist) < 1:
            raise ValueError(f"`persist` = {persist!r}: must be an integer >= 1")
        self.persist = int(persist)
        self._labels = tuple(f"u[{c}]" for c in self.input_names) + tuple(f"y[{c}]" for c in self.output_names)
        self._step = self.max_rate * self.sample_time
        # held while nothing was accepted yet: the centre of the plausible range (0 if unbounded)
        bounded = np.isfinite(self.low) & np.isfinite(self.high)
        n = self.m + self.p
        # buffers of the one-sample path (check)
        self._one = (np.empty((1, n)), np.empty((1, n)), np.zeros((1, n), dtype=np.int8), np.zeros((1, n)),
                     np.zeros((1, n), dtype=np.bool_))
        self._hold_default = np.where(bounded, 0.5 * (np.where(bounded, self.low, 0.0) +
                                                      np.where(bounded, self.high, 0.0)), 0.0)
        self.reset()

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_data(cls, u: np.ndarray, y: np.ndarray, input_names: Sequence[str], output_names: Sequence[str],
                  sample_time: float, span_factor: float = 10.0, rate_factor: float = 10.0,
                  persist: int = 20, overrides: Mapping[str, Any] | None = None) -> "PlausibilityCheck":
        """Limits from identification data.

        Parameters
        ----------
        u, y : array_like (K, m), (K, p)
            Identification data (finite).
        span_factor : float
            The plausible range is the data range scaled by this factor about its centre (≥ 1).
        rate_factor : float
            The rate bound is this factor (≥ 1) × the largest one-sample change in the data,
            divided by ``sample_time``.
        overrides : mapping, optional
            Per channel name, ``{"range": [low, high], "max_rate": r}`` (either key), e.g. from
            node parameters.

        Returns
        -------
        PlausibilityCheck
        """
        u = np.asarray(u, dtype=float)
        y = np.asarray(y, dtype=float)
        X = np.column_stack([u.reshape(u.shape[0], -1), y.reshape(y.shape[0], -1)])
        if X.shape[0] < 2 or not np.all(np.isfinite(X)):
            raise ValueError("`u`, `y`: need at least 2 finite samples")
        if not float(span_factor) >= 1:
            raise ValueError(f"`span_factor` = {span_factor!r}: must be >= 1")
        if not float(rate_factor) >= 1:
            raise ValueError(f"`rate_factor` = {rate_factor!r}: must be >= 1")
        lo, hi = X.min(axis=0), X.max(axis=0)
        span = np.maximum(hi - lo, 1e-9 * np.maximum(1.0, np.abs(hi)))
        mid = 0.5 * (lo + hi)
        low = mid - 0.5 * span_factor * span
        high = mid + 0.5 * span_factor * span
        rate = rate_factor * np.maximum(np.abs(np.diff(X, axis=0)).max(axis=0), 1e-9 * span) / float(sample_time)
        check = cls(input_names, output_names, low, high, rate, sample_time, persist)
        if overrides:
            check = check.with_overrides(overrides)
        return check

    def with_overrides(self, overrides: Mapping[str, Any]) -> "PlausibilityCheck":
        """A copy with some channels' ``range`` / ``max_rate`` replaced (keys: channel names)."""
        names = self.input_names + self.output_names
        low, high, rate = self.low.copy(), self.high.copy(), self.max_rate.copy()
        for name, spec in overrides.items():
            if name not in names:
                raise ValueError(f"`plausibility` override {name!r}: not a channel (one of {list(names)})")
            if not isinstance(spec, Mapping) or not set(spec) <= {"range", "max_rate"}:
                raise ValueError(f"`plausibility.{name}`: expected a mapping with `range` and/or `max_rate`")
            j = names.index(name)
            if "range" in spec:
                rng = np.asarray(spec["range"], dtype=float)
                if rng.shape != (2,):
                    raise ValueError(f"`plausibility.{name}.range`: expected [low, high]")
                low[j], high[j] = rng
            if "max_rate" in spec:
                rate[j] = float(spec["max_rate"])
        return PlausibilityCheck(self.input_names, self.output_names, low, high, rate, self.sample_time,
                                 self.persist)

    def to_config(self) -> dict:
        return {"persist": self.persist,
                "channels": {n: {"range": [float(self.low[j]), float(self.high[j])],
                                 "max_rate": float(self.max_rate[j])}
                             for j, n in enumerate(self.input_names + self.output_names)}}

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the last accepted values (the next plausible-range sample is accepted)."""
        n = self.m + self.p
        self._last = np.full(n, np.nan)      # last accepted value per channel
        self._age = np.zeros(n)              # samples since it
        self._prev = np.full(n, np.nan)      # previous raw value
        self._range_run = np.zeros(n, dtype=np.int64)
        self._jump_run = np.zeros(n, dtype=np.int64)

    def get_state(self) -> dict:
        return {"last": self._last.tolist(), "age": self._age.tolist(), "prev": self._prev.tolist(),
                "range_run": self._range_run.tolist(), "jump_run": self._jump_run.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        self._last = np.array(state["last"], dtype=float)
        self._age = np.array(state["age"], dtype=float)
        self._prev = np.array(state["prev"], dtype=float)
        self._range_run = np.array(state["range_run"], dtype=np.int64)
        self._jump_run = np.array(state["jump_run"], dtype=np.int64)

    # -- per sample --------------------------------------------------------------------
    def _run(self, X: np.ndarray):
        """The kernel on K stacked samples (K, m + p); updates the state."""
        K, n = X.shape
        out = np.empty((K, n))
        code = np.zeros((K, n), dtype=np.int8)
        ages = np.zeros((K, n))
        faulty = np.zeros((K, n), dtype=np.bool_)
        _plausible(np.ascontiguousarray(X, dtype=float), self.low, self.high, self._step, self._hold_default,
                   self.persist, self.m, self._last, self._age, self._prev, self._range_run, self._jump_run,
                   out, code, ages, faulty)
        return out, code, ages, faulty[:, self.m:]

    def _reasons(self, x: np.ndarray, held: np.ndarray, code: np.ndarray, ages: np.ndarray) -> list[str]:
        reasons = []
        for j in np.flatnonzero(code):
            if code[j] == 1:
                reasons.append(f"{self._labels[j]} = {x[j]:.4g} outside [{self.low[j]:.4g}, {self.high[j]:.4g}]")
            else:
                reasons.append(f"{self._labels[j]} = {x[j]:.4g} changed by {x[j] - held[j]:.4g} "
                               f"in {ages[j]:.0f} sample(s) (max rate {self.max_rate[j]:.4g}/s)")
        return reasons

    def _stack(self, u, y) -> np.ndarray:
        u = np.asarray(u, dtype=float).reshape(-1)
        y = np.asarray(y, dtype=float).reshape(-1)
        if u.shape[0] != self.m or y.shape[0] != self.p:
            raise ValueError(f"sample: {u.shape[0]} inputs and {y.shape[0]} outputs, expected {self.m} and {self.p}")
        return np.concatenate([u, y])

    def filter(self, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, str, tuple[int, ...]]:
        """One sample → ``(u, y, detail, faulty)`` of :meth:`check` without the verdict object
        (the monitor's per-sample path); ``u``, ``y`` are the inputs themselves when nothing
        was rejected."""
        X1, out, code, ages, faulty = self._one
        row = X1[0]
        m = self.m
        u_in = u if isinstance(u, np.ndarray) and u.dtype == np.float64 else np.asarray(u, dtype=float)
        y_in = y if isinstance(y, np.ndarray) and y.dtype == np.float64 else np.asarray(y, dtype=float)
        if u_in.size != m or y_in.size != self.p:
            self._stack(u_in, y_in)   # raises naming the sizes
        _put(row, u_in.reshape(-1), y_in.reshape(-1))
        if not _plausible(X1, self.low, self.high, self._step, self._hold_default, self.persist, m, self._last,
                          self._age, self._prev, self._range_run, self._jump_run, out, code, ages, faulty):
            return u_in, y_in, "", ()
        o = out[0].copy()
        detail = "; ".join(self._reasons(row, o, code[0], ages[0]))
        return o[:m], o[m:], detail, tuple(int(j) for j in np.flatnonzero(faulty[0, m:]))

    def check(self, u: np.ndarray, y: np.ndarray) -> PlausibilityVerdict:
        """One sample → :class:`PlausibilityVerdict` (updates the state; the batch kernel on a
        block of one sample)."""
        x = self._stack(u, y)
        uo, yo, detail, faulty = self.filter(x[:self.m], x[self.m:])
        if not detail:
            return PlausibilityVerdict(True, None, "", uo.copy(), yo.copy())
        rejected = tuple(r.split(" = ", 1)[0] for r in detail.split("; "))
        return PlausibilityVerdict(False, IMPLAUSIBLE, detail, uo, yo, rejected, faulty)

    def batch(self, U: np.ndarray, Y: np.ndarray) -> PlausibilityBatch:
        """K samples, ``U`` (K, m), ``Y`` (K, p) → :class:`PlausibilityBatch`; the same results
        as K calls of :meth:`check` (one kernel; continues from the current state)."""
        Y = np.asarray(Y, dtype=float)
        K = Y.shape[0]
        X = np.column_stack([np.asarray(U, dtype=float).reshape(K, -1), Y.reshape(K, -1)])
        if X.shape[1] != self.m + self.p:
            raise ValueError(f"`U`, `Y`: {X.shape[1]} columns, expected {self.m} + {self.p}")
        out, code, ages, faulty = self._run(X)
        bad = code.any(axis=1)
        detail = np.full(K, "", dtype=object)
        for k in np.flatnonzero(bad):
            detail[k] = "; ".join(self._reasons(X[k], out[k], code[k], ages[k]))
        return PlausibilityBatch(~bad, out[:, :self.m], out[:, self.m:], faulty, detail)


@njit(cache=True)
def _put(row, u, y):
    m = u.shape[0]
    for j in range(m):
        row[j] = u[j]
    for j in range(y.shape[0]):
        row[m + j] = y[j]


@njit(cache=True)
def _plausible(X, low, high, step, hold_default, persist, m, last, age, prev, range_run, jump_run,
               out, code, ages, faulty):
    """Per-sample rule of :class:`PlausibilityCheck` (module docstring) over K samples.

    ``code``: 0 accepted, 1 outside the range (or non-finite), 2 rate violation; ``out`` the
    value passed on (the last accepted one where rejected); ``ages`` the samples since the
    last accepted value; ``faulty`` persistent range violations of outputs (``j >= m``).
    Returns the number of rejected values."""
    K, n = X.shape
    rejected = 0
    for k in range(K):
        for j in range(n):
            x = X[k, j]
            faulty[k, j] = False
            first = np.isnan(last[j])
            a = age[j] + 1.0
            if not (np.isfinite(x) and x >= low[j] and x <= high[j]):
                range_run[j] += 1
                jump_run[j] = 0
                c = 1
                if j >= m and range_run[j] >= persist:
                    faulty[k, j] = True
            elif (not first) and abs(x - last[j]) > step[j] * a:
                range_run[j] = 0
                consistent = np.isfinite(prev[j]) and abs(x - prev[j]) <= step[j]
                jump_run[j] = jump_run[j] + 1 if consistent else 1
                c = 0 if jump_run[j] >= persist else 2    # a step that stays is accepted
            else:
                range_run[j] = 0
                jump_run[j] = 0
                c = 0
            code[k, j] = c
            ages[k, j] = a
            if c != 0:
                rejected += 1
            if c == 0:
                last[j] = x
                age[j] = 0.0
                jump_run[j] = 0
                out[k, j] = x
            else:
                age[j] = a
                out[k, j] = hold_default[j] if first else last[j]
            prev[j] = x
    return rejected
