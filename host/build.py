"""The one way the host program is made: ``umarm host`` (real time, the deployed path) and the bench
runners (``bench.system``, virtual time or a child-process bench) build it here.

Why one builder: the two used to wire ``HostApp`` each with their own arguments and checks, so a host
on the bench could differ from the one deployed in a default nobody looked at (the control rate, the
CPU clock that measures the controller step). Everything user-fixable is checked before the bus sees a
frame; the caller loads the arm, task, config, protocol and pose source (their own errors name their
files).
"""

from __future__ import annotations

from collections.abc import Callable

import can

from dbc.protocol import Protocol
from host.app import HostApp
from host.config import HostConfig
from host.model.arm import ArmModel
from host.pose_source import PoseSource
from host.rates import check_duration_s, check_rate_hz
from host.runlog.run_folder import RunFolder
from host.tasks.spec import Task


def build_host(arm: ArmModel, task: Task, cfg: HostConfig, bus: can.BusABC, proto: Protocol,
               pose: PoseSource | None, folder: RunFolder | None, *, rate_hz: float | None = None,
               duration_s: float | None = None, listen_only: bool = False, realtime: bool = False,
               on_cycle: Callable[[HostApp], None] | None = None, install_signals: bool = True,
               cpu_clock: Callable[[], int] | None = None) -> HostApp:
    """The host on ``bus``: at ``rate_hz`` (default: the DBC's UmarmControlRateHz), for ``duration_s``
    (default: the task's length), with ``realtime`` the [realtime] process measures and the worst-cycle
    attribution (``umarm host`` only: they change the process). ``cpu_clock`` (ns, e.g.
    ``time.perf_counter_ns``) times the controller step for summary.json and never decides anything;
    the caller hands it in because nothing under host/ reads a clock but the loop's
    (tests/host/test_one_clock.py)."""
    rate = proto.control_rate_hz if rate_hz is None else rate_hz
    check_rate_hz(rate, "control rate {} Hz")
    check_duration_s(duration_s, "duration {} s")
    return HostApp(arm, task, cfg, bus, proto, pose, rate, folder, listen_only=listen_only,
                   duration_s=duration_s, on_cycle=on_cycle, install_signals=install_signals,
                   cpu_clock=cpu_clock, realtime=realtime)
