"""Excitation signals of the DFIM drive: APRBS speed reference and PRBS9 load torque.

docs/method.md §2.2 (structure) and §3 / §4.9 (defaults):

* identification excitation: an APRBS (amplitude-modulated PRBS, Nelles 2001) on the speed
  reference -- a level drawn uniformly in ``[low, high]`` held for a duration drawn
  uniformly in ``[hold_min, hold_max]`` seconds, then redrawn;
* load torque: ``T_r(k) = T_0 + ΔT·b(k)`` with ``b`` the output of a 9-bit Fibonacci LFSR
  (polynomial x⁹ + x⁵ + 1, period 511 clocks) clocked every ``clock`` seconds.

Every generator is *streaming*: :meth:`next_block` returns the next ``K`` samples and the
sequence does not depend on how the samples are requested (blocks of 1 or of 10⁵ give the
same numbers), so a 1 kHz simulator node and a batch run agree sample for sample.  The
realisation is fixed by an explicit integer seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Constant", "Aprbs", "Prbs9", "SignalSpec", "make_signal", "lfsr9_bits"]


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (value > 0 and math.isfinite(value)):
        raise ValueError(f"`{name}` = {value!r}: must be a positive finite number")
    return value


class _Signal:
    """Base: a sampled signal with sample time ``sample_time`` produced block by block."""

    sample_time: float

    def reset(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def next_block(self, K: int) -> np.ndarray:  # pragma: no cover - overridden
        raise NotImplementedError


class Constant(_Signal):
    """A constant signal ``value`` (e.g. a fixed speed reference or a fixed load)."""

    def __init__(self, value: float, sample_time: float = 1e-3):
        self.value = float(value)
        if not math.isfinite(self.value):
            raise ValueError(f"`value` = {value!r}: must be finite")
        self.sample_time = _positive("sample_time", sample_time)

    def reset(self) -> None:
        pass

    def next_block(self, K: int) -> np.ndarray:
        return np.full(int(K), self.value)

    def __repr__(self):
        return f"Constant({self.value})"


class Aprbs(_Signal):
    """Amplitude-modulated pseudo-random binary signal (docs/method.md §2.2, Nelles 2001).

    Parameters
    ----------
    low, high : float
        Levels are drawn uniformly in ``[low, high]`` (signal units, e.g. rpm).
    hold_min, hold_max : float
        Hold durations in seconds, drawn uniformly in ``[hold_min, hold_max]`` and rounded
        to whole samples (at least one).  Defaults 0.1–0.5 s (docs/method.md §4.9).
    seed : int
        Realisation; two seeds give independent level and hold sequences.
    sample_time : float
        Sample time in seconds (1 ms, docs/method.md §2.1).
    """

    def __init__(self, low: float, high: float, hold_min: float = 0.1, hold_max: float = 0.5,
                 seed: int = 0, sample_time: float = 1e-3):
        self.low, self.high = float(low), float(high)
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.high >= self.low):
            raise ValueError(f"APRBS levels: `low` = {low!r}, `high` = {high!r}: need finite low <= high")
        self.hold_min = _positive("hold_min", hold_min)
        self.hold_max = _positive("hold_max", hold_max)
        if self.hold_max < self.hold_min:
            raise ValueError(f"APRBS: `hold_max` = {hold_max} must be >= `hold_min` = {hold_min}")
        self.seed = int(seed)
        self.sample_time = _positive("sample_time", sample_time)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0xA9B5]))
        self._level = 0.0
        self._left = 0          # samples left in the current hold

    def _new_hold(self) -> None:
        # level first, then duration: the order is part of the realisation's definition
        self._level = float(self._rng.uniform(self.low, self.high))
        dur = float(self._rng.uniform(self.hold_min, self.hold_max))
        self._left = max(1, int(round(dur / self.sample_time)))

    def next_block(self, K: int) -> np.ndarray:
        K = int(K)
        out = np.empty(K)
        i = 0
        while i < K:
            if self._left == 0:
                self._new_hold()
            n = min(self._left, K - i)
            out[i:i + n] = self._level
            self._left -= n
            i += n
        return out

    def __repr__(self):
        return (f"Aprbs(low={self.low}, high={self.high}, hold=[{self.hold_min}, {self.hold_max}] s, "
                f"seed={self.seed})")


def lfsr9_bits(state: int, n: int) -> tuple[np.ndarray, int]:
    """``n`` output bits of the 9-bit Fibonacci LFSR x⁹ + x⁵ + 1 from ``state`` (1..511).

    Returns the bits and the new state.  The sequence has period 511 (maximal length).
    """
    if not 1 <= state <= 511:
        raise ValueError(f"LFSR `state` = {state}: must be in 1..511 (nonzero 9-bit)")
    bits = np.empty(n, dtype=np.int8)
    for i in range(n):
        bits[i] = state & 1
        # taps at bit 9 and bit 5 (1-based from the output end): x^9 + x^5 + 1
        fb = ((state >> 0) ^ (state >> 4)) & 1
        state = (state >> 1) | (fb << 8)
    return bits, state


class Prbs9(_Signal):
    """PRBS load torque ``T_0 + ΔT·b`` with ``b`` from a 9-bit LFSR (docs/method.md §2.2).

    Parameters
    ----------
    offset : float
        ``T_0`` (N·m), default 0.
    amplitude : float
        ``ΔT`` (N·m), default 2.
    clock : float
        Bit duration in seconds (0.2 s), rounded to whole samples.
    seed : int
        Chooses the nonzero initial LFSR state (the phase in the 511-bit sequence).
    """

    def __init__(self, offset: float = 0.0, amplitude: float = 2.0, clock: float = 0.2, seed: int = 0,
                 sample_time: float = 1e-3):
        self.offset = float(offset)
        self.amplitude = float(amplitude)
        if not (math.isfinite(self.offset) and math.isfinite(self.amplitude)):
            raise ValueError("PRBS: `offset` and `amplitude` must be finite")
        self.clock = _positive("clock", clock)
        self.seed = int(seed)
        self.sample_time = _positive("sample_time", sample_time)
        self._samples_per_bit = max(1, int(round(self.clock / self.sample_time)))
        self.reset()

    def reset(self) -> None:
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x9B17]))
        self._state = int(rng.integers(1, 512))
        self._bit = 0
        self._left = 0

    def next_block(self, K: int) -> np.ndarray:
        K = int(K)
        out = np.empty(K)
        i = 0
        while i < K:
            if self._left == 0:
                bits, self._state = lfsr9_bits(self._state, 1)
                self._bit = int(bits[0])
                self._left = self._samples_per_bit
            n = min(self._left, K - i)
            out[i:i + n] = self.offset + self.amplitude * self._bit
            self._left -= n
            i += n
        return out

    def __repr__(self):
        return f"Prbs9(offset={self.offset}, amplitude={self.amplitude}, clock={self.clock} s, seed={self.seed})"


@dataclass(frozen=True)
class SignalSpec:
    """Plain-data description of a signal: ``kind`` is ``constant``, ``aprbs`` or ``prbs9``.

    ``constant``: ``value``.  ``aprbs``: ``low``, ``high``, ``hold_min``, ``hold_max``.
    ``prbs9``: ``offset``, ``amplitude``, ``clock``.
    """

    kind: str
    value: float = 0.0
    low: float = 0.0
    high: float = 200.0
    hold_min: float = 0.1
    hold_max: float = 0.5
    offset: float = 0.0
    amplitude: float = 2.0
    clock: float = 0.2

    def __post_init__(self):
        if self.kind not in ("constant", "aprbs", "prbs9"):
            raise ValueError(f"signal `kind` = {self.kind!r}: must be 'constant', 'aprbs' or 'prbs9'")

    def to_dict(self) -> dict:
        if self.kind == "constant":
            return {"kind": "constant", "value": self.value}
        if self.kind == "aprbs":
            return {"kind": "aprbs", "low": self.low, "high": self.high, "hold_min": self.hold_min,
                    "hold_max": self.hold_max}
        return {"kind": "prbs9", "offset": self.offset, "amplitude": self.amplitude, "clock": self.clock}


def make_signal(spec: SignalSpec | dict, seed: int, sample_time: float) -> _Signal:
    """Build a streaming generator from a :class:`SignalSpec` (or its dict form)."""
    if isinstance(spec, dict):
        unknown = set(spec) - set(SignalSpec.__dataclass_fields__)
        if unknown:
            raise ValueError(f"signal spec: unknown field(s) {sorted(unknown)}")
        spec = SignalSpec(**spec)
    if spec.kind == "constant":
        return Constant(spec.value, sample_time)
    if spec.kind == "aprbs":
        return Aprbs(spec.low, spec.high, spec.hold_min, spec.hold_max, seed=seed, sample_time=sample_time)
    return Prbs9(spec.offset, spec.amplitude, spec.clock, seed=seed, sample_time=sample_time)
