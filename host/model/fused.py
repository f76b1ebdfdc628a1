"""The per-cycle model in one fused pass: (q, p) or (q, leading u) -> tip, J, K_q, C_x, J_c and the rest.

Why this exists beside kinematics.py / actuation.py / gravity.py / compliance.py: at this size (12 axes,
24 muscles) a numpy call costs about a microsecond whatever it computes, so the per-cycle cost is the
number of calls, not the arithmetic. Those modules state the physics one term at a time (they stay the
reference, and tests/model/test_fused.py checks this pass against them to 1e-9); this module computes
the same quantities with as few calls as the structure allows:

- Every trigonometric and polynomial term of a U-joint is a product of one entry of [1, sin, 1 - cos, q]
  of its axis 0 with one of its axis 1 (16 features). The U-joint's homogeneous transform
  exp(S_a q_a) exp(S_b q_b) (Rodrigues: I + sin S + (1 - cos) S^2 for each), the axis-1 direction turned
  by q_a, and the muscle lengths, their first and second derivatives (routing.py) are all linear in these
  features, so one batched (6, 1, 16) @ (6, 16, 63) product yields all of them.
- The muscles are held in slot order [lead a0, lead a1, trail a0, trail a1] (muscles 0, 2, 1, 3 of the
  U-joint), so the leading/trailing splits are slices, not gathers.
- The stiffness map is kept with rows [k1, kc, kc, k2], i.e. each 2x2 block K_U,j flattened, so
  G_j p_j drops straight into K_q's diagonal blocks and into the compliance Jacobian's contraction.
- J and the gravity moment cross products of all 12 axes are one batched skew-matrix product.
- The 12x12 inverse, 3x3 eigendecomposition go through host.model.linalg (LAPACK gufuncs).

The block sparsity of dK/du (actuator stiffness is block-diagonal, gravity stiffness does not depend on
pressure) is what makes J_c 12 rank-2 updates (compliance.py); here those are one batched product.
No state is kept between calls (constants only), so one ArmModel may be shared between threads.
"""

from __future__ import annotations

import numpy as np

from host.model import jit, linalg
from host.model.compliance import VEC_COLS, VEC_ROWS
from host.model.gravity import Gravity
from host.model.kinematics import _LEVI_CIVITA, Chain
from host.model.mckibben import FOUR_PI
from host.model.morphology import N_AXES, N_UJOINTS
from host.model.routing import SIGMA, Routing

# slot n of a U-joint holds its muscle m = PERM[n] (the permutation is its own inverse)
PERM = np.array([0, 2, 1, 3])
# Flat indices into a 12x12 matrix of the six 2x2 diagonal blocks, in (j, row, col) order.
BLOCK_FLAT = ((2 * np.arange(N_UJOINTS)[:, None, None] + np.arange(2)[None, :, None]) * N_AXES
              + 2 * np.arange(N_UJOINTS)[:, None, None] + np.arange(2)[None, None, :]).reshape(-1)
_VEC_FLAT = VEC_ROWS * 3 + VEC_COLS
_VEC_RC = np.concatenate((VEC_ROWS, VEC_COLS))
_ADJ = np.array([3, 1, 2, 0])  # adjugate of a row-major 2x2 [a, b, c, d] is [d, -b, -c, a]
_ADJ_SIGN = np.array([1.0, -1.0, -1.0, 1.0])

# Column layout of the per-U-joint product Y (6, 63); each muscle block is 4 slots wide.
_L = slice(0, 4)  # lengths
_S = slice(4, 28)  # [d0, d0, d0, d1, d1, d1]: dL/dq0 and dL/dq1, repeated so two windows give the products
_H = slice(28, 44)  # [h00, h01, h01, 0]: the second derivatives, in the [k1, kc, kc, k2] row order
_U = slice(44, 60)  # the U-joint transform (4, 4), row-major
_ROT = slice(60, 63)  # axis 1 at q_a in the link frame
_N_COLS = 63


# Layout of the packed constants (one array argument: each array passed to a compiled function costs
# its own unboxing on every call).
_SIZES = (("S1", 192), ("S2", 192), ("V", 252), ("ax1", 18), ("ax1c", 18), ("ax1p", 18), ("L0", 24),
          ("r0", 6), ("r1", 6), ("kappa", 6), ("BB", 24), ("K4", 24), ("msel", 42), ("mdist", 6), ("g", 3))
OFFSETS: dict[str, int] = {}
_o = 0
for _name, _n in _SIZES:
    OFFSETS[_name] = _o
    _o += _n
N_CONST = _o


