"""Compiled (numba) recursions of the residual-evaluation layer.

Every kernel takes a block of samples ``X`` of shape ``(K, p)`` and *mutable* state arrays,
advances the state in place sample by sample, and returns the outputs for the block.  The
streaming ``step`` of every evaluation object calls the very same kernel on a block of one
sample, so the streaming and batch paths perform identical floating-point operations in the
identical order and agree bit for bit (no ``fastmath``: no re-association, no contraction).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def lowpass(X, a, state):
    """First-order low pass ``y ← a y + (1 − a) x`` per column; ``a = exp(−T_s/τ)``."""
    K, p = X.shape
    Y = np.empty((K, p))
    for k in range(K):
        for j in range(p):
            s = a[j] * state[j] + (1.0 - a[j]) * X[k, j]
            state[j] = s
            Y[k, j] = s
    return Y


@njit(cache=True)
def absolute(X):
    K, p = X.shape
    Y = np.empty((K, p))
    for k in range(K):
        for j in range(p):
            Y[k, j] = abs(X[k, j])
    return Y


@njit(cache=True)
def moving_rms(X, buf, sumsq, pos):
    """RMS over the last ``n = buf.shape[0]`` samples (fewer at the start).

    ``pos[0]`` is the ring position, ``pos[1]`` the number of samples seen (capped at n).
    The running sum of squares is recomputed from the buffer every time the ring wraps, so
    rounding error cannot accumulate over long records.
    """
    K, p = X.shape
    n = buf.shape[0]
    Y = np.empty((K, p))
    for k in range(K):
        i = pos[0]
        for j in range(p):
            x2 = X[k, j] * X[k, j]
            sumsq[j] += x2 - buf[i, j]
            buf[i, j] = x2
        i += 1
        if i == n:
            i = 0
            for j in range(p):
                s = 0.0
                for m in range(n):
                    s += buf[m, j]
                sumsq[j] = s
        pos[0] = i
        if pos[1] < n:
            pos[1] += 1
        cnt = pos[1]
        for j in range(p):
            v = sumsq[j] / cnt
            Y[k, j] = np.sqrt(v) if v > 0.0 else 0.0
    return Y


@njit(cache=True)
def narendra(X, alpha, beta, gamma, re):
    """Narendra–Balakrishnan index ``θ = α|r| + β re`` with ``re ← γ re + |r|``."""
    K, p = X.shape
    Y = np.empty((K, p))
    for k in range(K):
        for j in range(p):
            ax = abs(X[k, j])
            re[j] = gamma[j] * re[j] + ax
            Y[k, j] = alpha[j] * ax + beta[j] * re[j]
    return Y


@njit(cache=True)
def cusum(X, bias, scale, drift, gp, gm):
    """Two-sided CUSUM on ``z = (x − bias)/scale``: ``g⁺ ← max(0, g⁺ + z − ν)``,
    ``g⁻ ← max(0, g⁻ − z − ν)``; statistic ``max(g⁺, g⁻)`` (Page 1954; Basseville &
    Nikiforov 1993, §2.2)."""
    K, p = X.shape
    Y = np.empty((K, p))
    for k in range(K):
        for j in range(p):
            z = (X[k, j] - bias[j]) / scale[j]
            a = gp[j] + z - drift[j]
            b = gm[j] - z - drift[j]
            gp[j] = a if a > 0.0 else 0.0
            gm[j] = b if b > 0.0 else 0.0
            Y[k, j] = gp[j] if gp[j] > gm[j] else gm[j]
    return Y


@njit(cache=True)
def activity(U, idx, a_smooth, lam, inv_ts, us, up, act, started):
    """Input-activity envelopes ``a_j(k) = max(λ_j a_j(k−1), ‖Δu_s(k)‖_∞ / T_s)`` where ``u_s``
    is the first-order smoothed input (``a_smooth = exp(−T_s/τ_s)``) and ``λ_j = exp(−T_s/τ_d,j)``
    (one decay per output channel; ``act`` and the result have one column per channel).

    ``started[0]`` is 0 until the first sample initialises the smoother (no spurious jump).
    """
    K = U.shape[0]
    m = idx.shape[0]
    p = lam.shape[0]
    A = np.empty((K, p))
    for k in range(K):
        d = 0.0
        if started[0] == 0:
            for q in range(m):
                us[q] = U[k, idx[q]]
                up[q] = us[q]
            started[0] = 1
        else:
            for q in range(m):
                us[q] = a_smooth * us[q] + (1.0 - a_smooth) * U[k, idx[q]]
                dq = abs(us[q] - up[q]) * inv_ts
                up[q] = us[q]
                if dq > d:
                    d = dq
        for j in range(p):
            v = lam[j] * act[j]
            act[j] = v if v > d else d
            A[k, j] = act[j]
    return A


@njit(cache=True)
def noise_level(X, level, eta, margin, m, prev, started):
    """Robust online noise level of the fault signal and the threshold scale it sets.

    Per channel j with a calibrated level ``c_j > 0`` (channels with ``c_j = 0`` are left
    alone: ratio NaN, scale 1), a sign-driven tracker of the median of ``|Δx_j|``::

        d(k) = |x_j(k) − x_j(k−1)|
        m_j(k) = m_j(k−1) + η c_j   if d(k) > m_j(k−1)
                 max(0, m_j(k−1) − η c_j)   if d(k) < m_j(k−1),   else m_j(k−1)
        ρ_j(k) = m_j(k) / c_j,   g_j(k) = max(1, ρ_j(k) / margin)

    (a stochastic-approximation median: its fixed point is where ``d`` is above ``m`` as
    often as below).  ``m`` starts at ``c`` (reset); ``started[0]`` is 0 until the first
    sample sets ``x(k−1)``.  A NaN sample moves nothing.  Returns ``(G, Z)``: the scale ``g``
    and the ratio ``ρ``, both (K, p).
    """
    K, p = X.shape
    G = np.ones((K, p))
    Z = np.empty((K, p))
    for k in range(K):
        first = started[0] == 0
        started[0] = 1
        for j in range(p):
            c = level[j]
            if c > 0.0:
                if not first:
                    d = abs(X[k, j] - prev[j])
                    if d > m[j]:
                        m[j] += eta * c
                    elif d < m[j]:
                        v = m[j] - eta * c
                        m[j] = v if v > 0.0 else 0.0
                prev[j] = X[k, j]
                r = m[j] / c
                Z[k, j] = r
                if r > margin:
                    G[k, j] = r / margin
            else:
                Z[k, j] = np.nan
    return G, Z


# Rows of the per-channel integer decision state ``dstate`` (shape (DS_ROWS, p)) of
# :func:`decide` and :func:`evaluate`: consecutive samples below the release level while
# detected, ERROR episodes so far, length of the current (or last) episode, its length up to
# its last sample with the raw flag on, samples of it with the raw flag on, raw bursts in it
# (rising edges of the raw flag), the previous raw flag.
DS_QUIET, DS_EPISODES, DS_EP_LEN, DS_EP_SPAN, DS_EP_ON, DS_BURSTS, DS_PREV_RAW, DS_ROWS = range(8)


@njit(cache=True)
def decide(S, T, k_req, release, latch, hold_n, warn_ratio, exceed, ring, rpos, counts, latched, dstate):
    """Threshold test with hysteresis, k-of-n persistence, latching and episode bookkeeping.

    Per channel j and sample k:

    * exceedance with hysteresis: ``e = s > T`` if ``e(k−1)`` was false, else ``s > release·T``;
    * persistence (the raw flag): ``c = (#{e over the last n samples} ≥ k_req)``,
      ``n = ring.shape[0]``;
    * latching: without ``latch`` ``d = c``; with it ``d = c or d(k−1)``, cleared by a reset
      when ``hold_n = 0``, or by itself once ``s ≤ release·T`` has held for ``hold_n``
      consecutive samples with ``c`` false (a NaN statistic never counts as below);
    * level: 2 (ERROR) if d, 1 (WARN) if ``s > warn_ratio·T``, else 0 (OK);
    * episodes: a rising edge of ``d`` starts an ERROR episode (``dstate[DS_EPISODES]`` counts
      them); within it ``DS_EP_LEN`` counts samples, ``DS_EP_SPAN`` is ``DS_EP_LEN`` at the
      last sample with ``c`` on, ``DS_EP_ON`` counts the samples with ``c`` on and
      ``DS_BURSTS`` the rising edges of ``c`` (1 for a persistent fault, one per pulse for an
      intermittent one held by the latch).

    Returns ``(D, L, R, N, Y)``: detection, level, raw flag ``c``, episode count and episode
    duty ``DS_EP_ON / DS_EP_SPAN`` (the release hold does not count; 0 before the first
    episode), all (K, p).
    """
    K, p = S.shape
    n = ring.shape[0]
    D = np.empty((K, p), dtype=np.bool_)
    L = np.empty((K, p), dtype=np.int8)
    R = np.empty((K, p), dtype=np.bool_)
    N = np.empty((K, p), dtype=np.int64)
    Y = np.empty((K, p))
    for k in range(K):
        i = rpos[0]
        for j in range(p):
            s = S[k, j]
            t = T[k, j]
            # written as "not below" so that a NaN statistic or threshold counts as exceeding
            if exceed[j]:
                e = not (s <= release[j] * t)
            else:
                e = not (s <= t)
            exceed[j] = e
            counts[j] += np.int64(e) - np.int64(ring[i, j])
            ring[i, j] = e
            c = counts[j] >= k_req
            d = c
            if latch and latched[j] and not c:
                d = True
                if hold_n > 0:
                    if s <= release[j] * t:
                        dstate[DS_QUIET, j] += 1
                    else:
                        dstate[DS_QUIET, j] = 0
                    if dstate[DS_QUIET, j] >= hold_n:
                        d = False
            if c or not d:
                dstate[DS_QUIET, j] = 0
            if d and not latched[j]:
                dstate[DS_EPISODES, j] += 1
                dstate[DS_EP_LEN, j] = 0
                dstate[DS_EP_SPAN, j] = 0
                dstate[DS_EP_ON, j] = 0
                dstate[DS_BURSTS, j] = 0
            if d:
                dstate[DS_EP_LEN, j] += 1
                if c:
                    dstate[DS_EP_ON, j] += 1
                    dstate[DS_EP_SPAN, j] = dstate[DS_EP_LEN, j]
                    if dstate[DS_PREV_RAW, j] == 0:
                        dstate[DS_BURSTS, j] += 1
            dstate[DS_PREV_RAW, j] = np.int64(c)
            latched[j] = d
            D[k, j] = d
            R[k, j] = c
            N[k, j] = dstate[DS_EPISODES, j]
            Y[k, j] = dstate[DS_EP_ON, j] / dstate[DS_EP_SPAN, j] if dstate[DS_EP_SPAN, j] > 0 else 0.0
            if d:
                L[k, j] = 2
            elif not (s <= warn_ratio * t):
                L[k, j] = 1
            else:
                L[k, j] = 0
        i += 1
        rpos[0] = 0 if i == n else i
    return D, L, R, N, Y


# -- fused evaluator (signal → threshold → decision → pattern) ------------------------------
# Signal and threshold codes of :func:`evaluate` (set by the classes' ``_FUSED_CODE``).
SIG_ABS, SIG_LOWPASS, SIG_RMS, SIG_NARENDRA, SIG_CUSUM = 0, 1, 2, 3, 4
THR_FIXED, THR_ACTIVITY = 0, 1

# Layout of the packed integer array ``I`` of :func:`evaluate`: header fields, then the
# offsets (into ``F`` for floats, into ``I`` for integers) of every parameter/state vector.
(I_USE_PRE, I_SIG, I_THR, I_KREQ, I_LATCH, I_NRMS, I_M, I_NRING, I_HOLD, I_NOISE,
 O_PRE_A, O_PRE, O_S0, O_S1, O_S2, O_ST0, O_ST1, O_BUF, O_BASE, O_GAIN, O_LAM, O_US, O_UP, O_ACT,
 O_REL, O_SCAL, O_NZ_LEVEL, O_NZ_M, O_NZ_PREV,
 O_POS, O_STARTED, O_RPOS, O_COUNTS, O_IDX, O_DSTATE, O_NZ_STARTED, I_HEADER) = range(37)
N_F_VECS = O_POS - O_PRE_A        # float vectors (offsets into F)
N_I_VECS = I_HEADER - O_POS       # integer vectors (offsets into I)


@njit(cache=True)
def evaluate(X, U, F, I, B, Z):
    """:func:`evaluate_detail` without the per-sample decision details: ``(S, T, D, L, P)``;
    the noise ratio of a noise-adaptive threshold goes to ``Z`` ((K, p); (0, 0) when the
    evaluator has none)."""
    K, p = X.shape
    R = np.empty((0, 0), dtype=np.bool_)
    N = np.empty((0, 0), dtype=np.int64)
    Y = np.empty((0, 0))
    return _evaluate(X, U, F, I, B, False, R, N, Y, Z)


@njit(cache=True)
def evaluate_detail(X, U, F, I, B, Z):
    """:func:`evaluate` plus the decision details of :func:`decide`: ``(S, T, D, L, P, R, N, Y)``
    with the raw flag ``R``, the episode count ``N`` and the episode duty ``Y``, all (K, p)."""
    K, p = X.shape
    R = np.empty((K, p), dtype=np.bool_)
    N = np.empty((K, p), dtype=np.int64)
    Y = np.empty((K, p))
    S, T, D, L, P = _evaluate(X, U, F, I, B, True, R, N, Y, Z)
    return S, T, D, L, P, R, N, Y


@njit(cache=True)
def _evaluate(X, U, F, I, B, detail, R, N, Y, Z):
    """The whole evaluation chain of one :class:`ResidualEvaluator` in one compiled loop.

    Performs, per sample and in the same order, exactly the floating-point operations of
    :func:`lowpass` (the pre-filter, if enabled), the selected signal kernel
    (:func:`absolute`, :func:`lowpass` + :func:`absolute`, :func:`moving_rms`,
    :func:`narendra`, :func:`cusum`), the threshold (fixed ``base``, or ``base + gain·a``
    with :func:`activity`), times the scale of :func:`noise_level` when ``I[I_NOISE]`` is set
    (which also raises an OK level to WARN while ``ρ > margin``), and :func:`decide`, so its results equal the stage-by-stage path
    bit for bit (no ``fastmath``).  Fusing them removes the per-stage dispatch and
    temporaries, which dominated the streaming step (one sample per call).

    All parameters and state live in three packed arrays (few arguments = cheap dispatch):
    ``F`` float64, ``I`` int64 (header and offsets ``I_*``/``O_*``, then the integer state),
    ``B`` bool (exceedance ``p``, persistence ring ``n_ring·p``, latches ``p``); the
    integer decision state ``dstate`` (``DS_ROWS·p``, rows ``DS_*``) is in ``I``.  Signal
    vectors by kind: lowpass ``s0 = a``, ``st0 = y``; moving_rms ``buf``, ``st0 = Σx²``,
    ``pos``; narendra ``s0, s1, s2 = α, β, γ``, ``st0 = re``; cusum ``s0, s1, s2 = bias,
    scale, drift``, ``st0, st1 = g⁺, g⁻``.  ``F[O_SCAL:+5]`` = smoother coefficient,
    ``1/T_s``, warn ratio, noise tracker step ``η`` and margin; noise vectors ``c``, ``m``,
    ``x(k−1)`` at ``O_NZ_*``, its started flag in ``I``.

    Returns ``(S, T, D, L, P)``: statistic, threshold, detection, level (K, p) and the
    detection bit pattern ``Σ_j d_j 2^j`` (K,), the index of the isolation lookup tables.
    """
    K, p = X.shape
    use_pre = I[I_USE_PRE] != 0
    sig = I[I_SIG]
    thr = I[I_THR]
    k_req = I[I_KREQ]
    latch = I[I_LATCH] != 0
    n_rms = I[I_NRMS]
    m = I[I_M]
    n_ring = I[I_NRING]
    hold_n = I[I_HOLD]
    o_pa, o_pre, o_s0, o_s1, o_s2 = I[O_PRE_A], I[O_PRE], I[O_S0], I[O_S1], I[O_S2]
    o_st0, o_st1, o_buf = I[O_ST0], I[O_ST1], I[O_BUF]
    o_base, o_gain, o_lam, o_us, o_up, o_act = I[O_BASE], I[O_GAIN], I[O_LAM], I[O_US], I[O_UP], I[O_ACT]
    o_rel, o_sc = I[O_REL], I[O_SCAL]
    o_pos, o_started, o_rpos, o_counts, o_idx = I[O_POS], I[O_STARTED], I[O_RPOS], I[O_COUNTS], I[O_IDX]
    o_ds = I[O_DSTATE]
    noise = I[I_NOISE] != 0
    o_nzc, o_nzm, o_nzp, o_nzs = I[O_NZ_LEVEL], I[O_NZ_M], I[O_NZ_PREV], I[O_NZ_STARTED]
    a_smooth = F[o_sc]
    inv_ts = F[o_sc + 1]
    warn_ratio = F[o_sc + 2]
    eta = F[o_sc + 3]
    margin = F[o_sc + 4]
    o_ring = p
    o_latched = p + n_ring * p
    S = np.empty((K, p))
    T = np.empty((K, p))
    D = np.empty((K, p), dtype=np.bool_)
    L = np.empty((K, p), dtype=np.int8)
    P = np.zeros(K, dtype=np.int64)
    xs = np.empty(p)
    noisy = np.zeros(p, dtype=np.bool_)
    for k in range(K):
        # pre-filter (signed first-order low pass, as `lowpass`)
        for j in range(p):
            if use_pre:
                v = F[o_pa + j] * F[o_pre + j] + (1.0 - F[o_pa + j]) * X[k, j]
                F[o_pre + j] = v
                xs[j] = v
            else:
                xs[j] = X[k, j]
        # evaluation signal
        if sig == 0:        # absolute
            for j in range(p):
                S[k, j] = abs(xs[j])
        elif sig == 1:      # lowpass + absolute
            for j in range(p):
                a = F[o_s0 + j]
                v = a * F[o_st0 + j] + (1.0 - a) * xs[j]
                F[o_st0 + j] = v
                S[k, j] = abs(v)
        elif sig == 2:      # moving_rms
            i = I[o_pos]
            for j in range(p):
                x2 = xs[j] * xs[j]
                F[o_st0 + j] += x2 - F[o_buf + i * p + j]
                F[o_buf + i * p + j] = x2
            i += 1
            if i == n_rms:
                i = 0
                for j in range(p):
                    acc = 0.0
                    for q in range(n_rms):
                        acc += F[o_buf + q * p + j]
                    F[o_st0 + j] = acc
            I[o_pos] = i
            if I[o_pos + 1] < n_rms:
                I[o_pos + 1] += 1
            cnt = I[o_pos + 1]
            for j in range(p):
                v = F[o_st0 + j] / cnt
                S[k, j] = np.sqrt(v) if v > 0.0 else 0.0
        elif sig == 3:      # narendra
            for j in range(p):
                ax = abs(xs[j])
                F[o_st0 + j] = F[o_s2 + j] * F[o_st0 + j] + ax
                S[k, j] = F[o_s0 + j] * ax + F[o_s1 + j] * F[o_st0 + j]
        else:               # cusum
            for j in range(p):
                z = (xs[j] - F[o_s0 + j]) / F[o_s1 + j]
                a = F[o_st0 + j] + z - F[o_s2 + j]
                b = F[o_st1 + j] - z - F[o_s2 + j]
                F[o_st0 + j] = a if a > 0.0 else 0.0
                F[o_st1 + j] = b if b > 0.0 else 0.0
                S[k, j] = F[o_st0 + j] if F[o_st0 + j] > F[o_st1 + j] else F[o_st1 + j]
        # threshold
        if thr == 0:
            for j in range(p):
                T[k, j] = F[o_base + j]
        else:               # activity envelope (as `activity`), then base + gain·a
            d = 0.0
            if I[o_started] == 0:
                for q in range(m):
                    F[o_us + q] = U[k, I[o_idx + q]]
                    F[o_up + q] = F[o_us + q]
                I[o_started] = 1
            else:
                for q in range(m):
                    F[o_us + q] = a_smooth * F[o_us + q] + (1.0 - a_smooth) * U[k, I[o_idx + q]]
                    dq = abs(F[o_us + q] - F[o_up + q]) * inv_ts
                    F[o_up + q] = F[o_us + q]
                    if dq > d:
                        d = dq
            for j in range(p):
                v = F[o_lam + j] * F[o_act + j]
                F[o_act + j] = v if v > d else d
                T[k, j] = F[o_base + j] + F[o_gain + j] * F[o_act + j]
        # noise-adaptive scale (as `noise_level`, on the fault signal before the pre-filter)
        if noise:
            first = I[o_nzs] == 0
            I[o_nzs] = 1
            for j in range(p):
                c = F[o_nzc + j]
                noisy[j] = False
                if c > 0.0:
                    if not first:
                        d = abs(X[k, j] - F[o_nzp + j])
                        if d > F[o_nzm + j]:
                            F[o_nzm + j] += eta * c
                        elif d < F[o_nzm + j]:
                            v = F[o_nzm + j] - eta * c
                            F[o_nzm + j] = v if v > 0.0 else 0.0
                    F[o_nzp + j] = X[k, j]
                    r = F[o_nzm + j] / c
                    Z[k, j] = r
                    if r > margin:
                        T[k, j] = T[k, j] * (r / margin)
                        noisy[j] = True
                else:
                    Z[k, j] = np.nan
        # decision (as `decide`)
        i = I[o_rpos]
        pat = 0
        for j in range(p):
            s = S[k, j]
            t = T[k, j]
            # "not below": a NaN statistic or threshold exceeds (a non-finite test is never OK)
            if B[j]:
                e = not (s <= F[o_rel + j] * t)
            else:
                e = not (s <= t)
            B[j] = e
            I[o_counts + j] += np.int64(e) - np.int64(B[o_ring + i * p + j])
            B[o_ring + i * p + j] = e
            c = I[o_counts + j] >= k_req
            dd = c
            o_q = o_ds + DS_QUIET * p + j
            if latch and B[o_latched + j] and not c:
                dd = True
                if hold_n > 0:
                    if s <= F[o_rel + j] * t:
                        I[o_q] += 1
                    else:
                        I[o_q] = 0
                    if I[o_q] >= hold_n:
                        dd = False
            if c or not dd:
                I[o_q] = 0
            o_len = o_ds + DS_EP_LEN * p + j
            o_span = o_ds + DS_EP_SPAN * p + j
            o_on = o_ds + DS_EP_ON * p + j
            o_prev = o_ds + DS_PREV_RAW * p + j
            if dd and not B[o_latched + j]:
                I[o_ds + DS_EPISODES * p + j] += 1
                I[o_len] = 0
                I[o_span] = 0
                I[o_on] = 0
                I[o_ds + DS_BURSTS * p + j] = 0
            if dd:
                I[o_len] += 1
                if c:
                    I[o_on] += 1
                    I[o_span] = I[o_len]
                    if I[o_prev] == 0:
                        I[o_ds + DS_BURSTS * p + j] += 1
            I[o_prev] = np.int64(c)
            B[o_latched + j] = dd
            D[k, j] = dd
            if detail:
                R[k, j] = c
                N[k, j] = I[o_ds + DS_EPISODES * p + j]
                Y[k, j] = I[o_on] / I[o_span] if I[o_span] > 0 else 0.0
            if dd:
                L[k, j] = 2
                if j < 63:
                    pat |= np.int64(1) << j
            elif not (s <= warn_ratio * t) or noisy[j]:
                L[k, j] = 1
            else:
                L[k, j] = 0
        i += 1
        I[o_rpos] = 0 if i == n_ring else i
        P[k] = pat
    return S, T, D, L, P


@njit(cache=True)
def evaluate_one(x, u, F, I, B, Z):
    """:func:`evaluate` on one sample ``x`` (p,), ``u`` (m,) → ``(s, τ, d, level, pattern)``
    (the streaming step: the same loop as the batch, on a block of one; ``Z`` (1, p) or
    (0, 0))."""
    S, T, D, L, P = evaluate(x.reshape((1, x.shape[0])), u.reshape((1, u.shape[0])), F, I, B, Z)
    return S[0], T[0], D[0], L[0], P[0]
