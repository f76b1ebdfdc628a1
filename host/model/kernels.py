"""The per-cycle model pass compiled with numba: the loops of host/model/fused.py's algebra, in one call.

Why compiled: the fused numpy pass needs ~60 numpy calls and each costs 1.5-4 us at these sizes whatever
it computes (measured per line), so numpy alone stays several times above the 60 us goal of issue 16;
the arithmetic itself is a few thousand flops (< 5 us). This module is imported only when the pass is
first used (``import numba`` costs 0.4-0.8 s), so tools, the bench and the node emulators that only
need geometry or volumes never pay for it, and numba caches the machine code next to this file.

Everything here is the same physics as kinematics.py / routing.py / mckibben.py / actuation.py /
gravity.py / compliance.py (tests/model/test_fused.py checks both passes against those modules to
1e-9); the 12x12 inverse is Gauss-Jordan with partial pivoting (LAPACK's LU in numpy gives the same
values to rounding). A zero pivot or a non-finite result returns ``ok = False`` and the caller redoes
the evaluation with numpy, so failures raise or propagate exactly as before.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from host.model.fused import OFFSETS

_S1, _S2, _V = OFFSETS["S1"], OFFSETS["S2"], OFFSETS["V"]
_AX1, _AX1C, _AX1P = OFFSETS["ax1"], OFFSETS["ax1c"], OFFSETS["ax1p"]
_L0, _R0, _R1, _KAP = OFFSETS["L0"], OFFSETS["r0"], OFFSETS["r1"], OFFSETS["kappa"]
_BB, _K4, _MSEL, _MDIST, _G = OFFSETS["BB"], OFFSETS["K4"], OFFSETS["msel"], OFFSETS["mdist"], OFFSETS["g"]
# Index tables as code rather than global tuples (sigma = +1 for the leading slots m = 0, 2, -1 for the
# trailing ones; vec(C)'s entry order below).


@njit(cache=True, error_model="numpy")
def _vec_index(e):  # pragma: no cover - compiled
    """(row, col) of entry e of vec(C) = [C00, C11, C22, C10, C20, C21] (compliance.VEC_ROWS / VEC_COLS)."""
    if e < 3:
        return e, e
    if e == 3:
        return 1, 0
    if e == 4:
        return 2, 0
    return 2, 1


@njit(cache=True, error_model="numpy")
def pivot_row(M, c):  # pragma: no cover - compiled
    """(row, |pivot|): partial pivoting's row for column c, the one at or below c with the largest
    |M[row, c]|; shared by the Gauss-Jordan inverse here and the controller's Gaussian solve, so both
    pick the same pivot as LAPACK's LU would."""
    piv = c
    best = abs(M[c, c])
    for r in range(c + 1, M.shape[0]):
        v = abs(M[r, c])
        if v > best:
            best = v
            piv = r
    return piv, best


@njit(cache=True, error_model="numpy")
def _invert(A, out):  # pragma: no cover - compiled
    """out = A^-1 by Gauss-Jordan with partial pivoting; False on a zero pivot."""
    n = A.shape[0]
    M = A.copy()
    for i in range(n):
        for k in range(n):
            out[i, k] = 0.0
        out[i, i] = 1.0
    for c in range(n):
        piv, best = pivot_row(M, c)
        if best == 0.0:
            return False
        if piv != c:
            for k in range(n):
                t = M[c, k]
                M[c, k] = M[piv, k]
                M[piv, k] = t
                t = out[c, k]
                out[c, k] = out[piv, k]
                out[piv, k] = t
        d = M[c, c]
        for k in range(n):
            M[c, k] /= d
            out[c, k] /= d
        for r in range(n):
            if r != c:
                f = M[r, c]
                if f != 0.0:
                    for k in range(n):
                        M[r, k] -= f * M[c, k]
                        out[r, k] -= f * out[c, k]
    return True


@njit(cache=True, error_model="numpy")
def _matmul4(A, B, out):  # pragma: no cover - compiled
    """out = A B for the 4x4 transforms of the product of exponentials (12 per pass). Not mul_ab: the
    literal trip counts let LLVM unroll it, 44 ns a product against 98 ns for the shape-driven loops."""
    for i in range(4):
        for k in range(4):
            s = 0.0
            for m in range(4):
                s += A[i, m] * B[m, k]
            out[i, k] = s


