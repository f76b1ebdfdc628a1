"""The compiled controller kernels (host/controller/kernels.py) against their numpy bodies.

The IK step, the IC step, the PID and the dual loop run compiled where numba is installed (issue 16:
speed); the numpy bodies are the reference. Random but representative inputs (reference states of the
baseline arm at random postures, random targets, weights and PID states) must give the same results to
1e-9 relative, and the PID / dual-loop state must evolve identically over many steps.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from host.controller import compiled
from host.controller.config import ControllerConfig
from host.controller.dual_loop import DualLoop
from host.controller.ic import IcConfig, ic_step
from host.controller.ik import IkConfig, ik_step
from host.controller.pid import PidGains, VectorPid
from host.controller.reference_model import evaluate_reference
from host.model.arm import LEADING_MUSCLES, load_arm
from host.tasks.compliance import vec

pytest.importorskip("numba")
ARM = load_arm("baseline")
RTOL = 1e-9


def close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    scale = max(float(np.max(np.abs(b))), 1e-300)
    err = float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale
    assert err <= RTOL, f"{what}: relative error {err:.3g}"


def states(n: int = 12, seed: int = 160):
    rng = np.random.default_rng(seed)
    for k in range(n):
        reach = 0.9 if k % 2 else 0.3
        q = rng.uniform(reach * ARM.q_min, reach * ARM.q_max)
        u = rng.uniform(0.3 * ARM.p_max[LEADING_MUSCLES], 0.7 * ARM.p_max[LEADING_MUSCLES])
        yield rng, q, u, evaluate_reference(ARM, q, u)


def test_kernels_are_loaded() -> None:
    assert compiled.kernels() is not None


@pytest.mark.parametrize("posture", [True, False])
def test_ik_step_equals_numpy(posture: bool) -> None:
    cfg = IkConfig(max_step_rad=0.05)
    for rng, q, _u, ref in states():
        assert np.array_equal(ref.q, q)
        x_d = ref.tip + rng.normal(0.0, 0.02, 3)
        w = rng.uniform(0.0, 5.0, 12) if posture else None
        q_n = rng.uniform(0.2 * ARM.q_min, 0.2 * ARM.q_max)
        a = ik_step(ref, x_d, ARM.q_min, ARM.q_max, cfg, q_n, w)
        b = ik_step(ref, x_d, ARM.q_min, ARM.q_max, cfg, q_n, w, use_kernel=False)
        close(a.dq, b.dq, "dq")
        close(a.error, b.error, "error")


@pytest.mark.parametrize("max_step", [1.0, 0.02])
def test_ic_step_equals_numpy(max_step: float) -> None:
    cfg = IcConfig(max_step=max_step)
    lo, hi = np.full(24, 20e3), np.full(24, 380e3)
    for rng, _q, u, ref in states():
        stiff = rng.uniform(5.0, 12.0, 3)
        C_d = np.diag(1.0 / stiff)
        w = rng.uniform(0.0, 1.0, 6)
        w[rng.integers(0, 6)] = 0.0
        assert np.array_equal(ref.u, u)
        a = ic_step(ref, vec(C_d), w, lo, hi, cfg)
        b = ic_step(ref, vec(C_d), w, lo, hi, cfg, use_kernel=False)
        close(a.du, b.du, "du")
        close(a.error, b.error, "error")
        close(a.energy_grad, b.energy_grad, "energy_grad")


def test_pid_and_dual_loop_evolve_as_numpy() -> None:
    """Many steps with saturation, the start-up hold (integrate False) and the first step without a
    previous measurement: outputs and every piece of PID state stay equal."""
    cfg = ControllerConfig()
    p_lo, p_hi = np.full(24, 10e3), np.full(24, 390e3)
    fast, slow = DualLoop(cfg.loops, 12, p_lo, p_hi), DualLoop(cfg.loops, 12, p_lo, p_hi)
    pid_fast = VectorPid(PidGains(kp=2.0, ki=5.0, kd=0.1, out_limit=1.0, i_limit=0.5), 12)
    pid_slow = copy.deepcopy(pid_fast)
    rng = np.random.default_rng(16)
    for k in range(200):
        integrate = k > 20
        q_d, q = rng.normal(0, 0.3, 12), rng.normal(0, 0.3, 12)
        e_d, e = rng.uniform(5, 40, 12), rng.uniform(5, 40, 12)
        vp = rng.uniform(1e-4, 2e-4, 12)
        ff_p, ff_m = rng.uniform(0, 400e3, 12), rng.uniform(0, 400e3, 12)
        a = fast.step(q_d, q, e_d, e, vp, ff_p, ff_m, 1 / 150, integrate)
        b = slow.step(q_d, q, e_d, e, vp, ff_p, ff_m, 1 / 150, integrate, use_kernel=False)
        for f in ("p_plus", "p_minus", "differential", "common"):
            close(getattr(a, f), getattr(b, f), f)
        err = rng.normal(0, 1, 12)
        out = pid_fast.step(err, q, 1 / 150, integrate)
        close(out, pid_slow._step_numpy(err, q, 1 / 150, integrate), "pid")
        for x, y in ((fast.angle, slow.angle), (fast.energy, slow.energy), (pid_fast, pid_slow)):
            close(x.integral, y.integral, "integral")
            close(x.d_state, y.d_state, "d_state")
            assert (x.prev_meas is None) is (y.prev_meas is None)
            if y.prev_meas is not None:
                close(x.prev_meas, y.prev_meas, "prev_meas")
        if k == 100:
            fast.reset()
            slow.reset()


def test_a_controller_is_ready_to_run_once_built() -> None:
    """Construction compiles (or loads from numba's cache) every kernel with the very signatures a
    cycle uses: the first control cycles must not load one (a 15-25 ms stall once lost every node of a
    real-time HIL run, 3 cycles after start-up, when the dual loop's strided feedforward views met a
    warm-up made with contiguous arrays)."""
    import host.controller.kernels as ck
    import host.model.kernels as mk
    from host.controller.core import Controller, Measurement
    from host.tasks.spec import parse_task

    task = parse_task({"trajectory": {"kind": "hold", "duration_s": 4.0}}, "hold.toml")
    ctl = Controller(ARM, task, ControllerConfig(), 150.0)
    dispatchers = [f for mod in (ck, mk) for f in vars(mod).values() if hasattr(f, "signatures")]
    before = {f: len(f.signatures) for f in dispatchers}
    q, p = ARM.default_state()
    ctl.reset(Measurement(q.copy(), p.copy()))
    for k in range(320):  # through the start-up ramp (no integration) into integrating control
        out = ctl.step(Measurement(q.copy(), p.copy()), k / 150.0)
        ctl.diagnose(out, Measurement(q.copy(), p.copy()))
    grown = [f.__name__ for f in dispatchers if len(f.signatures) != before[f]]
    assert grown == [], f"kernels compiled in the control loop, not at construction: {grown}"
