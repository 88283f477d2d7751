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
def decide(S, T, k_req, release, latch, warn_ratio, exceed, ring, rpos, counts, latched):
    """Threshold test with hysteresis, k-of-n persistence and optional latching.

    Per channel j and sample k:

    * exceedance with hysteresis: ``e = s > T`` if ``e(k−1)`` was false, else ``s > release·T``;
    * persistence: ``c = (#{e over the last n samples} ≥ k_req)``, ``n = ring.shape[0]``;
    * latching: ``d = c or (latch and d(k−1))`` (cleared only by a reset);
    * level: 2 (ERROR) if d, 1 (WARN) if ``s > warn_ratio·T``, else 0 (OK).
    """
    K, p = S.shape
    n = ring.shape[0]
    D = np.empty((K, p), dtype=np.bool_)
    L = np.empty((K, p), dtype=np.int8)
    for k in range(K):
        i = rpos[0]
        for j in range(p):
            s = S[k, j]
            t = T[k, j]
            if exceed[j]:
                e = s > release[j] * t
            else:
                e = s > t
            exceed[j] = e
            counts[j] += np.int64(e) - np.int64(ring[i, j])
            ring[i, j] = e
            d = counts[j] >= k_req
            if latch:
                d = d or latched[j]
                latched[j] = d
            D[k, j] = d
            if d:
                L[k, j] = 2
            elif s > warn_ratio * t:
                L[k, j] = 1
            else:
                L[k, j] = 0
        i += 1
        rpos[0] = 0 if i == n else i
    return D, L