@njit(cache=True, error_model="numpy")
def mul_ab(A, B, out):  # pragma: no cover - compiled
    """out = A B, each entry summed in index order: J C_q of the compliance, and with ``B`` a transposed
    view (``J.T``) the Gram matrices J W J^T of the solves and J C_q J^T of the compliance."""
    for i in range(A.shape[0]):
        for k in range(B.shape[1]):
            s = 0.0
            for m in range(A.shape[1]):
                s += A[i, m] * B[m, k]
            out[i, k] = s


@njit(cache=True, error_model="numpy")
def _chain(q, cst):  # pragma: no cover - compiled
    """(sin q, cos q, W (7, 4, 9)): kinematics.Chain.pose's per-link columns mapped to the world."""
    S1 = cst[_S1:_S1 + 192].reshape((12, 4, 4))
    S2 = cst[_S2:_S2 + 192].reshape((12, 4, 4))
    V = cst[_V:_V + 252].reshape((7, 4, 9))
    ax1 = cst[_AX1:_AX1 + 18].reshape((6, 3))
    ax1c = cst[_AX1C:_AX1C + 18].reshape((6, 3))
    ax1p = cst[_AX1P:_AX1P + 18].reshape((6, 3))
    sq = np.sin(q)
    cq = np.cos(q)
    E = np.empty((12, 4, 4))
    for i in range(12):
        s = sq[i]
        v = 1.0 - cq[i]
        for r in range(4):
            for c in range(4):
                E[i, r, c] = (1.0 if r == c else 0.0) + s * S1[i, r, c] + v * S2[i, r, c]
    U = np.empty((4, 4))
    Pe = np.empty((7, 4, 4))
    for r in range(4):
        for c in range(4):
            Pe[0, r, c] = 1.0 if r == c else 0.0
    for j in range(6):
        _matmul4(E[2 * j], E[2 * j + 1], U)
        _matmul4(Pe[j], U, Pe[j + 1])
    Vk = V.copy()
    for j in range(6):
        c0 = cq[2 * j]
        s0 = sq[2 * j]
        for x in range(3):
            Vk[j, x, 3] = ax1[j, x] * c0 + ax1c[j, x] * s0 + ax1p[j, x] * (1.0 - c0)
    W = np.empty((7, 4, 9))
    for k in range(7):
        for r in range(4):
            for c in range(9):
                s = 0.0
                for m in range(4):
                    s += Pe[k, r, m] * Vk[k, m, c]
                W[k, r, c] = s
    return sq, cq, W


@njit(cache=True, error_model="numpy")
def volumes(q, cst):  # pragma: no cover - compiled
    """Muscle volumes (24,) at q (Actuation.volumes: routing lengths, McKibben volume)."""
    L0 = cst[_L0:_L0 + 24].reshape((6, 4))
    BB = cst[_BB:_BB + 24].reshape((6, 4))
    K4 = cst[_K4:_K4 + 24].reshape((6, 4))
    vol = np.empty(24)
    for j in range(6):
        q0 = q[2 * j]
        q1 = q[2 * j + 1]
        cc = 1.0 - cst[_KAP + j] * (1.0 - np.cos(q0))
        for m in range(4):
            sig = 1.0 if m % 2 == 0 else -1.0
            L = L0[j, m] - sig * cst[_R0 + j] * q0 if m < 2 else L0[j, m] - sig * cst[_R1 + j] * cc * q1
            vol[4 * j + m] = (BB[j, m] - L * L) * L / K4[j, m]
    return vol


@njit(cache=True, error_model="numpy")
def tip_position(q, cst):  # pragma: no cover - compiled
    """The tip (3,) at q (kinematics.Chain.pose(q).tip)."""
    W = _chain(q, cst)[2]
    tip = np.empty(3)
    for x in range(3):
        tip[x] = W[6, x, 4]
    return tip