def pack_constants(chain: Chain, routing: Routing, B: np.ndarray, N: np.ndarray, grav: Gravity) -> np.ndarray:
    """The morphology's constants in the layout above (B, N per U-joint (6, 4), muscle order)."""
    c = np.zeros(N_CONST)
    parts = {
        "S1": chain._S1, "S2": chain._S2, "V": chain._V, "ax1": chain._ax1, "ax1c": chain._ax1_cross,
        "ax1p": chain._ax1_par, "L0": routing.L0, "r0": routing.r0[:, 0], "r1": routing.r1[:, 0],
        "kappa": routing.kappa[:, 0], "BB": B * B, "K4": FOUR_PI * N * N, "msel": grav.mass_sel[0::2],
        "mdist": grav.mass_distal[0::2], "g": grav.g,
    }
    for name, n in _SIZES:
        a = np.asarray(parts[name], dtype=float).reshape(-1)
        if a.size != n:
            raise ValueError(f"packed constant {name}: expected {n} values, got {a.size}")
        c[OFFSETS[name]:OFFSETS[name] + n] = a
    return c
_ZEROS12 = np.zeros(N_AXES)  # placeholder for the unused pressure argument (never written)
_ZEROS24 = np.zeros(24)
def compiled_kernels() -> object | None:
    """host.model.kernels (numba), imported on first use; None where numba is missing or disabled
    (``UMARM_NO_JIT=1``), in which case the numpy pass below serves every call."""
    return jit.compiled("host.model.kernels")


def _feature(ia: int, ib: int) -> int:
    """Index of Z_a[ia] * Z_b[ib] among the 16 features, Z = [1, sin q, 1 - cos q, q]."""
    return 4 * ia + ib


