"""The controller's per-cycle arithmetic compiled with numba: the IK step, the IC step, the dual loop.

Why: each of these is 25-50 small numpy calls at 1.5-4 us apiece (the IC step alone measured 300 us on
the shared 2-core machine), while the arithmetic is a few thousand flops; compiled, each is a few
microseconds, which is what brings the controller step under the 300 us p99 of issue 16. The numpy
bodies in ik.py, ic.py and dual_loop.py / pid.py stay the reference and the fallback (no numba, or
``UMARM_NO_JIT=1``); tests/host/test_compiled_controller.py holds these kernels to them on random
inputs. Imported only on first use (host.controller.compiled), cached by numba next to this file.

Same formulas, same order of operations where it matters; the small dense solves are Gaussian
elimination with partial pivoting (LAPACK's LU gives the same values to rounding). A zero pivot
returns ``ok = False`` and the caller runs the numpy body, which fails exactly as before.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from host.model.kernels import mul_ab, pivot_row

JIT = {"cache": True, "error_model": "numpy"}  # numpy semantics: x / 0 is inf/nan, never an exception


@njit(**JIT)
def _solve(A, b):  # pragma: no cover - compiled
    """(x, ok): x = A^-1 b by Gaussian elimination with partial pivoting; A and b are not modified."""
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    for c in range(n):
        piv, best = pivot_row(M, c)
        if best == 0.0:
            return x, False
        if piv != c:
            for k in range(n):
                t = M[c, k]
                M[c, k] = M[piv, k]
                M[piv, k] = t
            t = x[c]
            x[c] = x[piv]
            x[piv] = t
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            if f != 0.0:
                for k in range(c, n):
                    M[r, k] -= f * M[c, k]
                x[r] -= f * x[c]
    for c in range(n - 1, -1, -1):
        s = x[c]
        for k in range(c + 1, n):
            s -= M[c, k] * x[k]
        x[c] = s / M[c, c]
    return x, True


@njit(**JIT)
def _limit_step(d, max_step):  # pragma: no cover - compiled
    """Scale d in place so that its largest entry is at most max_step in magnitude (the direction is
    kept): the trust region of both the IK and the IC step."""
    peak = 0.0
    for i in range(d.shape[0]):
        peak = max(peak, abs(d[i]))
    if peak > max_step:
        f = max_step / peak
        for i in range(d.shape[0]):
            d[i] *= f


@njit(**JIT)
def ik_step(q, x, J, x_d, q_min, q_max, gain, damping, max_step, margin, barrier_gain, posture_gain,
            q_neutral, posture_weight, use_posture):  # pragma: no cover - compiled
    """host.controller.ik.ik_step: (dq (12,), e (3,), ok)."""
    n = q.shape[0]
    e = x_d - x
    JW = np.empty((3, n))
    for i in range(n):
        rng = q_max[i] - q_min[i]
        s = min(q[i] - q_min[i], q_max[i] - q[i]) / (0.25 * rng)
        s = min(max(s, 1e-3), 1.0)
        w_inv = s * s
        for r in range(3):
            JW[r, i] = J[r, i] * w_inv
    A = np.empty((3, 3))
    mul_ab(JW, J.T, A)
    for r in range(3):
        A[r, r] += damping * damping
    # Jp = JW^T A^-1 (12, 3): solve A^T Y = JW for Y = Jp^T, three right-hand sides at once via columns
    Ainv = np.empty((3, 3))
    eye = np.zeros(3)
    for c in range(3):
        eye[:] = 0.0
        eye[c] = 1.0
        col, ok = _solve(A, eye)
        if not ok:
            return np.zeros(n), e, False
        for r in range(3):
            Ainv[r, c] = col[r]
    Jp = np.empty((n, 3))
    for i in range(n):
        for c in range(3):
            Jp[i, c] = JW[0, i] * Ainv[0, c] + JW[1, i] * Ainv[1, c] + JW[2, i] * Ainv[2, c]
    ge = gain * e
    dq = np.empty(n)
    z = np.empty(n)
    for i in range(n):
        dq[i] = Jp[i, 0] * ge[0] + Jp[i, 1] * ge[1] + Jp[i, 2] * ge[2]
        rng = q_max[i] - q_min[i]
        lo = max(q[i] - q_min[i], 1e-6 * rng)
        hi = max(q_max[i] - q[i], 1e-6 * rng)
        z[i] = -barrier_gain * ((-1.0 / lo + 1.0 / hi) * (rng * rng) * 0.0625)
        if use_posture:
            z[i] -= posture_gain * posture_weight[i] * (q[i] - q_neutral[i])
    Jz = np.zeros(3)
    for r in range(3):
        t = 0.0
        for i in range(n):
            t += J[r, i] * z[i]
        Jz[r] = t
    for i in range(n):
        dq[i] += z[i] - (Jp[i, 0] * Jz[0] + Jp[i, 1] * Jz[1] + Jp[i, 2] * Jz[2])
    _limit_step(dq, max_step)
    out = np.empty(n)
    for i in range(n):
        qn = min(max(q[i] + dq[i], q_min[i] + margin), q_max[i] - margin)
        out[i] = qn - q[i]
    return out, e, True


@njit(**JIT)
def ic_step(u, c_vec, c_target, weights, J_c, T_pairs, t_offset, volumes, p_min, p_max, damping,
            barrier_weight, energy_gain, max_step, tau, margin):  # pragma: no cover - compiled
    """host.controller.ic.ic_step: (du (12,), e (6,), grad E (12,), ok)."""
    n = 12
    lo_u = np.empty(n)
    lo_t = np.empty(n)
    s_u = np.empty(n)
    s_t = np.empty(n)
    for i in range(n):
        for h in range(2):
            m = 2 * i + h
            inset = margin * (p_max[m] - p_min[m])
            lo = p_min[m] + inset
            span = (p_max[m] - inset) - lo
            if h == 0:
                lo_u[i] = lo
                s_u[i] = span
            else:
                lo_t[i] = lo
                s_t[i] = span
    scale_c = 0.0
    for k in range(6):
        scale_c = max(scale_c, abs(c_target[k] * weights[k]))
    scale_c = max(scale_c, 1e-12)
    e = np.empty(6)
    Jh = np.empty((6, n))
    for k in range(6):
        wc = weights[k] / scale_c
        e[k] = wc * (c_target[k] - c_vec[k])
        for i in range(n):
            Jh[k, i] = (wc * J_c[k, i]) * s_u[i]
    Th = np.empty((n, n))
    for r in range(n):
        for c in range(n):
            Th[r, c] = (T_pairs[r, c] * s_u[c]) / s_t[r]
    x = np.empty(2 * n)
    for i in range(n):
        x[i] = (u[i] - lo_u[i]) / s_u[i]
        t = 0.0
        for c in range(n):
            t += T_pairs[i, c] * u[c]
        x[n + i] = (t + t_offset[i] - lo_t[i]) / s_t[i]
    g = np.empty(2 * n)
    hb = np.empty(2 * n)
    for i in range(2 * n):  # ic._barrier
        a = max(x[i], 1e-4)
        b = max(1.0 - x[i], 1e-4)
        g[i] = 1.0 / b - 1.0 / a
        hb[i] = 1.0 / (a * a) + 1.0 / (b * b)
    mu = barrier_weight
    gB = np.empty(n)
    for c in range(n):
        t = 0.0
        for r in range(n):
            t += Th[r, c] * g[n + r]
        gB[c] = g[c] + t
    A = np.empty((n, n))
    for r in range(n):
        for c in range(n):
            t = 0.0
            for k in range(6):
                t += Jh[k, r] * Jh[k, c]
            b2 = 0.0
            for m in range(n):
                b2 += (Th[m, r] * hb[n + m]) * Th[m, c]
            A[r, c] = t + mu * b2
        A[r, r] += mu * hb[r] + damping * damping
    rhs = np.empty(n)
    for c in range(n):
        t = 0.0
        for k in range(6):
            t += Jh[k, c] * e[k]
        rhs[c] = t - mu * gB[c]
    d, ok = _solve(A, rhs)
    if not ok:
        return np.zeros(n), e, np.zeros(n), False
    gE = np.empty(n)
    gEh = np.empty(n)
    nrm = 0.0
    for c in range(n):
        t = 0.0
        for r in range(n):
            t += T_pairs[r, c] * volumes[2 * r + 1]
        gE[c] = volumes[2 * c] + t
        gEh[c] = gE[c] * s_u[c]
        nrm += gEh[c] * gEh[c]
    nrm = max(math.sqrt(nrm), 1e-300)
    z = np.empty(n)
    for c in range(n):
        z[c] = -mu * gB[c] - energy_gain * gEh[c] / nrm
    G = np.empty((6, 6))
    Jz = np.empty(6)
    mul_ab(Jh, Jh.T, G)
    for r in range(6):
        G[r, r] += 1e-9 + 1e-3 * damping * damping
        t = 0.0
        for i in range(n):
            t += Jh[r, i] * z[i]
        Jz[r] = t
    y, ok = _solve(G, Jz)
    if not ok:
        return np.zeros(n), e, gE, False
    for c in range(n):
        t = 0.0
        for k in range(6):
            t += Jh[k, c] * y[k]
        d[c] += z[c] - t
    _limit_step(d, max_step)
    # ic._max_feasible: per U-joint step fraction over its two leading and two trailing pressures
    du = np.empty(n)
    for j in range(6):
        room = np.inf
        for h in range(2):
            for a in range(2):
                i = 2 * j + a
                if h == 0:
                    xi = x[i]
                    di = d[i]
                else:
                    xi = x[n + i]
                    t = 0.0
                    for c in range(n):
                        t += Th[i, c] * d[c]
                    di = t
                if xi > 0.0 and xi < 1.0 and di != 0.0:
                    rm = xi / -di if di < 0.0 else (1.0 - xi) / di
                    room = min(room, rm)
        alpha = min(1.0, tau * room)
        for a in range(2):
            i = 2 * j + a
            du[i] = alpha * d[i] * s_u[i]
    return du, e, gE, True


@njit(**JIT)
def pid_step(error, measurement, dt, integrate, kp, ki, kd, lim, i_limit, d_cutoff_hz, integral, d_state,
             prev_meas, has_prev):  # pragma: no cover - compiled
    """host.controller.pid.VectorPid.step: (output, new integral); d_state is updated in place."""
    n = error.shape[0]
    out = kp * error
    if kd != 0.0:
        if has_prev:
            alpha = dt / (dt + 1.0 / (2.0 * np.pi * d_cutoff_hz))
            for i in range(n):
                d_state[i] += alpha * ((measurement[i] - prev_meas[i]) / dt - d_state[i])
        for i in range(n):
            out[i] -= kd * d_state[i]
    new_integral = integral.copy()
    if integrate and ki != 0.0:
        for i in range(n):
            trial = min(max(integral[i] + (ki * dt) * error[i], -i_limit), i_limit)
            unsat = out[i] + trial
            pushing = (unsat > lim and error[i] > 0) or (unsat < -lim and error[i] < 0)
            if not pushing:
                new_integral[i] = trial
    for i in range(n):
        out[i] = min(max(out[i] + new_integral[i], -lim), lim)
    return out, new_integral


@njit(**JIT)
def dual_loop_step(q_d, q, e_d, e, volume_pair, ff_plus, ff_minus, dt, integrate, ga, ia, da, pa, ha, ge, ie,
                   de, pe, he, p_min_plus, p_min_minus, p_max_plus, p_max_minus):  # pragma: no cover
    """host.controller.dual_loop.DualLoop.step. ``ga``/``ge``: the angle / energy gains (kp, ki, kd,
    out_limit, i_limit, d_cutoff_hz); ``i*``, ``d*``, ``p*``, ``h*``: integral, derivative state (updated
    in place), previous measurement, whether there is one. Returns (p+, p-, d, c, angle integral,
    energy integral)."""
    d, int_a = pid_step(q_d - q, q, dt, integrate, ga[0], ga[1], ga[2], ga[3], ga[4], ga[5], ia, da, pa, ha)
    e_norm = e / volume_pair
    c, int_e = pid_step(e_d / volume_pair - e_norm, e_norm, dt, integrate, ge[0], ge[1], ge[2], ge[3], ge[4],
                        ge[5], ie, de, pe, he)
    n = q.shape[0]
    p_plus = np.empty(n)
    p_minus = np.empty(n)
    for r in range(n):
        a = ff_plus[r] + d[r]
        b = ff_minus[r] - d[r]
        c_lo = max(p_min_plus[r] - a, p_min_minus[r] - b)
        c_hi = min(p_max_plus[r] - a, p_max_minus[r] - b)
        if c_lo <= c_hi:
            c[r] = min(max(c[r], c_lo), c_hi)
        p_plus[r] = min(max(a + c[r], p_min_plus[r]), p_max_plus[r])
        p_minus[r] = min(max(b + c[r], p_min_minus[r]), p_max_minus[r])
    return p_plus, p_minus, d, c, int_a, int_e
