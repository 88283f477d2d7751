"""numba kernels of the PI multiobserver (see :mod:`fdi_monitor.observers.pi_multiobserver`).

Two per-sample routines implement eq. (32) with the validity sources of SPEC B.6/A.7:

* ``_core_diag`` — channel-decoupled models (SPEC B.5, eq. 33): every matrix diagonal, so each
  output channel is a scalar recursion per local model;
* ``_core_general`` — heterogeneous, coupled local models stored as zero-padded blocks.

The streaming kernels (``step_*``) and the batch kernels (``batch_*``) call the *same* routine,
so a step loop and a batch give the same arithmetic.  Nothing is allocated per sample: the
temporaries live in a work array (the tail of the streaming output buffer, or one array per
batch).  Parameters are packed by the observer into one float array ``fp`` and one integer
array ``ip`` (layout below) so that a streaming call has few arguments to unbox.

``ip`` header: N, p, m, l, n_max, n_total, d (validity signals), mode (0 given, 1 membership,
2 adaptive), form (0 exponential, 1 simple, 2 reinforced), compensate, filter, square M; then
dims (N), offsets (N+1), signal is-output flags (d), signal indices (d).

``fp``: dynamics (diag: a, b, c, D, e, kp (N×p each, b N×p×m), ki, m (p);  general: A, B, C, D,
E, K_P padded to n_max, K_I, M), then σ (p), centres (N×d), z_min (d), z_max (d), and
[denominator floor, low-pass λ, Gaussian α].

State ``st``: x̂ (n_total), f̂ (l), V̂(k−1) (N), guard counter, sample counter.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import float64, int64

H_N, H_P, H_M, H_L, H_NMAX, H_NTOT, H_D, H_MODE, H_FORM, H_COMP, H_FILT, H_SQM = range(12)
HEADER = 16
MODE = {"given": 0, "membership": 1, "adaptive": 2}
FORM = {"exponential": 0, "simple": 1, "reinforced": 2}

_f1 = float64[::1]
_f2 = float64[:, ::1]
_i1 = int64[::1]


def work_size(N: int, p: int, nmax: int) -> int:
    """Length of the work array: yl, ylc (N·p each), mf, innov (p), rho2, num, q (N), xn (n_max)."""
    return 2 * N * p + 2 * p + 3 * N + nmax


def out_size(ntot: int, p: int, l: int, ls: int, N: int) -> int:
    return ntot + 2 * p + l + ls + N


# ----------------------------------------------------------------------------------------
# validity pieces
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _gaussian(u, y, ip, cent, zmin, zmax, galpha, N, d, V):
    """Normalised Chiu memberships (same arithmetic as GaussianValidity.validities)."""
    base = HEADER + 2 * N + 1
    best = -np.inf
    for i in range(N):
        s = 0.0
        for j in range(d):
            idx = ip[base + d + j]
            raw = y[idx] if ip[base + j] == 1 else u[idx]
            z = (raw - zmin[j]) / (zmax[j] - zmin[j])
            diff = z - cent[i, j]
            s += diff * diff
        V[i] = -galpha * s
        if V[i] > best:
            best = V[i]
    tot = 0.0
    for i in range(N):
        V[i] = math.exp(V[i] - best)
        tot += V[i]
    for i in range(N):
        V[i] = V[i] / tot


@numba.njit(cache=True)
def _adaptive(y, yl, sigma, form, floor, has_filt, lam, vprev, N, p, V, ws, o):
    """SPEC B.6 adaptive validities into ``V`` from local outputs ``yl`` (flat N·p); returns 1
    when the denominator guard held ``vprev``.  ``ws[o:o+3N]`` is scratch."""
    if N == 1:
        V[0] = 1.0
        return 0
    rho2 = ws[o:o + N]
    num = ws[o + N:o + 2 * N]
    q = ws[o + 2 * N:o + 3 * N]
    for i in range(N):
        s = 0.0
        for j in range(p):
            t = (y[j] - yl[i * p + j]) / sigma[j]
            s += t * t
        rho2[i] = s
    den = 0.0
    if form == 0:
        for i in range(N):
            q[i] = -math.expm1(-rho2[i])
        for i in range(N):
            pr = 1.0
            for j in range(N):
                if j != i:
                    pr *= q[j]
            num[i] = pr
            den += pr
    elif form == 1:
        for i in range(N):
            den += math.sqrt(rho2[i])
        for i in range(N):
            num[i] = (den - math.sqrt(rho2[i])) / (N - 1)
    else:
        s = 0.0
        for i in range(N):
            s += math.sqrt(rho2[i])
        if s < floor:
            for i in range(N):
                V[i] = vprev[i]
            return 1
        for i in range(N):
            q[i] = (1.0 - math.sqrt(rho2[i]) / s) / (N - 1)
        for i in range(N):
            pr = q[i]
            for j in range(N):
                if j != i:
                    pr *= 1.0 - q[j]
            num[i] = pr
            den += pr
    if not den >= floor or den == 0.0:
        for i in range(N):
            V[i] = vprev[i]
        return 1
    for i in range(N):
        raw = num[i] / den
        V[i] = vprev[i] + lam * (raw - vprev[i]) if has_filt else raw
    return 0


@numba.njit(cache=True)
def _validity_params(fp, o, N, p, d):
    sigma = fp[o:o + p]
    o += p
    cent = fp[o:o + N * d].reshape((N, d))
    o += N * d
    zmin = fp[o:o + d]
    o += d
    zmax = fp[o:o + d]
    o += d
    return sigma, cent, zmin, zmax, fp[o], fp[o + 1], fp[o + 2]


@numba.njit(cache=True)
def _validities(ip, u, y, vg, yl, mf, sigma, cent, zmin, zmax, floor, lam, galpha, st, vo, ws, N, p, d, ntot, l):
    """V(k) into ``vo`` from the configured source; counts guard holds in the state."""
    mode = ip[H_MODE]
    if mode == 0:
        for i in range(N):
            vo[i] = vg[i]
    elif mode == 1:
        _gaussian(u, y, ip, cent, zmin, zmax, galpha, N, d, vo)
    else:
        vprev = st[ntot + l:ntot + l + N]
        if ip[H_COMP] == 1:
            ylc = ws[N * p:2 * N * p]
            for i in range(N):
                for j in range(p):
                    ylc[i * p + j] = yl[i * p + j] + mf[j]
        else:
            ylc = yl
        st[ntot + l + N] += _adaptive(y, ylc, sigma, ip[H_FORM], floor, ip[H_FILT] == 1, lam,
                                      vprev, N, p, vo, ws, 2 * N * p + 2 * p)


# ----------------------------------------------------------------------------------------
# decoupled (diagonal) models
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True)
def params_diag(fp, ip):
    N = ip[H_N]
    p = ip[H_P]
    m = ip[H_M]
    d = ip[H_D]
    o = 0
    a = fp[o:o + N * p].reshape((N, p))
    o += N * p
    b = fp[o:o + N * p * m].reshape((N, p, m))
    o += N * p * m
    c = fp[o:o + N * p].reshape((N, p))
    o += N * p
    dd = fp[o:o + N * p].reshape((N, p))
    o += N * p
    e = fp[o:o + N * p].reshape((N, p))
    o += N * p
    kp = fp[o:o + N * p].reshape((N, p))
    o += N * p
    ki = fp[o:o + p]
    o += p
    mm = fp[o:o + p]
    o += p
    sigma, cent, zmin, zmax, floor, lam, galpha = _validity_params(fp, o, N, p, d)
    return a, b, c, dd, e, kp, ki, mm, sigma, cent, zmin, zmax, floor, lam, galpha


@numba.njit(cache=True)
def _core_diag(P, ip, st, u, y, vg, xo, yo, fo, ro, so, vo, ws):
    """One sample of eq. (32) for channel-decoupled models."""
    a, b, c, dd, e, kp, ki, mm, sigma, cent, zmin, zmax, floor, lam, galpha = P
    N = ip[H_N]
    p = ip[H_P]
    m = ip[H_M]
    d = ip[H_D]
    ntot = N * p
    yl = ws[0:N * p]
    mf = ws[2 * N * p:2 * N * p + p]
    innov = ws[2 * N * p + p:2 * N * p + 2 * p]
    for i in range(N):
        for j in range(p):
            yl[i * p + j] = c[i, j] * st[i * p + j]
    for j in range(p):
        mf[j] = mm[j] * st[ntot + j]
    _validities(ip, u, y, vg, yl, mf, sigma, cent, zmin, zmax, floor, lam, galpha, st, vo, ws, N, p, d, ntot, p)
    for j in range(p):
        yh = 0.0
        rs = 0.0
        for i in range(N):
            yh += vo[i] * (yl[i * p + j] + mf[j])
            rs += vo[i] * yl[i * p + j]
        yo[j] = yh
        innov[j] = y[j] - yh
        ro[j] = y[j] - rs
        so[j] = mf[j]
        fo[j] = st[ntot + j]
    for q in range(ntot):
        xo[q] = st[q]
    for i in range(N):
        for j in range(p):
            q = i * p + j
            s = dd[i, j] + a[i, j] * st[q]
            for r in range(m):
                s += b[i, j, r] * u[r]
            s += e[i, j] * st[ntot + j] + kp[i, j] * innov[j]
            st[q] = s
    for j in range(p):
        st[ntot + j] = st[ntot + j] + ki[j] * innov[j]
    for i in range(N):
        st[ntot + p + i] = vo[i]
    st[ntot + p + N + 1] += 1.0


# ----------------------------------------------------------------------------------------
# general (padded-block) models
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True)
def params_general(fp, ip):
    N = ip[H_N]
    p = ip[H_P]
    m = ip[H_M]
    l = ip[H_L]
    nm = ip[H_NMAX]
    d = ip[H_D]
    o = 0
    A = fp[o:o + N * nm * nm].reshape((N, nm, nm))
    o += N * nm * nm
    B = fp[o:o + N * nm * m].reshape((N, nm, m))
    o += N * nm * m
    C = fp[o:o + N * p * nm].reshape((N, p, nm))
    o += N * p * nm
    D = fp[o:o + N * nm].reshape((N, nm))
    o += N * nm
    E = fp[o:o + N * nm * l].reshape((N, nm, l))
    o += N * nm * l
    KP = fp[o:o + N * nm * p].reshape((N, nm, p))
    o += N * nm * p
    KI = fp[o:o + l * p].reshape((l, p))
    o += l * p
    Mm = fp[o:o + p * l].reshape((p, l))
    o += p * l
    sigma, cent, zmin, zmax, floor, lam, galpha = _validity_params(fp, o, N, p, d)
    return A, B, C, D, E, KP, KI, Mm, sigma, cent, zmin, zmax, floor, lam, galpha


@numba.njit(cache=True)
def _core_general(P, ip, st, u, y, vg, xo, yo, fo, ro, so, vo, ws):
    """One sample of eq. (32) for general local models."""
    A, B, C, D, E, KP, KI, Mm, sigma, cent, zmin, zmax, floor, lam, galpha = P
    N = ip[H_N]
    p = ip[H_P]
    m = ip[H_M]
    l = ip[H_L]
    ntot = ip[H_NTOT]
    d = ip[H_D]
    dims = ip[HEADER:HEADER + N]
    offs = ip[HEADER + N:HEADER + 2 * N + 1]
    yl = ws[0:N * p]
    mf = ws[2 * N * p:2 * N * p + p]
    innov = ws[2 * N * p + p:2 * N * p + 2 * p]
    xn = ws[2 * N * p + 2 * p + 3 * N:]
    for i in range(N):
        oi = offs[i]
        for j in range(p):
            s = 0.0
            for r in range(dims[i]):
                s += C[i, j, r] * st[oi + r]
            yl[i * p + j] = s
    for j in range(p):
        s = 0.0
        for r in range(l):
            s += Mm[j, r] * st[ntot + r]
        mf[j] = s
    _validities(ip, u, y, vg, yl, mf, sigma, cent, zmin, zmax, floor, lam, galpha, st, vo, ws, N, p, d, ntot, l)
    for j in range(p):
        yh = 0.0
        rs = 0.0
        for i in range(N):
            yh += vo[i] * (yl[i * p + j] + mf[j])
            rs += vo[i] * yl[i * p + j]
        yo[j] = yh
        innov[j] = y[j] - yh
        ro[j] = y[j] - rs
    if ip[H_SQM] == 1:
        for j in range(p):
            so[j] = mf[j]
    else:
        for r in range(l):
            so[r] = st[ntot + r]
    for r in range(ntot):
        xo[r] = st[r]
    for r in range(l):
        fo[r] = st[ntot + r]
    for i in range(N):
        oi = offs[i]
        for r in range(dims[i]):
            s = D[i, r]
            for q in range(dims[i]):
                s += A[i, r, q] * st[oi + q]
            for q in range(m):
                s += B[i, r, q] * u[q]
            for q in range(l):
                s += E[i, r, q] * st[ntot + q]
            for j in range(p):
                s += KP[i, r, j] * innov[j]
            xn[r] = s
        for r in range(dims[i]):
            st[oi + r] = xn[r]
    for r in range(l):
        s = st[ntot + r]
        for j in range(p):
            s += KI[r, j] * innov[j]
        st[ntot + r] = s
    for i in range(N):
        st[ntot + l + i] = vo[i]
    st[ntot + l + N + 1] += 1.0


# ----------------------------------------------------------------------------------------
# streaming and batch entry points
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _offsets(ip):
    ntot = ip[H_NTOT]
    p = ip[H_P]
    l = ip[H_L]
    ls = p if ip[H_SQM] == 1 else l
    o1 = ntot
    o2 = o1 + p
    o3 = o2 + l
    o4 = o3 + p
    o5 = o4 + ls
    return o1, o2, o3, o4, o5, o5 + ip[H_N]


@numba.njit(cache=True)
def _check(ip, u, y, vg, nbuf):
    """Sizes are checked here (numba does not bounds-check): 0 ok, 1 u, 2 y, 3 validities, 4 buffer."""
    if u.shape[0] != ip[H_M]:
        return 1
    if y.shape[0] != ip[H_P]:
        return 2
    if vg.shape[0] != ip[H_N]:
        return 3
    return 0


_STEP_SIG = int64(_f1, _i1, _f1, _f1, _f1, _f1, _f1)
_BATCH_SIG = int64(_f1, _i1, _f1, _f2, _f2, _f2, _f2, _f2, _f2, _f2, _f2, _f2, _f1)


@numba.njit(_STEP_SIG, cache=True)
def step_diag(fp, ip, st, u, y, vg, buf):
    rc = _check(ip, u, y, vg, buf.shape[0])
    if rc != 0:
        return rc
    o1, o2, o3, o4, o5, o6 = _offsets(ip)
    _core_diag(params_diag(fp, ip), ip, st, u, y, vg, buf[0:o1], buf[o1:o2], buf[o2:o3], buf[o3:o4],
               buf[o4:o5], buf[o5:o6], buf[o6:])
    return 0


@numba.njit(_STEP_SIG, cache=True)
def step_general(fp, ip, st, u, y, vg, buf):
    rc = _check(ip, u, y, vg, buf.shape[0])
    if rc != 0:
        return rc
    o1, o2, o3, o4, o5, o6 = _offsets(ip)
    _core_general(params_general(fp, ip), ip, st, u, y, vg, buf[0:o1], buf[o1:o2], buf[o2:o3],
                  buf[o3:o4], buf[o4:o5], buf[o5:o6], buf[o6:])
    return 0


@numba.njit(_BATCH_SIG, cache=True)
def batch_diag(fp, ip, st, U, Y, VG, X, YH, FH, R, S, VV, ws):
    P = params_diag(fp, ip)
    nv = VG.shape[0]
    for k in range(U.shape[0]):
        _core_diag(P, ip, st, U[k], Y[k], VG[k % nv], X[k], YH[k], FH[k], R[k], S[k], VV[k], ws)
    return 0


@numba.njit(_BATCH_SIG, cache=True)
def batch_general(fp, ip, st, U, Y, VG, X, YH, FH, R, S, VV, ws):
    P = params_general(fp, ip)
    nv = VG.shape[0]
    for k in range(U.shape[0]):
        _core_general(P, ip, st, U[k], Y[k], VG[k % nv], X[k], YH[k], FH[k], R[k], S[k], VV[k], ws)
    return 0
