"""Controller configuration: gains and limits (TOML ``[controller.*]``), with the shipped defaults.

Why a file and not constants: gains are tuned per arm on the bench and on the real system, and the
pressure limits are a safety setting the operator must be able to see and tighten.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from dbc.names import PRESSURE_MAX_KPA
from host.controller.dual_loop import DualLoopGains
from host.controller.ic import IcConfig
from host.controller.ik import IkConfig
from host.controller.pid import PidGains
from host.fields import Fields

if TYPE_CHECKING:
    from host.controller.reference_model import ReferenceState

PROTOCOL_MAX_KPA = PRESSURE_MAX_KPA  # HOST_TARGETS signal range (the protocol table)


class ComplianceUpdate(Protocol):
    """How the controller moves its leading pressures each cycle: ``host.controller.ic.IcStep`` (one IC
    step, the default) or a strategy an experiment plugs in (the figure-8 global baseline), never from a
    file.

    Called once per cycle with the reference state the previous cycle left, the compliance target C_x,d
    (3, 3), its weights (6,) and the controller's pressure limits (24,) Pa (each strategy keeps its own
    margin inside them); returns new leading pressures u (12,) Pa when it has an update, None to keep the
    current ones. It runs inside the real-time loop, so it must not block (a slow solver runs elsewhere
    and is polled here).
    """

    def __call__(self, ref: ReferenceState, C_d: np.ndarray, weights: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray) -> np.ndarray | None: ...


@dataclass(frozen=True)
class ControllerConfig:
    ik: IkConfig = field(default_factory=IkConfig)
    ic: IcConfig = field(default_factory=IcConfig)
    loops: DualLoopGains = field(
        default_factory=lambda: DualLoopGains(
            angle=PidGains(kp=40e3, ki=300e3, kd=8e3, out_limit=150e3, i_limit=100e3, d_cutoff_hz=3.0),
            energy=PidGains(kp=0.3, ki=2.0, kd=0.0, out_limit=80e3, i_limit=60e3, d_cutoff_hz=15.0),
        )
    )
    p_min_kpa: float = 0.0  # intersected with the arm's own limits
    p_max_kpa: float = 400.0
    slew_kpa_per_s: float = 1500.0  # per muscle command rate limit
    ramp_s: float = 2.0  # start-up blend from the measured to the controller's pressures
    safe_kpa: float = 0.0  # what every muscle is commanded at a safe stop (vented)
    gravity: bool = True  # model with gravity (the arm hangs; the plant has gravity)
    feedforward: bool = True  # model equilibrium pressures as feedforward (the paper had none)
    posture_energy_gain: float = 1.0  # scales the joint-energy posture signal fed to the IK null space
    measured_compliance_every: int = 1  # evaluate C_x at the measured state every n cycles (logging)
    compliance_update: ComplianceUpdate | None = None  # None: IcStep(ic), one IC step per cycle
    # "umarm": IK and IC step on the reference state (q_d, u_d), feedforward on; "paper": Algorithm 1 as
    # printed, IK and IC step from the measured (q, p) every cycle (host.controller.core explains both).
    mode: str = "umarm"


MODES = ("umarm", "paper")


def paper_mode(cfg: ControllerConfig) -> ControllerConfig:
    """The paper's Algorithm 1 as printed: steps from the measured state, no feedforward (the paper's
    "PID without feedforward"), the actuator-only K_q (``gravity = False``, which also drops gravity from
    the model's torque balance the IC and the energy targets use)."""
    return replace(cfg, mode="paper", feedforward=False, gravity=False)


def _pid(f: Fields, d: PidGains, unit_scale: float) -> PidGains:
    """Gains given in kPa units in the file (angle loop: kPa/rad), stored in Pa."""
    f.reject_unknown(["kp", "ki", "kd", "out_limit", "i_limit", "d_cutoff_hz"])
    s = unit_scale
    return PidGains(
        kp=f.number("kp", d.kp / s, lo=0.0) * s,
        ki=f.number("ki", d.ki / s, lo=0.0) * s,
        kd=f.number("kd", d.kd / s, lo=0.0) * s,
        out_limit=f.number("out_limit", d.out_limit / 1e3, lo=0.0) * 1e3,
        i_limit=f.number("i_limit", d.i_limit / 1e3, lo=0.0) * 1e3,
        d_cutoff_hz=f.number("d_cutoff_hz", d.d_cutoff_hz, lo=0.0, lo_open=True),
    )


def parse_controller(f: Fields) -> ControllerConfig:
    """``f`` is the ``[controller]`` table."""
    d = ControllerConfig()
    f.reject_unknown(
        [
            "ik",
            "ic",
            "angle_loop",
            "energy_loop",
            "p_min_kpa",
            "p_max_kpa",
            "slew_kpa_per_s",
            "ramp_s",
            "safe_kpa",
            "gravity",
            "feedforward",
            "posture_energy_gain",
            "measured_compliance_every",
            "mode",
        ]
    )
    mode = f.string("mode", d.mode, choices=MODES)
    if mode == "paper":  # the mode's own defaults; a file may still set gravity/feedforward explicitly
        d = paper_mode(d)
    ik = f.sub("ik")
    ik.reject_unknown(["gain", "damping", "max_step_rad", "limit_margin_rad", "barrier_gain", "posture_gain"])
    ikc = IkConfig(
        gain=ik.number("gain", d.ik.gain, lo=0.0, hi=1.0, lo_open=True),
        damping=ik.number("damping", d.ik.damping, lo=0.0),
        max_step_rad=ik.number("max_step_rad", d.ik.max_step_rad, lo=0.0, lo_open=True),
        limit_margin_rad=ik.number("limit_margin_rad", d.ik.limit_margin_rad, lo=0.0),
        barrier_gain=ik.number("barrier_gain", d.ik.barrier_gain, lo=0.0),
        posture_gain=ik.number("posture_gain", d.ik.posture_gain, lo=0.0),
    )
    ic = f.sub("ic")
    ic.reject_unknown(["damping", "barrier_weight", "energy_gain", "max_step", "boundary_fraction", "margin"])
    icc = IcConfig(
        damping=ic.number("damping", d.ic.damping, lo=0.0),
        barrier_weight=ic.number("barrier_weight", d.ic.barrier_weight, lo=0.0),
        energy_gain=ic.number("energy_gain", d.ic.energy_gain, lo=0.0),
        max_step=ic.number("max_step", d.ic.max_step, lo=0.0, lo_open=True),
        boundary_fraction=ic.number(
            "boundary_fraction", d.ic.boundary_fraction, lo=0.0, hi=1.0, lo_open=True
        ),
        # a margin near half the range leaves no band for the reference pressures
        margin=ic.number("margin", d.ic.margin, lo=0.0, hi=0.45),
    )
    loops = DualLoopGains(
        angle=_pid(f.sub("angle_loop"), d.loops.angle, 1e3),
        energy=_pid(f.sub("energy_loop"), d.loops.energy, 1.0),
    )
    p_min = f.number("p_min_kpa", d.p_min_kpa, lo=0.0, hi=PROTOCOL_MAX_KPA)
    p_max = f.number("p_max_kpa", d.p_max_kpa, lo=0.0, hi=PROTOCOL_MAX_KPA)
    if p_max <= p_min:
        raise f.fail("p_max_kpa", p_max, f"greater than p_min_kpa = {p_min:g}")
    safe = f.number("safe_kpa", d.safe_kpa, lo=0.0, hi=PROTOCOL_MAX_KPA)
    if not p_min <= safe <= p_max:
        raise f.fail("safe_kpa", safe, f"within [p_min_kpa, p_max_kpa] = [{p_min:g}, {p_max:g}]")
    return ControllerConfig(
        ik=ikc,
        ic=icc,
        loops=loops,
        p_min_kpa=p_min,
        p_max_kpa=p_max,
        slew_kpa_per_s=f.number("slew_kpa_per_s", d.slew_kpa_per_s, lo=0.0, lo_open=True),
        ramp_s=f.number("ramp_s", d.ramp_s, lo=0.0),
        safe_kpa=safe,
        gravity=f.boolean("gravity", d.gravity),
        feedforward=f.boolean("feedforward", d.feedforward),
        posture_energy_gain=f.number("posture_energy_gain", d.posture_energy_gain, lo=0.0),
        measured_compliance_every=f.integer("measured_compliance_every", d.measured_compliance_every, lo=0),
        mode=mode,
    )
