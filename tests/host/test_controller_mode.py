"""The two controller modes: "umarm" steps IK and IC from its reference state, "paper" (Algorithm 1 as
printed) from the measured state, without feedforward and with the actuator-only K_q."""

from __future__ import annotations

import numpy as np
import pytest

from host.config import parse_host_config
from host.controller import Controller, ControllerConfig, Measurement
from host.controller.config import paper_mode
from host.model.arm import load_arm
from host.tasks import parse_task
from umarm_errors import ConfigError

ARM = load_arm("baseline")
RATE = 150.0
TASK = {"trajectory": {"kind": "point_to_point", "hold_s": 3.0,
                       "waypoints": [{"at_s": 2.0, "position_m": [0.04, -0.03, 0.01]}]},
        "compliance": {"schedule": [{"at_s": 0.0, "profile": "x-soft/y-stiff"}]}}


def q_d_after_two_cycles(cfg: ControllerConfig, q_second: np.ndarray) -> np.ndarray:
    """The reference the controller commands after a second measurement at ``q_second``."""
    ctl = Controller(ARM, parse_task(TASK, "t"), cfg, RATE)
    q, p = ARM.default_state()
    ctl.step(Measurement(q, p), 0.0)
    return ctl.step(Measurement(q_second, p), 1.0 / RATE).q_d


def test_the_paper_mode_steps_from_the_measurement_and_umarm_from_its_reference() -> None:
    q_a = np.zeros(12)
    q_b = np.full(12, 0.05)
    umarm = ControllerConfig(measured_compliance_every=0)
    paper = paper_mode(umarm)
    # umarm: the measurement enters only the PIDs, so the reference does not depend on it
    assert np.array_equal(q_d_after_two_cycles(umarm, q_a), q_d_after_two_cycles(umarm, q_b))
    # paper: one IK step from the measured q (a step is at most max_step_rad per axis)
    moved = q_d_after_two_cycles(paper, q_b)
    assert np.max(np.abs(moved - q_b)) <= umarm.ik.max_step_rad + 1e-12
    assert np.max(np.abs(moved - q_d_after_two_cycles(paper, q_a))) > 0.04


def test_the_host_config_selects_the_mode_with_its_defaults() -> None:
    cfg = parse_host_config({"controller": {"mode": "paper"}}, "host.toml").controller
    assert (cfg.mode, cfg.feedforward, cfg.gravity) == ("paper", False, False)
    cfg = parse_host_config({"controller": {"mode": "paper", "gravity": True}}, "host.toml").controller
    assert (cfg.mode, cfg.gravity) == ("paper", True)  # an explicit setting wins over the mode's default
    assert parse_host_config({}, "host.toml").controller.mode == "umarm"
    with pytest.raises(ConfigError, match=r"host.toml.*controller.mode.*'algorithm1'"):
        parse_host_config({"controller": {"mode": "algorithm1"}}, "host.toml")
