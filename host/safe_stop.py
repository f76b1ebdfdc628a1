"""The host's stop: safe pressures, the e-stop on a fault, NMT ENTER_SAFE to all, and the balanced stop
that comes first when a node was lost.

Why its own module: every exit path of ``host.app.HostApp`` ends here (task done, a signal, a lost node,
a lost pose, a controller fault, an internal error), and what it must guarantee is one thing -- the arm
is left vented and the nodes in SAFE, or their watchdogs are known to be what vents them -- whatever
state the loop was in. It never raises: the logs must still flush after it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dbc.names import NmtCommand, NodeState
from host.stop_sequence import balanced_targets, pair_mask, stop_duration_s
from host.supervision import node_ranges, state_name

if TYPE_CHECKING:
    from host.app import HostApp

SAFE_ANSWER_S = 0.05  # after ENTER_SAFE: SYNC on the cycle grid this long, so the nodes' answers are traced


async def safe_stop(app: HostApp) -> None:
    """Safe pressures, e-stop on faults, nodes to SAFE. Never raises (the logs must still flush)."""
    stop = app.stop
    assert stop is not None
    app.log_event(f"stopping: {stop.cause}")
    if app.listen_only:
        return
    io = app.io
    safe = np.full(24, app.cfg.controller.safe_kpa)
    if app.controller is not None:
        safe = app.controller.safe_targets() / 1e3
    try:
        if stop.reason is not None and app.phase == "run" and (app.sup.lost & app.sup.required).any():
            if app.sup.bus_fault():
                app.log_event(f"{app.sup.bus_fault_cause()}: e-stop at once, no balanced stop")
            else:
                await _balanced_stop(app)
        io.take_send_errors()
        if stop.reason is not None:
            await io.estop_spaced(stop.reason)
            app.log_event(_sent_or_refused(app, "HOST_ESTOP", f", reason {stop.reason.name}"))
        safe_cycle = app.sched.next_cycle  # sent at once, ahead of that slot of the grid
        io.send_cycle(safe, safe_cycle, app.host_us())
        await io.nmt_spaced(NmtCommand.ENTER_SAFE, 0)
        app.log_event(_sent_or_refused(
            app, "NMT ENTER_SAFE", f" to all nodes; safe targets {app.cfg.controller.safe_kpa:g} kPa"))
        # Let the nodes answer for a few more cycles so the trace shows them entering SAFE.
        t_end = app.now() + SAFE_ANSWER_S
        while app.now() < t_end:
            tick = await app.tick()
            if tick.cycle > safe_cycle:
                io.send_sync(tick.cycle, app.host_us())
            app.sched.done()
        app.drain_supervisor_events()
        _confirm_stop(app)
    except Exception as exc:  # the bus itself failed; nodes fall back on their watchdogs
        app.log_event(
            f"safe stop could not reach the bus: {type(exc).__name__}: {exc}; node watchdogs will vent"
        )


def _confirm_stop(app: HostApp) -> None:
    """The nodes still heard that do not report SAFE (or FAULT) once the stop frames had time to act.

    Why: CAN has no end-to-end acknowledgement of a broadcast -- the host cannot know whether its
    HOST_ESTOP or ENTER_SAFE reached a node, only what the node's status says next. A node still
    OPERATIONAL after ``SAFE_ANSWER_S`` missed both; the host says so (events.log, summary
    ``stop_unconfirmed``), and the node's own watchdog is what vents it, 0.5 s after its last target.
    """
    sup = app.sup
    pending = sup.required & ~sup.lost & np.isin(sup.state, (NodeState.PRE_OPERATIONAL,
                                                             NodeState.OPERATIONAL))
    app.stop_unconfirmed = [int(k) + 1 for k in np.flatnonzero(pending)]
    if app.stop_unconfirmed:
        app.log_event(f"stop not confirmed by nodes {node_ranges(tuple(app.stop_unconfirmed))}: still "
                       f"{state_name(int(sup.state[pending][0]))} {SAFE_ANSWER_S * 1e3:g} ms after "
                       "ENTER_SAFE -- the stop frames may not have reached them; their watchdogs vent "
                       "them 0.5 s after their last valid target")


def _sent_or_refused(app: HostApp, frame: str, detail: str) -> str:
    """The log line of stop frame ``frame`` (``"HOST_ESTOP"``, ``"NMT ENTER_SAFE"``): ``frame + " sent"
    + detail``, or -- the bus refused it -- that it may not have arrived and the nodes' watchdogs are
    what vents them (``frame`` then goes to summary.json ``can.stop_frames_refused``)."""
    if not app.io.take_send_errors():
        return f"{frame} sent{detail}"
    app.stop_frames_refused.append(frame)
    return (f"{frame} NOT sent: the bus refused it ({app.io.last_send_error}); "
            "it may not have reached the nodes, their watchdogs vent them")


async def _balanced_stop(app: HostApp) -> None:
    """Before the e-stop (which vents every node that hears it): hold each pair with a lost node at
    its last commands for ``node_vent_s`` while every other pair ramps down together, then ramp the
    held pairs down too (host.stop_sequence). The first frames go out in the cycle that decided the
    stop, so the stop's reaction time is unchanged; the e-stop follows the ramp.

    Liveness keeps being judged every cycle: should most nodes fall silent meanwhile (the bus, not
    a node, failing), the stop ends at once and the e-stop goes out (``sup.bus_fault``)."""
    assert app.controller is not None
    ctl, sup, io, sc = app.controller, app.sup, app.io, app.cfg.supervision
    lost = sup.lost & sup.required
    pairs = pair_mask(lost)
    p_last = np.where(np.isnan(app.p_cmd_pa), ctl.p_safe, app.p_cmd_pa)
    duration = stop_duration_s(bool(lost.any()), sc.node_vent_s, sc.stop_ramp_s)
    first = app.tick_cycle
    app.stop_sequence = {"first_cycle": first, "lost_nodes": [int(k) + 1 for k in np.flatnonzero(lost)],
                          "held_pairs": [int(r) for r in np.flatnonzero(pairs[0::2])],
                          "node_vent_s": sc.node_vent_s, "ramp_s": sc.stop_ramp_s, "duration_s": duration}
    app.log_event(f"balanced stop: pairs {app.stop_sequence['held_pairs']} held {sc.node_vent_s:g} s, "
                   f"every pair vented over {sc.stop_ramp_s:g} s, e-stop after {duration:g} s")
    t0 = app.now()
    cycle = first
    while True:
        t = app.now() - t0
        p = balanced_targets(p_last, ctl.p_safe, pairs, t, sc.node_vent_s, sc.stop_ramp_s, ctl.p_lo,
                             ctl.p_hi)
        io.send_cycle(p / 1e3, cycle, app.host_us())
        app.sched.done()
        if t >= duration:
            break
        cycle = (await app.tick()).cycle
        sup.end_cycle(app.now(), running=False, latch=True)
        app.drain_supervisor_events()
        if sup.bus_fault():
            app.stop_sequence["aborted_after_s"] = round(t, 4)
            app.log_event(f"{sup.bus_fault_cause()}: balanced stop ended after {t:.3f} s, e-stop now")
            break