class FusedModel:
    """Constants of one morphology laid out for the fused pass (built once by ArmModel)."""

    def __init__(self, chain: Chain, routing: Routing, B: np.ndarray, N: np.ndarray, grav: Gravity) -> None:
        M = np.zeros((N_UJOINTS, 16, _N_COLS))
        S1, S2 = chain._S1, chain._S2
        eye = np.eye(4)
        for j in range(N_UJOINTS):
            a, b = 2 * j, 2 * j + 1
            Ma, Mb = (eye, S1[a], S2[a]), (eye, S1[b], S2[b])
            for ia in range(3):
                for ib in range(3):
                    M[j, _feature(ia, ib), _U] = (Ma[ia] @ Mb[ib]).reshape(16)
        # axis 1 turned by q_a about axis 0 (Rodrigues): v + sin (w x v) + (1 - cos) (w (w.v) - v)
        M[:, _feature(0, 0), _ROT] = chain._ax1
        M[:, _feature(1, 0), _ROT] = chain._ax1_cross
        M[:, _feature(2, 0), _ROT] = chain._ax1_par - chain._ax1
        # Muscle geometry (routing.py): per slot n, muscle m = PERM[n], sign sigma, axis m // 2.
        one, q0, q1 = _feature(0, 0), _feature(3, 0), _feature(0, 3)
        s0, v0, s0q1, v0q1 = _feature(1, 0), _feature(2, 0), _feature(1, 3), _feature(2, 3)
        L0 = routing.L0
        r0, r1, kappa = routing.r0[:, 0], routing.r1[:, 0], routing.kappa[:, 0]

        def put(block: int, n: int, feature: int, value: np.ndarray) -> None:
            M[:, feature, 4 * block + n] += value

        for n, m in enumerate(PERM):
            sig = SIGMA[m]
            put(0, n, one, L0[:, m])
            if m < 2:  # axis 0: L = L0 - sigma r0 q0, linear in q0 only
                put(0, n, q0, -sig * r0)
                for blk in (1, 2, 3):
                    put(blk, n, one, -sig * r0)
            else:  # axis 1: L = L0 - sigma r1 c q1, c = 1 - kappa (1 - cos q0)
                skr = sig * r1 * kappa
                put(0, n, q1, -sig * r1)
                put(0, n, v0q1, skr)
                for blk in (1, 2, 3):  # dL/dq0 = sigma r1 kappa sin q0 q1
                    put(blk, n, s0q1, skr)
                for blk in (4, 5, 6):  # dL/dq1 = -sigma r1 c
                    put(blk, n, one, -sig * r1)
                    put(blk, n, v0, skr)
                put(7, n, q1, skr)  # d2L/dq0^2 = sigma r1 kappa cos q0 q1
                put(7, n, v0q1, -skr)
                for blk in (8, 9):  # d2L/dq0 dq1 = sigma r1 kappa sin q0
                    put(blk, n, s0, skr)
        self._M = M
        self._cst = pack_constants(chain, routing, B, N, grav)  # for the compiled pass (kernels.py)
        self._Z0 = np.zeros((4, N_AXES))
        self._Z0[0] = 1.0
        self._V = chain._V.copy()  # (7, 4, 9) per-link columns (kinematics.Chain.pose); column 3 per call
        self._eye4 = eye
        self._LC9 = _LEVI_CIVITA.transpose(0, 2, 1).reshape(9, 3)  # (i, k) x j: [a]x flattened = LC9 @ a
        B, N = B[:, PERM], N[:, PERM]
        self._BB = B * B
        self._k = FOUR_PI * N * N
        self.g = grav.g
        self._g_cross = grav._g_cross
        self._msel = grav.mass_sel[0::2]  # (6, 7): both axes of a U-joint move the same links
        self._mdist = grav.mass_distal[0::2, None]  # (6, 1)
        self._upper = np.triu(np.ones((N_AXES, N_AXES), dtype=bool))

    # ------------------------------------------------------------------------------------ the pass
    def _geometry(self, q: np.ndarray, gravity: bool) -> tuple[np.ndarray, ...]:
        """(Y (6, 63), W (7, 4, 9) = the chain's per-link columns in the world, J (3, 12), K_g or zeros,
        tau_g or None)."""
        Z = self._Z0.copy()
        np.sin(q, out=Z[1])
        np.cos(q, out=Z[2])
        np.subtract(1.0, Z[2], out=Z[2])
        Z[3] = q
        F = Z[:, 0::2].T[:, :, None] * Z[:, 1::2].T[:, None, :]  # (6, 4, 4) features per U-joint
        Y = np.matmul(F.reshape(N_UJOINTS, 1, 16), self._M).reshape(N_UJOINTS, _N_COLS)
        U = Y[:, _U].reshape(N_UJOINTS, 4, 4)
        Pe = np.empty((7, 4, 4))  # Pe[k]: product of the first k U-joint transforms (moves link k)
        Pe[0] = self._eye4
        Pe[1] = U[0]
        for k in range(1, N_UJOINTS):
            np.matmul(Pe[k], U[k], out=Pe[k + 1])
        V = self._V.copy()
        V[:-1, :3, 3] = Y[:, _ROT]
        W = Pe @ V
        tip = W[-1, :3, 4]
        pivot = W[:-1, :3, 0]  # (6, 3) U-joint centres
        X = np.empty((N_UJOINTS, 3, 2))  # per U-joint: [tip - r_j, w_j] (w_j: distal mass moment)
        np.subtract(tip, pivot, out=X[:, :, 0])
        np.subtract(self._msel @ W[:, :3, 1], self._mdist * pivot, out=X[:, :, 1])
        ax = W[:-1, :3, 2:4]  # (6, 3, 2) world axes [j, xyz, a]
        skew = (self._LC9 @ ax).reshape(N_UJOINTS, 3, 3, 2).transpose(0, 3, 1, 2)  # [j, a] -> [axis]x
        cr = skew @ X[:, None]  # (6, 2, 3, 2): [j, a, xyz, (tip lever, mass moment)]
        J = cr[..., 0].reshape(N_AXES, 3).T
        if not gravity:
            return Y, W, J, np.zeros((N_AXES, N_AXES)), None
        v = cr[..., 1].reshape(N_AXES, 3)  # omega_l x w_l (gravity.py)
        A = (ax.transpose(0, 2, 1).reshape(N_AXES, 3) @ self._g_cross) @ v.T
        return Y, W, J, np.where(self._upper, A, A.T), v @ self.g

    def _muscles(self, Y: np.ndarray) -> tuple[np.ndarray, ...]:
        """(L, G4 (6, 4, 4) rows [k1, kc, kc, k2], A (6, 2, 4) torque map, Ainv (6, 2, 2), T (6, 2, 2));
        slot order."""
        L = Y[:, _L]
        v1 = (self._BB - 3.0 * L * L) / self._k  # dV/dL (mckibben.py)
        nv2 = (6.0 * L) / self._k  # -d2V/dL2
        S = Y[:, _S].reshape(N_UJOINTS, 6, 4)
        G4 = nv2[:, None, :] * (S[:, 0:4] * S[:, 2:6]) - v1[:, None, :] * Y[:, _H].reshape(N_UJOINTS, 4, 4)
        A = v1[:, None, :] * S[:, 2:4]
        f = A[:, :, 2:].reshape(N_UJOINTS, 4)  # A_tt, triangular (actuation.trailing_map)
        det = f[:, 0] * f[:, 3] - f[:, 1] * f[:, 2]
        Ainv = (f[:, _ADJ] * _ADJ_SIGN / det[:, None]).reshape(N_UJOINTS, 2, 2)
        T = -Ainv @ A[:, :, :2]
        return L, G4, Ainv, T

    def _volumes(self, L: np.ndarray) -> np.ndarray:
        return (self._BB - L * L) * L / self._k

    @staticmethod
    def _stiffness(Kg: np.ndarray, G4: np.ndarray, p_slot: np.ndarray) -> np.ndarray:
        K = Kg  # a fresh array from _geometry, safe to add into
        K.reshape(-1)[BLOCK_FLAT] += (G4 @ p_slot[:, :, None]).reshape(-1)
        return K

    @staticmethod
    def _leading_slots(u: np.ndarray, Ainv: np.ndarray, T: np.ndarray,
                       tau_g: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(p in slots (6, 4), t_offset (6, 2)): trailing = T_j u_j + t_j holds the torque balance."""
        uj = u.reshape(N_UJOINTS, 2)
        if tau_g is None:
            t_off = np.zeros((N_UJOINTS, 2))
            trail = (T @ uj[:, :, None])[:, :, 0]
        else:
            t_off = -(Ainv @ tau_g.reshape(N_UJOINTS, 2, 1))[:, :, 0]
            trail = (T @ uj[:, :, None])[:, :, 0] + t_off
        return np.concatenate((uj, trail), axis=1), t_off

    @staticmethod
    def _compliance_jacobian(JC: np.ndarray, G4: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J_c (6, 12), G~ (6, 4, 2) rows [k1, kc, kc, k2]); compliance.compliance_jacobian, batched."""
        Gt = G4[:, :, :2] + G4[:, :, 2:] @ T
        P = JC.reshape(3, N_UJOINTS, 2)[_VEC_RC]  # (12, 6, 2): the rows, then the columns of vec(C)
        Q = (P[:6, :, :, None] * P[6:, :, None, :]).reshape(6, N_UJOINTS, 4).transpose(1, 0, 2)
        return (-(Q @ Gt)).transpose(1, 0, 2).reshape(6, N_AXES), Gt

    # ------------------------------------------------------------------------------ entry points
    def _compiled(self, q: np.ndarray, p: np.ndarray | None, u: np.ndarray | None,
                  gravity: bool) -> tuple | None:
        """The compiled pass's results, or None (no numba, an unexpected shape, or a failure such as a
        singular K_q: the numpy pass then runs and raises or propagates as the model always did)."""
        kernel = compiled_kernels()
        if kernel is None or q.shape != (N_AXES,):
            return None
        if u is None:
            if p.shape != (24,):
                return None
            r = kernel.model_pass(np.ascontiguousarray(q), np.ascontiguousarray(p), _ZEROS12, False,
                                  bool(gravity), self._cst)
        else:
            if u.shape != (N_AXES,):
                return None
            r = kernel.model_pass(np.ascontiguousarray(q), _ZEROS24, np.ascontiguousarray(u), True,
                                  bool(gravity), self._cst)
        return r if r[0] else None

    def state_terms(self, q: np.ndarray, p: np.ndarray | None, u: np.ndarray | None,
                    gravity: bool) -> tuple:
        """Everything of ``ModelState`` after (q, p, gravity), in its field order; pass p or u."""
        r = self._compiled(q, p, u, gravity)
        if r is None:
            return self.state_terms_numpy(q, p, u, gravity)
        _, p_full, tip, J, K, C_q, C_x, cvec, J_c, Gt, energy, je = r[:12]
        w, V = linalg.eigh(C_x)
        lo, hi = w.tolist()[::2]
        iso = lo / hi if hi > 0 else 0.0
        return (p_full if p is None else p, tip, J, K, C_q, C_x, cvec, J_c, Gt, w, V, iso, energy, je)

    def state_terms_numpy(self, q: np.ndarray, p: np.ndarray | None, u: np.ndarray | None,
                          gravity: bool) -> tuple:
        """:meth:`state_terms` by numpy only (the fallback; also what the tests hold the compiled pass to)."""
        Y, W, J, Kg, tau_g = self._geometry(q, gravity)
        L, G4, Ainv, T = self._muscles(Y)
        if u is None:
            p_slot = p.reshape(N_UJOINTS, 4)[:, PERM]
        else:
            p_slot, _ = self._leading_slots(u, Ainv, T, tau_g)
            p = p_slot[:, PERM].reshape(-1)
        K = self._stiffness(Kg, G4, p_slot)
        C_q = linalg.inv(K)
        JC = J @ C_q
        C_x = JC @ J.T
        C_x = 0.5 * (C_x + C_x.T)
        J_c, Gt = self._compliance_jacobian(JC, G4, T)
        w, V = linalg.eigh(C_x)
        iso = float(w[0] / w[-1]) if w[-1] > 0 else 0.0
        pv = p_slot * self._volumes(L)
        return (p, W[-1, :3, 4], J, K, C_q, C_x, C_x.reshape(-1)[_VEC_FLAT], J_c, Gt[:, [0, 3, 1]], w, V, iso,
                float(pv.sum()), (pv[:, :2] + pv[:, 2:]).reshape(-1))

    def reference_terms(self, q: np.ndarray, u: np.ndarray, gravity: bool) -> tuple:
        """The controller's reference state at (q, leading u): (p (24,), tip, J, C_x, vec C_x, J_c,
        T_pairs (12, 12), t_offset (12,), volumes (24,), joint energy (12,), link frames (7, 4, 4))."""
        r = self._compiled(q, None, u, gravity)
        if r is None:
            return self.reference_terms_numpy(q, u, gravity)
        _, p, tip, J, _K, _C_q, C_x, cvec, J_c, _Gt, _e, je, T_pairs, t_off, vol, frames = r
        return p, tip, J, C_x, cvec, J_c, T_pairs, t_off, vol, je, frames

    def reference_terms_numpy(self, q: np.ndarray, u: np.ndarray, gravity: bool) -> tuple:
        """:meth:`reference_terms` by numpy only."""
        Y, W, J, Kg, tau_g = self._geometry(q, gravity)
        L, G4, Ainv, T = self._muscles(Y)
        p_slot, t_off = self._leading_slots(u, Ainv, T, tau_g)
        K = self._stiffness(Kg, G4, p_slot)
        JC = J @ linalg.inv(K)
        C_x = JC @ J.T
        C_x = 0.5 * (C_x + C_x.T)
        J_c, _ = self._compliance_jacobian(JC, G4, T)
        T_pairs = np.zeros((N_AXES, N_AXES))
        T_pairs.reshape(-1)[BLOCK_FLAT] = T.reshape(-1)
        vol = self._volumes(L)
        pv = p_slot * vol
        return (p_slot[:, PERM].reshape(-1), W[-1, :3, 4], J, C_x, C_x.reshape(-1)[_VEC_FLAT], J_c, T_pairs,
                t_off.reshape(-1), vol[:, PERM].reshape(-1), (pv[:, :2] + pv[:, 2:]).reshape(-1),
                W[:, :, 5:9])

    def volumes(self, q: np.ndarray) -> np.ndarray:
        """Muscle volumes (24,) m^3 at q (ArmModel.muscle_volumes), compiled where numba is available."""
        kernel = compiled_kernels()
        if kernel is not None and q.shape == (N_AXES,):
            return kernel.volumes(np.ascontiguousarray(q, dtype=float), self._cst)
        return self._volumes(self._muscle_lengths(q))[:, PERM].reshape(-1)

    def _muscle_lengths(self, q: np.ndarray) -> np.ndarray:
        return self._geometry(np.asarray(q, dtype=float), False)[0][:, _L]

    def tip_and_compliance(self, q: np.ndarray, p: np.ndarray | None,
                           gravity: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """(tip (3,), C_x (3, 3) or None when p is None) at (q, p): the measured-state diagnostics."""
        kernel = compiled_kernels()
        if kernel is not None and q.shape == (N_AXES,):
            if p is None:
                return kernel.tip_position(np.ascontiguousarray(q), self._cst), None
            r = self._compiled(q, p, None, gravity)
            if r is not None:
                return r[2], r[6]
        return self.tip_and_compliance_numpy(q, p, gravity)

    def tip_and_compliance_numpy(self, q: np.ndarray, p: np.ndarray | None,
                                 gravity: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`tip_and_compliance` by numpy only."""
        Y, W, J, Kg, _ = self._geometry(q, gravity and p is not None)
        if p is None:
            return W[-1, :3, 4], None
        _, G4, _, _ = self._muscles(Y)
        K = self._stiffness(Kg, G4, p.reshape(N_UJOINTS, 4)[:, PERM])
        C_x = J @ linalg.inv(K) @ J.T
        return W[-1, :3, 4], 0.5 * (C_x + C_x.T)
