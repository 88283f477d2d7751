"""numba kernels of the PI multiobserver (see :mod:`fdi_monitor.observers.pi_multiobserver`).

Two per-sample routines implement eq. (32) with the validity sources of docs/method.md §4.6, §3.4:

* ``_run_diag`` — channel-decoupled models (docs/method.md §4.2, eq. 33): every matrix diagonal, so once
  V(k) is known each output channel is a scalar recursion per local model, done in one fused
  pass per channel;
* ``_run_general`` — heterogeneous, coupled local models stored as zero-padded blocks.

The products Π_{j≠i} q_j of eq. (31) use prefix·suffix products (O(N)); they differ from the
reference's sequential products only by rounding (the tests hold them to 1e-12).

The streaming kernels (``step_*``) and the batch kernels (``batch_*``) call the *same* routine,
so a step loop and a batch give the same arithmetic.  For decoupled models the observer's
``run_batch`` uses :func:`batch_diag_sized`, the same body compiled with the model sizes as
constants (bit-identical results, ≈ 1.3× faster; docs/pi_observer.md "Speed").  Nothing is allocated and no array view is
created per sample (views cost reference-count updates): inputs are read as ``U[k * m + j]``, the
outputs of sample k are written to one row ``OUT[k] = [x̂ | ŷ | f̂ | R | fault signal | V]``, and
temporaries live in a work array at fixed offsets.  Parameters are packed by the observer into
one float array ``fp`` and one integer array ``ip`` (layout below) so that a streaming call has
few arguments to unbox.

``ip`` header: N, p, m, l, n_max, n_total, d (validity signals), mode (0 given, 1 membership,
2 adaptive), form (0 exponential, 1 simple, 2 reinforced), compensate, filter, square M, work
size; then
dims (N), offsets (N+1), signal is-output flags (d), signal indices (d).

``fp``: dynamics (diag: a, b, c, D, e, kp (N×p each, b N×p×m), ki, m (p);  general: A, B, C, D,
E, K_P padded to n_max, K_I, M), then 1/σ (p), centres (N×d), z_min (d), z_max (d), and
[denominator floor, low-pass λ, Gaussian α].

State ``st``: x̂ (n_total), f̂ (l), V̂(k−1) (N), guard counter, sample counter.

Streaming calls take one float array ``mem = [len(st), len(fp), len(ip), 0 | st | fp | ip]``
(``ip`` bit-cast into float64 slots) and return a fresh buffer ``[output row | work]``:
unboxing an array argument costs a MemInfo allocation per call, so fewer arguments is the
largest saving for one-sample calls.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import float64, int64

# Array indices are cast to unsigned before every access in the per-sample bodies: numba then
# skips the negative-index wrap-around (a shift, mask and add per access that also blocks LLVM's
# address arithmetic) — ≈ 20 % of the kernel time; the arithmetic is unchanged.
_ux = np.uint64

H_N, H_P, H_M, H_L, H_NMAX, H_NTOT, H_D, H_MODE, H_FORM, H_COMP, H_FILT, H_SQM, H_NWORK = range(13)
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
    """Width of one output row [x̂ | ŷ | f̂ | R | fault signal | V]."""
    return ntot + 2 * p + l + ls + N


# ----------------------------------------------------------------------------------------
# work array offsets: yl (N·p) | ylc (N·p) | mf (p) | innov (p) | rho2 (N) | num (N) | q (N) | xn
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _wo(N, p):
    o_ylc = N * p
    o_mf = 2 * N * p
    o_in = o_mf + p
    o_rho = o_in + p
    o_num = o_rho + N
    o_q = o_num + N
    o_xn = o_q + N
    return o_ylc, o_mf, o_in, o_rho, o_num, o_q, o_xn


@numba.njit(cache=True, inline="always")
def _out_offsets(ip):
    ntot = ip[_ux(H_NTOT)]
    p = ip[_ux(H_P)]
    l = ip[_ux(H_L)]
    ls = p if ip[_ux(H_SQM)] == 1 else l
    o_y = ntot
    o_f = o_y + p
    o_r = o_f + l
    o_s = o_r + p
    o_v = o_s + ls
    return o_y, o_f, o_r, o_s, o_v


# ----------------------------------------------------------------------------------------
# validities (shared by both structures)
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _validity_consts(ip, N, p):
    """What :func:`_validities` reads from ``ip`` and the work layout, fetched once per call
    (before the sample loop) rather than per sample."""
    o_ylc, o_mf, o_in, o_rho, o_num, o_q, o_xn = _wo(N, p)
    return (ip[_ux(H_D)], ip[_ux(H_MODE)], ip[_ux(H_FORM)], ip[_ux(H_COMP)] == 1,
            ip[_ux(H_FILT)] == 1, HEADER + 2 * N + 1, o_mf, o_rho, o_num, o_q)


@numba.njit(cache=True, inline="always")
def _validities(fp, ip, st, U, Y, VG, OUT, ws, k, kv, W, N, p, m, o_v, o_prev, o_isig, o_cent,
                o_zmin, o_zmax, floor, lam, galpha, consts):
    """V(k) into ``OUT[k·W + o_v :]`` for both model structures: given, normalised Chiu
    memberships, or adaptive (eqs. (29)-(31), docs/method.md §4.6) from the local outputs
    ``C_i x̂_i`` in ``ws[i·p + j]`` and ``M f̂`` in ``ws[o_mf + j]``; ``consts`` from
    :func:`_validity_consts`.  Inlined into the per-sample loops, so it costs no call (a real
    call taking many arrays would cost reference-count updates per sample)."""
    kk = k
    d, mode, form, comp, filt, gbase, o_mf, o_rho, o_num, o_q = consts
    if mode == 0:
        for i in range(N):
            OUT[_ux(kk * W + o_v + i)] = VG[_ux(kv * N + i)]
    elif mode == 1:
        # normalised Chiu memberships, same arithmetic as GaussianValidity.validities
        best = -np.inf
        for i in range(N):
            sg = 0.0
            for j in range(d):
                idx = ip[_ux(gbase + d + j)]
                raw = Y[_ux(k * p + idx)] if ip[_ux(gbase + j)] == 1 else U[_ux(k * m + idx)]
                z = (raw - fp[_ux(o_zmin + j)]) / (fp[_ux(o_zmax + j)] - fp[_ux(o_zmin + j)])
                diff = z - fp[_ux(o_cent + i * d + j)]
                sg += diff * diff
            v = -galpha * sg
            OUT[_ux(kk * W + o_v + i)] = v
            if v > best:
                best = v
        tot = 0.0
        for i in range(N):
            v = math.exp(OUT[_ux(kk * W + o_v + i)] - best)
            OUT[_ux(kk * W + o_v + i)] = v
            tot += v
        for i in range(N):
            OUT[_ux(kk * W + o_v + i)] = OUT[_ux(kk * W + o_v + i)] / tot
    elif N == 1:
        OUT[_ux(kk * W + o_v)] = 1.0
    else:
        # docs/method.md §4.6: ρ_i² from the (fault-compensated) local residuals
        for i in range(N):
            sr = 0.0
            for j in range(p):
                yl_ij = ws[_ux(i * p + j)] + ws[_ux(o_mf + j)] if comp else ws[_ux(i * p + j)]
                t = (Y[_ux(k * p + j)] - yl_ij) * fp[_ux(o_isig + j)]      # isig = 1/σ (packed)
                sr += t * t
            ws[_ux(o_rho + i)] = sr
        den = 0.0
        held = False
        if form == 0:        # eq. (31) reconstructed
            for i in range(N):
                ws[_ux(o_q + i)] = -math.expm1(-ws[_ux(o_rho + i)])
            # Π_{j≠i} q_j = (q_0⋯q_{i−1})·(q_{i+1}⋯q_{N−1}): suffix products in ws[o_num],
            # prefix carried along — O(N) instead of O(N²)
            suf = 1.0
            for i in range(N - 1, -1, -1):
                ws[_ux(o_num + i)] = suf
                suf *= ws[_ux(o_q + i)]
            pre = 1.0
            for i in range(N):
                pr = pre * ws[_ux(o_num + i)]
                pre *= ws[_ux(o_q + i)]
                ws[_ux(o_num + i)] = pr
                den += pr
        elif form == 1:      # eq. (30) normalised
            for i in range(N):
                den += math.sqrt(ws[_ux(o_rho + i)])
            for i in range(N):
                ws[_ux(o_num + i)] = (den - math.sqrt(ws[_ux(o_rho + i)])) / (N - 1)
        else:                # reinforced (Ksouri-Lahmari)
            sr = 0.0
            for i in range(N):
                sr += math.sqrt(ws[_ux(o_rho + i)])
            if sr < floor:
                held = True
            else:
                for i in range(N):
                    ws[_ux(o_q + i)] = (1.0 - math.sqrt(ws[_ux(o_rho + i)]) / sr) / (N - 1)
                for i in range(N):
                    pr = ws[_ux(o_q + i)]
                    for j in range(N):
                        if j != i:
                            pr *= 1.0 - ws[_ux(o_q + j)]
                    ws[_ux(o_num + i)] = pr
                    den += pr
        if held or not den >= floor or den == 0.0:
            # safeguard 2: hold the previous V̂ and count it
            for i in range(N):
                OUT[_ux(kk * W + o_v + i)] = st[_ux(o_prev + i)]
            st[_ux(o_prev + N)] += 1.0
        else:
            for i in range(N):
                raw = ws[_ux(o_num + i)] / den
                vp = st[_ux(o_prev + i)]
                OUT[_ux(kk * W + o_v + i)] = vp + lam * (raw - vp) if filt else raw


# ----------------------------------------------------------------------------------------
# decoupled (diagonal) models
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def params_diag(fp, ip):
    """Offsets in ``fp`` of a, b, c, D, e, kp (N×p; b N×p×m), ki, m (p), 1/σ, centres, z_min,
    z_max, and the scalars floor, λ, Gaussian α."""
    N = ip[_ux(H_N)]
    p = ip[_ux(H_P)]
    m = ip[_ux(H_M)]
    d = ip[_ux(H_D)]
    o_a = 0
    o_b = o_a + N * p
    o_c = o_b + N * p * m
    o_dd = o_c + N * p
    o_e = o_dd + N * p
    o_kp = o_e + N * p
    o_ki = o_kp + N * p
    o_mm = o_ki + p
    o_isig = o_mm + p
    o_cent = o_isig + p
    o_zmin = o_cent + N * d
    o_zmax = o_zmin + d
    o_sc = o_zmax + d
    return (o_a, o_b, o_c, o_dd, o_e, o_kp, o_ki, o_mm, o_isig, o_cent, o_zmin, o_zmax,
            fp[_ux(o_sc)], fp[_ux(o_sc + 1)], fp[_ux(o_sc + 2)])


@numba.njit(cache=True, inline="always")
def _diag_body(fp, ip, st, U, Y, VG, OUT, ws, N, p, m):
    # U, Y, VG, OUT are flat (row-major) with rows of m, p, N, W values; VG has K rows or one
    """Samples k = 0..K−1 of eq. (32) for channel-decoupled models; VG has K rows or one;
    outputs into OUT[k].  N, p, m are the model sizes: read from ``ip`` by :func:`_run_diag`
    (streaming), compile-time constants in the kernels of :func:`batch_diag_sized`."""
    # parameters are read as fp[offset + index]: no array views (each costs reference-count
    # updates, which dominate a one-sample call)
    (o_a, o_b, o_c, o_dd, o_e, o_kp, o_ki, o_mm, o_isig, o_cent, o_zmin, o_zmax,
     floor, lam, galpha) = params_diag(fp, ip)
    ntot = N * p
    o_ylc, o_mf, o_in, o_rho, o_num, o_q, o_xn = _wo(N, p)
    o_y, o_f, o_r, o_s, o_v = _out_offsets(ip)
    mode = ip[_ux(H_MODE)]
    o_prev = ntot + p
    W = out_width(ip)
    vconsts = _validity_consts(ip, N, p)
    K = Y.shape[0] // p
    nv = VG.shape[0] // N
    for k in range(K):
        kv = k if nv > 1 else 0
        kk = k
        if mode == 2:
            # C_i x̂_i and M f̂ for the (fault-compensated) local residuals of the adaptive validities
            for j in range(p):
                ws[_ux(o_mf + j)] = fp[_ux(o_mm + j)] * st[_ux(ntot + j)]
                for i in range(N):
                    ws[_ux(i * p + j)] = fp[_ux(o_c + i * p + j)] * st[_ux(i * p + j)]
        # ---- validities V(k) → OUT[k, o_v:] ----
        _validities(fp, ip, st, U, Y, VG, OUT, ws, k, kv, W, N, p, m, o_v, o_prev, o_isig, o_cent,
                    o_zmin, o_zmax, floor, lam, galpha, vconsts)
        # ---- outputs and update, one pass per channel (the channels are independent once
        # V(k) is known; fusing the loops is 1.3–1.6× faster than separate passes) ----
        for j in range(p):
            fj = st[_ux(ntot + j)]
            mfj = fp[_ux(o_mm + j)] * fj
            yh = 0.0
            rs = 0.0
            for i in range(N):
                q = i * p + j
                ylq = fp[_ux(o_c + q)] * st[_ux(q)]
                v = OUT[_ux(kk * W + o_v + i)]
                yh += v * (ylq + mfj)
                rs += v * ylq
            yj = Y[_ux(k * p + j)]
            inn = yj - yh
            OUT[_ux(kk * W + o_y + j)] = yh
            OUT[_ux(kk * W + o_r + j)] = yj - rs
            OUT[_ux(kk * W + o_s + j)] = mfj
            OUT[_ux(kk * W + o_f + j)] = fj
            for i in range(N):
                q = i * p + j
                xq = st[_ux(q)]
                OUT[_ux(kk * W + q)] = xq
                sx = fp[_ux(o_dd + q)] + fp[_ux(o_a + q)] * xq
                for r in range(m):
                    sx += fp[_ux(o_b + q * m + r)] * U[_ux(k * m + r)]
                sx += fp[_ux(o_e + q)] * fj + fp[_ux(o_kp + q)] * inn
                st[_ux(q)] = sx
            st[_ux(ntot + j)] = fj + fp[_ux(o_ki + j)] * inn
        for i in range(N):
            st[_ux(ntot + p + i)] = OUT[_ux(kk * W + o_v + i)]
        st[_ux(ntot + p + N + 1)] += 1.0


@numba.njit(cache=True)
def _run_diag(fp, ip, st, U, Y, VG, OUT, ws):
    """:func:`_diag_body` with the model sizes read from ``ip`` (any model, one compilation)."""
    _diag_body(fp, ip, st, U, Y, VG, OUT, ws, ip[H_N], ip[H_P], ip[H_M])


# ----------------------------------------------------------------------------------------
# general (padded-block) models
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def params_general(fp, ip):
    """Offsets in ``fp`` of A, B, C, D, E, K_P (zero-padded to n_max), K_I, M, 1/σ, centres,
    z_min, z_max, and the scalars floor, λ, Gaussian α."""
    N = ip[_ux(H_N)]
    p = ip[_ux(H_P)]
    m = ip[_ux(H_M)]
    l = ip[_ux(H_L)]
    nm = ip[_ux(H_NMAX)]
    d = ip[_ux(H_D)]
    o_A = 0
    o_B = o_A + N * nm * nm
    o_C = o_B + N * nm * m
    o_D = o_C + N * p * nm
    o_E = o_D + N * nm
    o_KP = o_E + N * nm * l
    o_KI = o_KP + N * nm * p
    o_Mm = o_KI + l * p
    o_isig = o_Mm + p * l
    o_cent = o_isig + p
    o_zmin = o_cent + N * d
    o_zmax = o_zmin + d
    o_sc = o_zmax + d
    return (o_A, o_B, o_C, o_D, o_E, o_KP, o_KI, o_Mm, o_isig, o_cent, o_zmin, o_zmax,
            fp[_ux(o_sc)], fp[_ux(o_sc + 1)], fp[_ux(o_sc + 2)])


@numba.njit(cache=True)
def _run_general(fp, ip, st, U, Y, VG, OUT, ws):
    # flat arrays as in _run_diag; parameter blocks zero-padded to n_max = nm
    """Samples k = 0..K−1 of eq. (32) for general local models (blocks zero-padded to n_max)."""
    # unpacked here, once: the per-sample body must not create array references
    (o_A, o_B, o_C, o_D, o_E, o_KP, o_KI, o_Mm, o_isig, o_cent, o_zmin, o_zmax,
     floor, lam, galpha) = params_general(fp, ip)
    N = ip[_ux(H_N)]
    p = ip[_ux(H_P)]
    m = ip[_ux(H_M)]
    l = ip[_ux(H_L)]
    ntot = ip[_ux(H_NTOT)]
    o_ylc, o_mf, o_in, o_rho, o_num, o_q, o_xn = _wo(N, p)
    o_y, o_f, o_r, o_s, o_v = _out_offsets(ip)
    o_prev = ntot + l
    W = out_width(ip)
    nm = ip[_ux(H_NMAX)]
    vconsts = _validity_consts(ip, N, p)
    K = Y.shape[0] // p
    nv = VG.shape[0] // N
    for k in range(K):
        kv = k if nv > 1 else 0
        kk = k
        for i in range(N):
            oi = ip[_ux(HEADER + N + i)]
            ni = ip[_ux(HEADER + i)]
            for j in range(p):
                s = 0.0
                for r in range(ni):
                    s += fp[_ux(o_C + (i * p + j) * nm + r)] * st[_ux(oi + r)]
                ws[_ux(i * p + j)] = s
        for j in range(p):
            s = 0.0
            for r in range(l):
                s += fp[_ux(o_Mm + j * l + r)] * st[_ux(ntot + r)]
            ws[_ux(o_mf + j)] = s
        # ---- validities V(k) → OUT[k, o_v:] ----
        _validities(fp, ip, st, U, Y, VG, OUT, ws, k, kv, W, N, p, m, o_v, o_prev, o_isig, o_cent,
                    o_zmin, o_zmax, floor, lam, galpha, vconsts)
        for j in range(p):
            yh = 0.0
            rs = 0.0
            mfj = ws[_ux(o_mf + j)]
            for i in range(N):
                v = OUT[_ux(kk * W + o_v + i)]
                yh += v * (ws[_ux(i * p + j)] + mfj)
                rs += v * ws[_ux(i * p + j)]
            OUT[_ux(kk * W + o_y + j)] = yh
            ws[_ux(o_in + j)] = Y[_ux(k * p + j)] - yh
            OUT[_ux(kk * W + o_r + j)] = Y[_ux(k * p + j)] - rs
        if ip[_ux(H_SQM)] == 1:
            for j in range(p):
                OUT[_ux(kk * W + o_s + j)] = ws[_ux(o_mf + j)]
        else:
            for r in range(l):
                OUT[_ux(kk * W + o_s + r)] = st[_ux(ntot + r)]
        for r in range(ntot):
            OUT[_ux(kk * W + r)] = st[_ux(r)]
        for r in range(l):
            OUT[_ux(kk * W + o_f + r)] = st[_ux(ntot + r)]
        for i in range(N):
            oi = ip[_ux(HEADER + N + i)]
            ni = ip[_ux(HEADER + i)]
            for r in range(ni):
                s = fp[_ux(o_D + i * nm + r)]
                for q in range(ni):
                    s += fp[_ux(o_A + (i * nm + r) * nm + q)] * st[_ux(oi + q)]
                for q in range(m):
                    s += fp[_ux(o_B + (i * nm + r) * m + q)] * U[_ux(k * m + q)]
                for q in range(l):
                    s += fp[_ux(o_E + (i * nm + r) * l + q)] * st[_ux(ntot + q)]
                for j in range(p):
                    s += fp[_ux(o_KP + (i * nm + r) * p + j)] * ws[_ux(o_in + j)]
                ws[_ux(o_xn + r)] = s
            for r in range(ni):
                st[_ux(oi + r)] = ws[_ux(o_xn + r)]
        for r in range(l):
            s = st[_ux(ntot + r)]
            for j in range(p):
                s += fp[_ux(o_KI + r * p + j)] * ws[_ux(o_in + j)]
            st[_ux(ntot + r)] = s
        for i in range(N):
            st[_ux(ntot + l + i)] = OUT[_ux(kk * W + o_v + i)]
        st[_ux(ntot + l + N + 1)] += 1.0


# ----------------------------------------------------------------------------------------
# streaming and batch entry points
# ----------------------------------------------------------------------------------------
# step(mem, u, y[, vg], buf) -> 0, or 1 when a size is wrong; buf = [output row | work];
# batch(fp, ip, st, U, Y, VG, OUT, ws) -> 0; VG has K rows or 1.
_STEP_SIG = int64(_f1, _f1, _f1, _f1)
_STEP_V_SIG = int64(_f1, _f1, _f1, _f1, _f1)
_BATCH_SIG = int64(_f1, _i1, _f1, _f2, _f2, _f2, _f2, _f1)


@numba.njit(cache=True)
def out_width(ip):
    o_y, o_f, o_r, o_s, o_v = _out_offsets(ip)
    return o_v + ip[H_N]


@numba.njit(cache=True, inline="always")
def _unmem(mem):
    ns = int(mem[0])
    nf = int(mem[1])
    ni = int(mem[2])
    st = mem[4:4 + ns]
    fp = mem[4 + ns:4 + ns + nf]
    ip = mem[4 + ns + nf:4 + ns + nf + ni].view(np.int64)
    return st, fp, ip


@numba.njit(cache=True, inline="always")
def _step_args(mem, u, y, buf, n_v):
    """``(st, fp, ip, w, ok)`` of a streaming call: ``ok`` is False when ``u``, ``y``, ``buf``
    or (``n_v ≥ 0``) the given validities do not have the sizes of the packed model."""
    st, fp, ip = _unmem(mem)
    w = out_width(ip)
    ok = (u.shape[0] == ip[H_M] and y.shape[0] == ip[H_P] and buf.shape[0] == w + ip[H_NWORK]
          and (n_v < 0 or n_v == ip[H_N]))
    return st, fp, ip, w, ok


@numba.njit(_STEP_SIG, cache=True)
def step_diag(mem, u, y, buf):
    st, fp, ip, w, ok = _step_args(mem, u, y, buf, -1)
    if not ok:
        return 1
    # one row; st[0:N] stands in for V (unused outside validity='given')
    _run_diag(fp, ip, st, u, y, st[0:ip[H_N]], buf[:w], buf[w:])
    return 0


@numba.njit(_STEP_V_SIG, cache=True)
def step_diag_v(mem, u, y, vg, buf):
    st, fp, ip, w, ok = _step_args(mem, u, y, buf, vg.shape[0])
    if not ok:
        return 1
    _run_diag(fp, ip, st, u, y, vg, buf[:w], buf[w:])
    return 0


@numba.njit(_STEP_SIG, cache=True)
def step_general(mem, u, y, buf):
    st, fp, ip, w, ok = _step_args(mem, u, y, buf, -1)
    if not ok:
        return 1
    _run_general(fp, ip, st, u, y, st[0:ip[H_N]], buf[:w], buf[w:])
    return 0


@numba.njit(_STEP_V_SIG, cache=True)
def step_general_v(mem, u, y, vg, buf):
    st, fp, ip, w, ok = _step_args(mem, u, y, buf, vg.shape[0])
    if not ok:
        return 1
    _run_general(fp, ip, st, u, y, vg, buf[:w], buf[w:])
    return 0


@numba.njit(_BATCH_SIG, cache=True)
def batch_general(fp, ip, st, U, Y, VG, OUT, ws):
    _run_general(fp, ip, st, U.reshape(U.size), Y.reshape(Y.size), VG.reshape(VG.size), OUT.reshape(OUT.size),
                 ws)
    return 0


# Batch kernels specialised to the model sizes: with N, p, m known at compile time LLVM unrolls
# the per-model and per-channel loops and keeps the row offsets in registers (≈ 35 % less kernel
# time for N = 6, p = 3, m = 1).  Without fast-math LLVM may not reorder floating-point
# operations, so these give bit-identical numbers to the generic kernel (tests check it).
# Closures whose cells are the sizes: numba's disk cache keys on the cell contents, so each size
# compiles once per machine (a few seconds) and later processes load it.
_BATCH_DIAG_SIZED: dict = {}


def batch_diag_sized(N: int, p: int, m: int):
    """Batch kernel (same signature as :func:`batch_general`; the numbers of :func:`_run_diag`) compiled for N local
    models, p outputs and m inputs; created on first use and memoised."""
    key = (int(N), int(p), int(m))
    fn = _BATCH_DIAG_SIZED.get(key)
    if fn is None:
        n_c, p_c, m_c = key

        @numba.njit(_BATCH_SIG, cache=True)
        def fn(fp, ip, st, U, Y, VG, OUT, ws):
            _diag_body(fp, ip, st, U.reshape(U.size), Y.reshape(Y.size), VG.reshape(VG.size),
                       OUT.reshape(OUT.size), ws, n_c, p_c, m_c)
            return 0

        _BATCH_DIAG_SIZED[key] = fn
    return fn
