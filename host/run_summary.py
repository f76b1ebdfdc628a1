"""summary.json of a host run: built from the host's parts once the run is over (or at any time).

Why apart from ``host.app``: the loop decides, this reports; the keys are read by the result lines
(``tools.result_lines``), ``umarm hil``'s checks and the tests, so they are written in one place.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from host.supervision import node_fault_report

if TYPE_CHECKING:
    from host.app import HostApp


def _node_faults(app: HostApp) -> dict[str, Any]:
    """The supervisor's node-health report plus the residual monitor's findings, so the result line
    and ``degraded`` name a sensor the model caught as they name a lost node."""
    report = node_fault_report(app.sup)
    if app.residuals is not None:
        found = [f"residual {f.cause}" for f in app.residuals.faults]
        report["degraded"] = [*report["degraded"], *found]
    return report


def host_summary(app: HostApp) -> dict[str, Any]:
    """What the run did, for summary.json: stop, timing, metrics, CAN and node health, events, the stop
    sequence and the real-time measures (the keys tests/ and the result lines read)."""
    stop = app.stop
    return {
        "task": app.task.name,
        "task_file": app.task.source,
        "arm": app.arm.morph.name,
        "rate_hz": app.rate_hz,
        "controller": {"mode": app.controller.cfg.mode, "feedforward": app.controller.cfg.feedforward,
                       "gravity": app.controller.cfg.gravity} if app.controller else None,
        "listen_only": app.listen_only,
        "exit_code": stop.exit_code if stop else None,
        "stop_cause": stop.cause if stop else None,
        "estop_reason": stop.reason.name if stop and stop.reason is not None else None,
        "stop_at_s": app.stop_at_s,
        "stop_cycle": app.tick_cycle if stop else None,
        "startup_s": app.startup_s,
        "timing": {
            **app.sched.stats.summary(),
            "loop_rate_hz": app.loop_rate_hz(),
            "controller_step_us_p50": app.step_ns.percentile(50) / 1e3 if app.step_ns.count else None,
            "controller_step_us_p99": app.step_ns.percentile(99) / 1e3 if app.step_ns.count else None,
            "note": "compute_us = read-to-send of the cycle (CAN + pose poll, supervision, step, send)",
        },
        "metrics": app.metrics.summary(),
        "compliance_updates": app.controller.compliance_updates if app.controller else None,
        "can": {
            "frames_rx": app.io.frames_rx,
            "frames_tx": app.io.frames_tx,
            "rejected": app.io.rejected_by_reason(),
            "foreign_host_frames": app.io.foreign_host_frames,
            "own_echoes": app.io.own_echoes,
            "send_refused": app.io.send_errors,  # frames the bus refused (send raised)
            "stop_frames_refused": list(app.stop_frames_refused),  # e-stop / ENTER_SAFE not sent
        },
        "stop_unconfirmed": list(app.stop_unconfirmed),  # nodes not SAFE/FAULT after the stop frames
        "pose": app.pose.stats() if app.pose is not None else None,
        "nodes": app.sup.table(),
        "node_faults": _node_faults(app),
        "residuals": app.residuals.summary() if app.residuals is not None else {"enabled": False},
        "events": app.flags.events[-200:],
        "supervision": {"policy": app.cfg.supervision.policy, "nodes": list(app.cfg.supervision.nodes),
                        "lost_after_cycles": app.cfg.supervision.lost_after_cycles},
        "stop_sequence": app.stop_sequence,
        "realtime": _realtime_summary(app),
    }


def _realtime_summary(app: HostApp) -> dict[str, Any] | None:
    """What of [realtime] was requested and applied, the slack collector's work, and the attribution
    of the slow cycles (host.realtime); None off real time."""
    if app.rt_measures is None or app.probe is None:
        return None
    return {**app.rt_measures.record(),
            "slack_gc": app.slack_gc.summary() if app.slack_gc is not None else None,
            **app.probe.summary()}
