"""``umarm bench``: the emulated arm on a CAN bus, as the 24 real valve nodes would show themselves.

    umarm bench --bus virtual:bench --arm baseline --seconds 10
    umarm bench --bus udp_multicast:239.74.163.2 --arm baseline --scenario bench/scenarios/node_loss.toml \
        --pose udp://127.0.0.1:47120 --out runs/bench-node-loss

One process: MuJoCo plant + 24 node emulators + motion-capture emulation + bus timing model + the
scenario's faults, on ONE bus handle, paced to the wall clock. At the end (``--seconds``, the scenario's
``duration_s``, Ctrl-C or SIGTERM) it prints a summary and, with ``--out``, writes ``bench_report.json``
and the bench-side CAN trace ``bench_trace.asc`` into that folder. Every input is checked before the bus
opens.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
from collections.abc import Callable

from tools.argtypes import non_negative_float, positive_float


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", required=True,
                   help="INTERFACE[:CHANNEL]: virtual:bench, udp_multicast:239.74.163.2, socketcan:vcan0, "
                        "unix:/tmp/umarm-bus (processes of this machine, AF_UNIX only)")
    p.add_argument("--arm", required=True,
                   help="arm morphology: a built-in name (baseline, s_curve) or a TOML path")
    p.add_argument("--scenario", help="scenario TOML with the faults to inject (bench/scenarios/*.toml)")
    p.add_argument("--pose", help="send motion-capture datagrams to udp://127.0.0.1:PORT (default: none)")
    p.add_argument("--seconds", type=positive_float,
                   help="run this long (default: the scenario's duration_s, else until Ctrl-C)")
    p.add_argument("--out", help="folder for bench_report.json and bench_trace.asc")
    p.add_argument("--wait-for-host", type=non_negative_float, default=0.0, metavar="SECONDS",
                   help="start the simulation only when the host's first frame arrives (give up after "
                        "SECONDS; default 0 = start at once)")
    p.add_argument("--json", action="store_true", help="print the full report as JSON")


def _sigterm_as_ctrl_c() -> Callable[[], None]:
    """Make SIGTERM end the run as Ctrl-C does (the report written, exit 0), as ``umarm host`` treats
    SIGINT and SIGTERM alike: a harness or a service manager stops the bench with SIGTERM. Returns the
    function that puts the previous handler back. A no-op outside the main thread (no signals there)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def on_sigterm(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    return lambda: signal.signal(signal.SIGTERM, previous)


def run(args: argparse.Namespace) -> int:
    from bench.runner import BenchRunner, EmulatedArm
    from bench.scenario import load_scenario
    from host.can_io import open_bus
    from host.model import load_arm
    from host.pose_source import parse_pose_url
    from host.runlog.can_trace import CanTrace
    from host.runlog.run_folder import RunFolder
    from host.runlog.summary import write_summary
    from plant.mocap_udp import MocapSender
    from umarm_errors import UmarmError

    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        raise UmarmError(f"--seconds {args.seconds:g}: expected a positive number of seconds")
    if not (math.isfinite(args.wait_for_host) and args.wait_for_host >= 0):
        raise UmarmError(f"--wait-for-host {args.wait_for_host:g}: expected a number of seconds >= 0")
    scenario = load_scenario(args.scenario) if args.scenario else None
    stalls = [f.label for f in scenario.faults if f.type == "host_stall"] if scenario else []
    if stalls:
        raise UmarmError(f"{args.scenario}: {', '.join(stalls)}: host_stall stalls the simulated host of a "
                         "virtual-time run (umarm hil); a real host process stalls on its own")
    arm_model = load_arm(args.arm)
    pose = parse_pose_url(args.pose) if args.pose else None
    seconds = args.seconds or (scenario.duration_s if scenario else None) or math.inf
    out = RunFolder.create(args.out, command="bench").root if args.out else None

    arm = EmulatedArm(arm_model, scenario, with_mocap=pose is not None)
    bus = open_bus(args.bus, arm.bus.protocol.bitrate)
    sender = MocapSender(pose[1], pose[0]) if pose else None
    trace = CanTrace(out / "bench_trace.asc") if out else None
    runner = BenchRunner(arm, bus, sender, trace)
    runner.freeze_heap()  # before the line harnesses wait for: no host frames queue meanwhile
    interrupted = False
    restore_sigterm = _sigterm_as_ctrl_c()  # before the line below: a harness may SIGTERM right after it
    try:
        # One line when the bus is open: harnesses wait for it before starting the host.
        print(f"umarm bench: running on {args.bus}, scenario {arm.scenario.name!r}"
              + ("" if math.isinf(seconds) else f", {seconds:g} s")
              + (f", mocap to {args.pose}" if pose else ""), flush=True)
        if args.wait_for_host > 0 and not runner.wait_for_host(args.wait_for_host):
            raise UmarmError(f"--wait-for-host {args.wait_for_host:g}: no frame from a host on {args.bus}")
        runner.run_chunks(seconds, 1.0)  # chunks of 1 s so Ctrl-C ends a run cleanly with its report
    except KeyboardInterrupt:
        interrupted = True
    finally:
        restore_sigterm()
        bus.shutdown()
        if sender is not None:
            sender.close()
        if trace is not None:
            trace.close()
    report = runner.report()
    report["interrupted"] = interrupted
    # Real-time health: how far behind the wall clock the bench fell (a lagging bench delays replies).
    pacing = runner.pacing or {"sim_time_s": 0.0, "busy_s": 0.0, "max_lag_ms": 0.0, "late_steps": 0}
    report["pacing"] = pacing
    if out is not None:
        write_summary(out / "bench_report.json", report)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        wire = report["wire"]
        print(f"umarm bench: {report['sim_time_s']:.2f} s on {args.bus}, scenario {report['scenario']!r}; "
              f"bus load {wire['load'] * 100:.1f} % ({wire['stuffing']} stuffing), {wire['frames']} frames; "
              f"from host {runner.frames_from_bus}, to host {runner.frames_to_bus}, "
              f"mocap {runner.mocap_sent}; max lag {pacing['max_lag_ms']:.1f} ms"
              + (f"; report in {out}" if out else ""))
    return 0