@njit(cache=True, error_model="numpy")
def model_pass(q, p_in, u, leading, gravity, cst):  # pragma: no cover - compiled
    """One evaluation at (q, p_in) or, with ``leading``, at (q, u) with the trailing pressures solved.

    Returns (ok, p (24,), tip (3,), J (3, 12), K_q (12, 12), C_q (12, 12), C_x (3, 3), vec C_x (6,),
    J_c (6, 12), G~ (6, 3, 2) rows [k1, k2, kc], system energy, joint energy (12,), T_pairs (12, 12),
    t_offset (12,), volumes (24,), link frames (7, 4, 4)).
    """
    L0 = cst[_L0:_L0 + 24].reshape((6, 4))
    BB = cst[_BB:_BB + 24].reshape((6, 4))
    K4 = cst[_K4:_K4 + 24].reshape((6, 4))
    msel = cst[_MSEL:_MSEL + 42].reshape((6, 7))
    g = cst[_G:_G + 3]
    sq, cq, W = _chain(q, cst)
    tip = np.empty(3)
    for x in range(3):
        tip[x] = W[6, x, 4]
    frames = np.empty((7, 4, 4))
    for k in range(7):
        for r in range(4):
            for c in range(4):
                frames[k, r, c] = W[k, r, 5 + c]
    axis = np.empty((12, 3))
    J = np.empty((3, 12))
    vg = np.empty((12, 3))
    for j in range(6):
        w = np.zeros(3)  # distal mass moment (gravity.Gravity.moments)
        for k in range(7):
            m = msel[j, k]
            if m != 0.0:
                for x in range(3):
                    w[x] += m * W[k, x, 1]
        md = cst[_MDIST + j]
        for x in range(3):
            w[x] -= md * W[j, x, 0]
        for a in range(2):
            i = 2 * j + a
            for x in range(3):
                axis[i, x] = W[j, x, 2 + a]
            d0 = tip[0] - W[j, 0, 0]
            d1 = tip[1] - W[j, 1, 0]
            d2 = tip[2] - W[j, 2, 0]
            w0, w1, w2 = axis[i, 0], axis[i, 1], axis[i, 2]
            J[0, i] = w1 * d2 - w2 * d1
            J[1, i] = w2 * d0 - w0 * d2
            J[2, i] = w0 * d1 - w1 * d0
            vg[i, 0] = w1 * w[2] - w2 * w[1]
            vg[i, 1] = w2 * w[0] - w0 * w[2]
            vg[i, 2] = w0 * w[1] - w1 * w[0]
    K = np.zeros((12, 12))
    tau_g = np.zeros(12)
    if gravity:
        gv = np.empty((12, 3))  # g x v_l, so K_g[i, l] = omega_i . (g x v_l) for i <= l
        for i in range(12):
            gv[i, 0] = g[1] * vg[i, 2] - g[2] * vg[i, 1]
            gv[i, 1] = g[2] * vg[i, 0] - g[0] * vg[i, 2]
            gv[i, 2] = g[0] * vg[i, 1] - g[1] * vg[i, 0]
            tau_g[i] = vg[i, 0] * g[0] + vg[i, 1] * g[1] + vg[i, 2] * g[2]
        for i in range(12):
            for n in range(i, 12):
                h = axis[i, 0] * gv[n, 0] + axis[i, 1] * gv[n, 1] + axis[i, 2] * gv[n, 2]
                K[i, n] = h
                K[n, i] = h

    # ---- muscles (routing.py, mckibben.py, actuation.py), per U-joint, muscle order m = 2a + s ----
    p = np.empty(24)
    vol = np.empty(24)
    T_pairs = np.zeros((12, 12))
    t_off = np.zeros(12)
    Gt = np.empty((6, 3, 2))
    G = np.empty((3, 4))
    A = np.empty((2, 4))
    for j in range(6):
        q0 = q[2 * j]
        q1 = q[2 * j + 1]
        c0 = cq[2 * j]
        s0 = sq[2 * j]
        kap = cst[_KAP + j]
        r0 = cst[_R0 + j]
        r1 = cst[_R1 + j]
        cc = 1.0 - kap * (1.0 - c0)
        for m in range(4):
            sig = 1.0 if m % 2 == 0 else -1.0
            if m < 2:
                L = L0[j, m] - sig * r0 * q0
                dl0 = -sig * r0
                dl1 = 0.0
                h00 = 0.0
                h01 = 0.0
            else:
                L = L0[j, m] - sig * r1 * cc * q1
                ka1 = kap * (sig * r1)
                dl0 = ka1 * s0 * q1
                dl1 = -(sig * r1) * cc
                h00 = ka1 * c0 * q1
                h01 = ka1 * s0
            v1 = (BB[j, m] - 3.0 * L * L) / K4[j, m]
            v2 = -6.0 * L / K4[j, m]
            vol[4 * j + m] = (BB[j, m] - L * L) * L / K4[j, m]
            A[0, m] = v1 * dl0
            A[1, m] = v1 * dl1
            G[0, m] = -v2 * dl0 * dl0 - v1 * h00
            G[1, m] = -v2 * dl1 * dl1
            G[2, m] = -v2 * dl0 * dl1 - v1 * h01
        # trailing map: A_tt (muscles 1, 3) triangular, A_tl (muscles 0, 2)
        a_, b_, c_, d_ = A[0, 1], A[0, 3], A[1, 1], A[1, 3]
        det = a_ * d_ - b_ * c_
        i00, i01, i10, i11 = d_ / det, -b_ / det, -c_ / det, a_ / det
        T00 = -(i00 * A[0, 0] + i01 * A[1, 0])
        T01 = -(i00 * A[0, 2] + i01 * A[1, 2])
        T10 = -(i10 * A[0, 0] + i11 * A[1, 0])
        T11 = -(i10 * A[0, 2] + i11 * A[1, 2])
        r = 2 * j
        T_pairs[r, r] = T00
        T_pairs[r, r + 1] = T01
        T_pairs[r + 1, r] = T10
        T_pairs[r + 1, r + 1] = T11
        to0 = -(i00 * tau_g[r] + i01 * tau_g[r + 1])
        to1 = -(i10 * tau_g[r] + i11 * tau_g[r + 1])
        t_off[r] = to0
        t_off[r + 1] = to1
        if leading:
            u0 = u[r]
            u1 = u[r + 1]
            p[4 * j] = u0
            p[4 * j + 2] = u1
            p[4 * j + 1] = T00 * u0 + T01 * u1 + to0
            p[4 * j + 3] = T10 * u0 + T11 * u1 + to1
        else:
            for m in range(4):
                p[4 * j + m] = p_in[4 * j + m]
        k1 = 0.0
        k2 = 0.0
        kc = 0.0
        for m in range(4):
            pm = p[4 * j + m]
            k1 += G[0, m] * pm
            k2 += G[1, m] * pm
            kc += G[2, m] * pm
        K[r, r] += k1
        K[r + 1, r + 1] += k2
        K[r, r + 1] += kc
        K[r + 1, r] += kc
        for x in range(3):  # G~ = G[:, lead] + G[:, trail] T
            Gt[j, x, 0] = G[x, 0] + (G[x, 1] * T00 + G[x, 3] * T10)
            Gt[j, x, 1] = G[x, 2] + (G[x, 1] * T01 + G[x, 3] * T11)

    # ---- compliance (compliance.py) ----
    C_q = np.empty((12, 12))
    ok = _invert(K, C_q)
    JC = np.empty((3, 12))
    mul_ab(J, C_q, JC)
    C_raw = np.empty((3, 3))
    mul_ab(JC, J.T, C_raw)
    C_x = np.empty((3, 3))
    for x in range(3):
        for y in range(3):
            C_x[x, y] = 0.5 * (C_raw[x, y] + C_raw[y, x])
    cvec = np.empty(6)
    J_c = np.empty((6, 12))
    for e in range(6):
        rx, ry = _vec_index(e)
        cvec[e] = C_x[rx, ry]
        for j in range(6):
            px0 = JC[rx, 2 * j]
            px1 = JC[rx, 2 * j + 1]
            py0 = JC[ry, 2 * j]
            py1 = JC[ry, 2 * j + 1]
            w0 = px0 * py0
            w1 = px1 * py1
            w2 = px0 * py1 + px1 * py0
            for a in range(2):
                J_c[e, 2 * j + a] = -(w0 * Gt[j, 0, a] + w1 * Gt[j, 1, a] + w2 * Gt[j, 2, a])
    energy = 0.0
    joint_e = np.empty(12)
    for i in range(12):
        e0 = p[2 * i] * vol[2 * i]
        e1 = p[2 * i + 1] * vol[2 * i + 1]
        joint_e[i] = e0 + e1
        energy += e0 + e1
    if not np.isfinite(C_q.sum() + J_c.sum() + C_x.sum()):
        ok = False
    return ok, p, tip, J, K, C_q, C_x, cvec, J_c, Gt, energy, joint_e, T_pairs, t_off, vol, frames
