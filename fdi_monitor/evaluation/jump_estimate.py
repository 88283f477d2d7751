"""The reported fault estimate from located jumps of the residual, segment by segment
(docs/detection.md §3).

An additive *sensor* fault moves the measurement at once: each edge of a step, of a pulse or
the start of a drift is a jump of the observer's raw residual ``r(k) = y(k) − ŷ_model(k)``
(``residual`` of :mod:`fdi_monitor.observers`, paper [DFIM] eq. (29)) in one sample, while
the residual's model-mismatch part (on the DFIM: the unmeasured load, reference transients)
is large but moves through the plant's dynamics.  At the minimal detectable fault sizes the
jump is only 2–4 standard deviations of the residual's first difference, too little to
*detect* an edge from one sample at a usable false-alarm rate, but enough to *locate* an edge
once the monitor's calibrated test has detected it.  :class:`JumpTrackingEstimate` therefore
takes, per channel and sample, the residual ``r``, the fault signal ``x`` and the monitor's
per-sample flag ``δ`` (the evaluation statistic above its threshold), and:

1. when ``δ`` rises with no segment active, *locates* the edge at the largest jump of the
   residual in the direction of ``x`` among the last ``W`` samples, ``k_e = argmax sgn(x)
   Δr``, and opens a segment there, retroactively (the samples since ``k_e`` are in a ring
   buffer); its jump estimate is ``J = sgn(x) max Δr``;
2. if a segment that closed less than ``T_m`` ago has a level of the same sign within ``ρ``
   of ``J`` (a recurring pulse, a flag that flickered), that segment *resumes* instead: its
   samples and jumps keep counting, so the level of an intermittent fault is averaged over
   all its pulses;
3. while a segment is active, the estimate blends the mean ``J̄`` of its jumps with the mean
   ``m_n`` of its ``n`` residual samples, ``ℓ = (1 − λ_n) J̄ + λ_n m_n``, ``λ_n = n/(n + n_0)``
   (the segment mean is unbiased for a constant fault but its model-mismatch error falls only
   slowly with ``n``; a jump is exact up to one sample of noise); when the least-squares line
   through the segment departs from the mean by more than ``z`` at the current sample (a
   drift; at least ``n_line`` samples) the estimate is the line's current value;
4. a fault that is neither constant nor a line (a large slow sinusoid) is followed: when the
   fault signal's low pass ``LPF_{τ_t}(x)`` departs from that estimate by more than ``h_t``,
   the low pass is reported;
5. a fault the segment model does not fit at all (a slow sinusoid, short pulses that the
   detection's latch merges into one segment) falls back to a plain low pass: beside the
   segment model runs ``b = LPF_{τ_b}(x)`` (``fallback_tau``, the plain low pass the monitor
   would otherwise report), and while a segment is active the model's recent fit error
   ``S = LPF_{τ_w}((b − ℓ)²)`` (``fallback_window``; restarted when a segment opens) is kept;
   when ``S > h_b²`` (``fallback_threshold``, chosen above the RMS error of ``b`` itself on a
   constant fault, so that on steps the segment model stays) ``b`` is reported (with
   ``fallback_latch``, for the rest of the segment);
6. the segment closes when ``δ`` has been off for ``H`` samples; with no segment active the
   estimate is ``0`` (or, with ``idle_tau``, the low pass ``LPF_τ(x)`` of the fault signal).

Every parameter but ``fallback_latch`` is per channel.  ``step`` and ``batch`` run the same compiled recursion, so a
live stream and an offline replay give bit-identical estimates.  The estimator only reads
what the monitor has computed: it never changes what the evaluation tests.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from numba import njit

from ._params import per_channel as _per_channel

__all__ = ["JumpTrackingEstimate", "jump_track"]

KIND = "jump"
_PARAMS = ("lookback", "hold", "blend", "memory", "resume_tolerance", "line_threshold", "line_min", "idle_tau",
           "track_tau", "track_threshold", "fallback_tau", "fallback_window", "fallback_threshold",
           "fallback_latch")
_KEYS = ("kind",) + _PARAMS
# per-channel state: previous residual, idle low pass, active, off count, segment open,
# age since close, jump sum and count, samples n, time index since open, sums Σr, Σir, Σi, Σi²,
# first sample seen, following low pass, fallback low pass b, fit error S, fallen back (latch)
_STATE = ("prev_r", "y_idle", "active", "off", "open", "age", "j_sum", "j_cnt", "n", "t_seg",
          "s_r", "s_ir", "s_i", "s_ii", "started", "y_track", "y_base", "s_fit", "fell_back")


@njit(cache=True)
def _line_or_mean(j_mean, n, t_now, s_r, s_ir, s_i, s_ii, n0, z, n_line):
    """``(1 − λ_n) J̄ + λ_n m_n``, or the least-squares line at ``t_now`` when it departs
    from the mean by more than ``z`` (module docstring, step 3)."""
    m = s_r / n
    lam = n / (n + n0)
    lev = (1.0 - lam) * j_mean + lam * m
    if n >= n_line and n >= 3.0:
        den = n * s_ii - s_i * s_i
        if den > 0.0:
            b = (n * s_ir - s_i * s_r) / den
            v = (s_r - b * s_i) / n + b * t_now
            if abs(v - m) > z:
                lev = v
    return lev


@njit(cache=True)
def jump_track(X, Rk, Fk, W, H, n0, M, rho, z, n_line, a_idle, use_idle, a_track, h_track, a_base, a_fit,
               h_fit2, latch, st, ring_r, ring_dr, ptr):
    """The recursion of :class:`JumpTrackingEstimate` (module docstring, steps 1–6) over a
    block: fault signal ``X``, residual ``Rk`` (K, p) and flags ``Fk`` (K, p, bool); returns
    the estimates (K, p).  ``st`` (19, p) is the state (rows in the order of ``_STATE``),
    ``ring_r``, ``ring_dr`` (L, p) ring buffers of the residual and its first difference,
    ``ptr`` (1,) their write position; all updated in place."""
    K, p = Rk.shape
    L = ring_r.shape[0]
    out = np.empty((K, p))
    for k in range(K):
        pos = ptr[0]
        for j in range(p):
            r = Rk[k, j]
            dr = r - st[0, j] if st[14, j] > 0.0 else 0.0
            st[0, j] = r
            st[14, j] = 1.0
            ring_r[pos, j] = r
            ring_dr[pos, j] = dr
            st[1, j] = a_idle[j] * st[1, j] + (1.0 - a_idle[j]) * X[k, j]
            st[15, j] = a_track[j] * st[15, j] + (1.0 - a_track[j]) * X[k, j]
            st[16, j] = a_base[j] * st[16, j] + (1.0 - a_base[j]) * X[k, j]
            flag = Fk[k, j]
            if st[4, j] > 0.0:
                st[9, j] += 1.0                       # time index of this sample in the segment
            if st[2, j] > 0.0:                        # active: accumulate, watch the flag
                ti = st[9, j]
                st[10, j] += r
                st[11, j] += ti * r
                st[12, j] += ti
                st[13, j] += ti * ti
                st[8, j] += 1.0
                st[3, j] = 0.0 if flag else st[3, j] + 1.0
                if st[3, j] > H[j]:
                    # close; the samples after the fall edge (the largest jump against the
                    # segment's sign in the last W samples) leave the segment
                    sgn = 1.0 if st[6, j] >= 0.0 else -1.0
                    best, back = -1e300, 0
                    for q in range(min(int(W[j]), int(st[8, j]) - 1)):
                        v = -sgn * ring_dr[(pos - q) % L, j]
                        if v > best:
                            best, back = v, q
                    t_now = st[9, j]
                    for q in range(back + 1):
                        rv = ring_r[(pos - q) % L, j]
                        ti = t_now - q
                        st[10, j] -= rv
                        st[11, j] -= ti * rv
                        st[12, j] -= ti
                        st[13, j] -= ti * ti
                        st[8, j] -= 1.0
                    st[2, j] = 0.0
                    st[5, j] = 0.0
            else:
                if st[4, j] > 0.0:
                    st[5, j] += 1.0
                    if st[5, j] > M[j]:
                        st[4, j] = 0.0
                if flag:
                    sgn = 1.0 if X[k, j] >= 0.0 else -1.0
                    best, back = -1e300, 0
                    # a closed segment's samples are in its sums: search only after its close
                    span = int(W[j]) if st[4, j] == 0.0 else min(int(W[j]), int(st[5, j]))
                    for q in range(span):
                        v = sgn * ring_dr[(pos - q) % L, j]
                        if v > best:
                            best, back = v, q
                    jn = sgn * best
                    resume = False
                    if st[4, j] > 0.0:
                        lev = _line_or_mean(st[6, j] / st[7, j], st[8, j], st[9, j], st[10, j], st[11, j],
                                            st[12, j], st[13, j], n0[j], z[j], n_line[j])
                        resume = lev * sgn > 0.0 and abs(jn - lev) <= rho[j] * abs(lev)
                    if not resume:
                        st[17, j] = 0.0                 # a new segment: its fit error restarts
                        st[18, j] = 0.0
                        st[6, j] = 0.0
                        st[7, j] = 0.0
                        st[8, j] = 0.0
                        st[10, j] = 0.0
                        st[11, j] = 0.0
                        st[12, j] = 0.0
                        st[13, j] = 0.0
                        st[9, j] = float(back)
                    st[6, j] += jn
                    st[7, j] += 1.0
                    t_now = st[9, j]
                    for q in range(back + 1):           # the samples since the edge, oldest first
                        rv = ring_r[(pos - back + q) % L, j]
                        ti = t_now - back + q
                        st[10, j] += rv
                        st[11, j] += ti * rv
                        st[12, j] += ti
                        st[13, j] += ti * ti
                        st[8, j] += 1.0
                    st[2, j] = 1.0
                    st[3, j] = 0.0
                    st[4, j] = 1.0
                    st[5, j] = 0.0
            if st[2, j] > 0.0:
                lev = _line_or_mean(st[6, j] / st[7, j], st[8, j], st[9, j], st[10, j], st[11, j],
                                    st[12, j], st[13, j], n0[j], z[j], n_line[j])
                # the model's recent fit error against the plain low pass (step 5)
                d = st[16, j] - lev
                st[17, j] = a_fit[j] * st[17, j] + (1.0 - a_fit[j]) * d * d
                if st[17, j] > h_fit2[j] and latch[j]:
                    st[18, j] = 1.0
                if st[17, j] > h_fit2[j] or st[18, j] > 0.0:
                    out[k, j] = st[16, j]
                # a fault that is neither constant nor a line (a large slow sinusoid): follow it
                elif abs(st[15, j] - lev) > h_track[j]:
                    out[k, j] = st[15, j]
                else:
                    out[k, j] = lev
            else:
                out[k, j] = st[1, j] if use_idle[j] else 0.0
        ptr[0] = (pos + 1) % L
    return out



class JumpTrackingEstimate:
    """Fault estimate from the residual's located jumps, segment by segment (module docstring).

    Parameters
    ----------
    n_channels : int
        Number of channels ``p``.
    sample_time : float
        Sample time ``T_s`` (s).
    lookback : float or sequence
        ``W T_s`` (s, at least one sample): how far back from the flag's rise the edge is
        searched (about the detection delay).
    hold : float or sequence
        ``H T_s`` (s, ≥ 0): flag-off time after which a segment closes.
    blend : float or sequence
        ``n_0 T_s`` (s, ≥ 0): segment length at which the segment mean and the mean jump weigh
        equally (``0``: the segment mean alone).
    memory : float or sequence
        ``T_m`` (s, ≥ 0): how long a closed segment can resume.
    resume_tolerance : float or sequence
        ``ρ`` (≥ 0): a new jump within ``ρ |ℓ|`` of a remembered level ``ℓ`` of the same sign
        resumes that segment.
    line_threshold : float or sequence
        ``z`` (> 0, residual units, or ``.inf`` for no drift mode): departure of the segment's
        line from its mean at which the line is reported.
    line_min : float or sequence
        ``n_line T_s`` (s, ≥ 0): shortest segment for a line.
    idle_tau : float, sequence or None
        With no active segment: ``None`` → estimate ``0``; a time constant (s, ≥ 0) → the low
        pass ``LPF_τ`` of the fault signal (``0``: the fault signal itself).
    track_tau : float or sequence
        ``τ_t`` (s, ≥ 0) of the following low pass of the fault signal.
    track_threshold : float or sequence
        ``h_t`` (> 0, residual units, or ``.inf``: never follow): departure of ``LPF_{τ_t}(x)``
        from the segment's estimate at which the low pass is reported.
    fallback_tau : float or sequence
        ``τ_b`` (s, ≥ 0) of the plain low pass ``b`` reported when the segment model does not
        fit (``0``: the fault signal itself).
    fallback_window : float or sequence
        ``τ_w`` (s, ≥ 0) of the fit error ``S = LPF_{τ_w}((b − ℓ)²)`` (``0``: the last sample).
    fallback_threshold : float or sequence
        ``h_b`` (> 0, residual units, or ``.inf``: never fall back): ``b`` is reported while
        ``S > h_b²``.
    fallback_latch : bool
        ``True``: once ``S > h_b²``, ``b`` is reported until the segment closes (a segment the
        model failed on once is not trusted again, e.g. where a line crosses a sinusoid).

    Raises
    ------
    ValueError
        A parameter outside its range, naming it.

    Notes
    -----
    Per channel, with ``Δr(k) = r(k) − r(k−1)`` and the flag ``δ(k)``::

        δ rises, no active segment:  k_e = argmax_{k−W<κ≤k} sgn(x(k)) Δr(κ),  J = sgn(x) Δr(k_e)
            resume the closed segment of level ℓ if age < T_m, sgn ℓ = sgn x, |J − ℓ| ≤ ρ |ℓ|,
            else open a segment at k_e (with the samples k_e … k)
        active:   f̂ = (1 − λ_n) J̄ + λ_n m_n,  λ_n = n / (n + n_0)
                  f̂ = a + b t   (least-squares line over the segment) if |a + b t − m_n| > z, n ≥ n_line
                  f̂ = LPF_{τ_t}(x)  if it departs from that f̂ by more than h_t
                  f̂ = b = LPF_{τ_b}(x)  instead, while S = LPF_{τ_w}((b − ℓ)²) > h_b²
                      (ℓ: the mean or line; S restarts at 0 when a segment opens;
                      with fallback_latch, from the first S > h_b² to the segment's close)
        δ off for H samples: close;   no active segment: f̂ = 0  (or LPF_τ(x))

    Monitor-file section: ``estimate: {kind: jump, lookback: .., hold: .., blend: .., memory: ..,
    resume_tolerance: .., line_threshold: .., line_min: .., idle_tau: .., track_tau: ..,
    track_threshold: .., fallback_tau: .., fallback_window: .., fallback_threshold: .., fallback_latch: ..}``
    (docs/detection.md §3).
    """

    def __init__(self, n_channels: int, sample_time: float, lookback: Any = 0.2, hold: Any = 0.05,
                 blend: Any = 0.5, memory: Any = 3.0, resume_tolerance: Any = 0.5,
                 line_threshold: Any = math.inf, line_min: Any = 1.0, idle_tau: Any = None,
                 track_tau: Any = 0.05, track_threshold: Any = math.inf, fallback_tau: Any = 0.0,
                 fallback_window: Any = 0.0, fallback_threshold: Any = math.inf, fallback_latch: bool = False):
        if not isinstance(n_channels, (int, np.integer)) or isinstance(n_channels, bool) or n_channels < 1:
            raise ValueError(f"`n_channels` = {n_channels!r}: expected a positive integer")
        if not (isinstance(sample_time, (int, float)) and not isinstance(sample_time, bool)
                and sample_time > 0 and math.isfinite(sample_time)):
            raise ValueError(f"`sample_time` = {sample_time!r}: expected a positive number of seconds")
        p, ts = int(n_channels), float(sample_time)
        self.n_channels, self.sample_time = p, ts
        self.lookback = _per_channel(lookback, p, "lookback", strict=True)
        self.hold = _per_channel(hold, p, "hold")
        self.blend = _per_channel(blend, p, "blend")
        self.memory = _per_channel(memory, p, "memory")
        self.resume_tolerance = _per_channel(resume_tolerance, p, "resume_tolerance")
        self.line_threshold = _per_channel(line_threshold, p, "line_threshold", strict=True, allow_inf=True)
        self.line_min = _per_channel(line_min, p, "line_min")
        self.idle_tau = None if idle_tau is None else _per_channel(idle_tau, p, "idle_tau")
        w = np.round(self.lookback / ts)
        if np.any(w < 1):
            raise ValueError(f"`lookback` = {self.lookback.tolist()}: must be at least one sample ({ts} s)")
        self._W, self._H = w, np.round(self.hold / ts)
        self._n0, self._M, self._n_line = self.blend / ts, self.memory / ts, self.line_min / ts
        self._z = np.where(np.isinf(self.line_threshold), 1e300, self.line_threshold)
        tau = np.zeros(p) if self.idle_tau is None else self.idle_tau
        self._a_idle = np.where(tau > 0, np.exp(-ts / np.maximum(tau, 1e-300)), 0.0)
        self._use_idle = np.full(p, self.idle_tau is not None)
        self.track_tau = _per_channel(track_tau, p, "track_tau")
        self.track_threshold = _per_channel(track_threshold, p, "track_threshold", strict=True, allow_inf=True)
        self._a_track = np.where(self.track_tau > 0, np.exp(-ts / np.maximum(self.track_tau, 1e-300)), 0.0)
        self._h_track = np.where(np.isinf(self.track_threshold), 1e300, self.track_threshold)
        self.fallback_tau = _per_channel(fallback_tau, p, "fallback_tau")
        self.fallback_window = _per_channel(fallback_window, p, "fallback_window")
        self.fallback_threshold = _per_channel(fallback_threshold, p, "fallback_threshold", strict=True,
                                               allow_inf=True)
        self._a_base = self._decay(self.fallback_tau, ts)
        self._a_fit = self._decay(self.fallback_window, ts)
        self._h_fit2 = np.where(np.isinf(self.fallback_threshold), 1e300, self.fallback_threshold ** 2)
        if not isinstance(fallback_latch, (bool, np.bool_)):
            raise ValueError(f"`fallback_latch` = {fallback_latch!r}: expected true or false")
        self.fallback_latch = bool(fallback_latch)
        self._latch = np.full(p, self.fallback_latch)
        self._ring_len = int(w.max()) + 1
        self._state = np.zeros((len(_STATE), p))
        self._ring_r = np.zeros((self._ring_len, p))
        self._ring_dr = np.zeros((self._ring_len, p))
        self._ptr = np.zeros(1, dtype=np.int64)

    @staticmethod
    def _decay(tau: np.ndarray, ts: float) -> np.ndarray:
        """``a = exp(−T_s/τ)`` of ``y ← a y + (1 − a) x`` (``0`` for ``τ = 0``)."""
        return np.where(tau > 0, np.exp(-ts / np.maximum(tau, 1e-300)), 0.0)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], n_channels: int, sample_time: float) -> "JumpTrackingEstimate":
        """Build from the monitor file's ``estimate`` section (``kind: jump``; class docstring)."""
        if not isinstance(cfg, Mapping):
            raise ValueError(f"`estimate`: expected a mapping, got {type(cfg).__name__}")
        unknown = sorted(set(cfg) - set(_KEYS))
        if unknown:
            raise ValueError(f"`estimate`: unknown key(s) {unknown}; expected {list(_KEYS)}")
        if cfg.get("kind") != KIND:
            raise ValueError(f"`estimate.kind` = {cfg.get('kind')!r}: expected {KIND!r}")
        try:
            return cls(n_channels, sample_time, **{k: v for k, v in cfg.items() if k != "kind"})
        except ValueError as exc:
            msg = str(exc)
            for k in _PARAMS:
                msg = msg.replace(f"`{k}`", f"`estimate.{k}`", 1)
            raise ValueError(msg) from None

    def to_config(self) -> dict:
        cfg: dict[str, Any] = {"kind": KIND}
        for k in _PARAMS:
            v = getattr(self, k)
            cfg[k] = v if v is None or isinstance(v, bool) else [float(x) for x in v]
        return cfg

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """No segment, estimate zero, empty history."""
        self._state[...] = 0.0
        self._ring_r[...] = 0.0
        self._ring_dr[...] = 0.0
        self._ptr[0] = 0

    def get_state(self) -> dict:
        return {"state": self._state.tolist(), "ring_r": self._ring_r.tolist(),
                "ring_dr": self._ring_dr.tolist(), "ptr": int(self._ptr[0])}

    def set_state(self, state: Mapping[str, Any]) -> None:
        # in place; a wrong size raises instead of silently changing the shape
        self._state[...] = np.array(state["state"], dtype=float).reshape(self._state.shape)
        self._ring_r[...] = np.array(state["ring_r"], dtype=float).reshape(self._ring_r.shape)
        self._ring_dr[...] = np.array(state["ring_dr"], dtype=float).reshape(self._ring_dr.shape)
        self._ptr[0] = int(state["ptr"]) % self._ring_len

    # -- processing ----------------------------------------------------------------------
    def batch(self, X: np.ndarray, residual: np.ndarray, flags: np.ndarray) -> np.ndarray:
        """Estimates for a block: fault signal ``X``, residual and flags, each (K, p); the
        state advances by K samples."""
        p = self.n_channels
        X = np.ascontiguousarray(X, dtype=float)
        R = np.ascontiguousarray(residual, dtype=float)
        F = np.ascontiguousarray(flags, dtype=np.bool_)
        for name, a in (("fault signal", X), ("residual", R), ("flags", F)):
            if a.ndim != 2 or a.shape[1] != p or a.shape[0] != X.shape[0]:
                raise ValueError(f"fault estimate {name}: shape {a.shape}, expected ({X.shape[0]}, {p})")
        return jump_track(X, R, F, self._W, self._H, self._n0, self._M, self.resume_tolerance, self._z,
                          self._n_line, self._a_idle, self._use_idle, self._a_track, self._h_track, self._a_base,
                          self._a_fit, self._h_fit2, self._latch, self._state, self._ring_r, self._ring_dr, self._ptr)

    def step(self, x: np.ndarray, residual: np.ndarray, flags: np.ndarray) -> np.ndarray:
        """Estimate for one sample (each argument (p,)): the batch kernel on one sample."""
        return self.batch(np.asarray(x, dtype=float).reshape(1, -1), np.asarray(residual, dtype=float).reshape(1, -1),
                          np.asarray(flags, dtype=bool).reshape(1, -1))[0]
