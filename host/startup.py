"""The host's start-up: the nodes STARTed and heard, the pose stream's first sample, the task checked.

Why the host sends targets before it controls anything: the node watchdog wants targets, and holding
what each chamber has (its measured pressure, clipped into the controller's limits) moves nothing. SYNC
goes out every cycle so the nodes answer with their status and the pressures are known; NMT START is
repeated every NMT_RETRY_S (one broadcast, or one frame per missing node when only some are configured)
until every configured node reports OPERATIONAL.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dbc.names import NmtCommand
from host.supervision import node_ranges, state_name
from host.tasks.reach import check_reachable
from umarm_errors import UmarmError

if TYPE_CHECKING:
    from host.app import HostApp

NMT_RETRY_S = 0.2


class StartupError(UmarmError):
    """The configured nodes or the pose stream did not come up in time."""


async def start_up(app: HostApp) -> bool:
    """Phase 1 of the host program (host.app): until every configured node is OPERATIONAL and the pose
    has its first sample. False when a signal asked to stop first; StartupError when they do not come up
    in time; a task the arm cannot reach from where it hangs raises UmarmError."""
    sup, io = app.sup, app.io
    cfg = app.cfg
    deadline = app.now() + cfg.supervision.startup_timeout_s
    pose_deadline = app.now() + cfg.startup_pose_timeout_s
    last_start = -1e9
    all_nodes = len(cfg.supervision.nodes) == 24
    pending_nodes: list[int] = []
    app.sched.start()
    app.log_event(f"start-up: waiting for nodes {node_ranges(cfg.supervision.nodes)} to be OPERATIONAL")
    while True:
        tick = await app.tick()
        now = app.now()
        sup.end_cycle(now, running=False)
        app.drain_supervisor_events()
        if app.flags.signal_name:
            app.sched.done()
            return False
        missing = sup.missing_required()
        if missing and now - last_start >= NMT_RETRY_S:
            last_start = now
            if all_nodes:
                io.nmt(NmtCommand.START, 0)
            else:
                pending_nodes = list(missing)
        if pending_nodes and io.nmt(NmtCommand.START, pending_nodes[0]):
            pending_nodes.pop(0)
        hold = np.where(np.isnan(sup.pressure_pa), app.cfg.controller.safe_kpa * 1e3, sup.pressure_pa)
        if app.controller is not None:  # never a target outside the limits, not even a hold target
            hold = np.clip(hold, app.controller.p_lo, app.controller.p_hi)
        io.send_cycle(hold / 1e3, tick.cycle, app.host_us())
        app.sched.done()
        pose_ok = app.pose is None or app.pose.q is not None
        if not missing and pose_ok and not np.isnan(sup.pressure_pa[sup.required]).any():
            break
        if missing and now > deadline:
            states = ", ".join(f"VALVE_{n:02d}={state_name(sup.state[n - 1])}" for n in missing[:8])
            raise StartupError(
                f"nodes not OPERATIONAL after {cfg.supervision.startup_timeout_s:g} s: {states}"
                f"{' ...' if len(missing) > 8 else ''} (bus {app.io.bus.channel_info})"
            )
        if not pose_ok and now > pose_deadline:
            raise StartupError(
                f"no pose datagram on {app.pose.describe()} within "
                f"{cfg.startup_pose_timeout_s:g} s (bad datagrams: {app.pose.bad_datagrams}"
                f"{'; ' + app.pose.last_error if app.pose.last_error else ''})"
            )
    if app.pose is not None:
        origin = app.arm.tip_position(np.clip(app.pose.q, app.arm.q_min, app.arm.q_max))
        check_reachable(app.task, app.arm, origin)
    app.startup_s = app.now()
    app.log_event(f"start-up complete in {app.startup_s:.2f} s; running task {app.task.name!r}")
    return True
