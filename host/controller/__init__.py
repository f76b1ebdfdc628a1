"""The host controller: IK, inverse compliance, dual-loop PID, composed in :class:`Controller`."""

from host.controller.config import ControllerConfig, parse_controller
from host.controller.core import Controller, ControllerFaultError, Measurement, StepOutput, compliance_error

__all__ = [
    "Controller",
    "ControllerConfig",
    "ControllerFaultError",
    "Measurement",
    "StepOutput",
    "compliance_error",
    "parse_controller",
]
