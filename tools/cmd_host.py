"""``umarm host``: the deployable real-time controller.

    umarm host --bus socketcan:can0 --pose udp://127.0.0.1:47120 --arm baseline --task figure8
    umarm host --bus virtual:bench --listen-only --duration 5

Everything user-fixable (task, config, arm, bus, pose address, DBC) is checked before the bus sees a
frame and reported as one line, exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import time

from host.rates import MAX_RATE_HZ, check_duration_s, check_rate_hz
from tools.argtypes import positive_float


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--bus",
        required=True,
        help="INTERFACE[:CHANNEL], e.g. socketcan:can0, virtual:bench, udp_multicast:239.74.0.1",
    )
    p.add_argument("--pose", help="mocap stream, udp://127.0.0.1:PORT (required unless --listen-only)")
    p.add_argument("--arm", help="arm morphology: a built-in name (baseline, s_curve) or a TOML path")
    p.add_argument("--task", help="task TOML path or shipped task name (figure8, whiteboard, key_insertion)")
    p.add_argument("--config", help="host configuration TOML (gains, limits, supervision, logging)")
    p.add_argument(
        "--rate-hz",
        type=positive_float,
        # the default is read from the DBC after it is loaded (not here: --help must not parse it)
        help=f"control rate, up to {MAX_RATE_HZ:g} Hz (default: the DBC's UmarmControlRateHz)",
    )
    p.add_argument("--out", help="run folder (default runs/host-YYYYmmdd-HHMMSS)")
    p.add_argument("--dbc", help="DBC file (default: the packaged dbc/umarm.dbc)")
    p.add_argument(
        "--duration",
        type=positive_float,
        help="stop after this many seconds (default: the task's length; listen-only: until SIGINT)",
    )
    p.add_argument("--listen-only", action="store_true", help="decode and check the bus, send nothing")


def run(args: argparse.Namespace) -> int:
    from dbc.protocol import load_protocol
    from host.app import HostApp
    from host.build import build_host
    from host.can_io import discard_queued, open_bus
    from host.config import load_host_config
    from host.model.arm import load_arm
    from host.pose_source import PoseSource
    from host.runlog.run_folder import RunFolder
    from host.tasks.spec import load_task, parse_task
    from tools.progress import ProgressBar
    from tools.result_lines import figure_lines, verdict
    from umarm_errors import UmarmError

    if args.rate_hz is not None:
        check_rate_hz(args.rate_hz)
    check_duration_s(args.duration)
    if not args.listen_only:
        missing = [f"--{n}" for n in ("pose", "arm", "task") if getattr(args, n) is None]
        if missing:
            raise UmarmError(f"missing {', '.join(missing)} (only --listen-only runs without them)")
    cfg = load_host_config(args.config)
    proto = load_protocol(args.dbc)
    arm = load_arm(args.arm or "baseline")
    task = (
        load_task(args.task)
        if args.task
        else parse_task({"trajectory": {"kind": "hold", "duration_s": 1e9}}, "(listen-only)")
    )
    folder = RunFolder.create(args.out)
    pose = PoseSource(args.pose) if args.pose else None
    bus = None
    total = task.duration_s if args.duration is None else args.duration
    bar = None if args.listen_only else ProgressBar(f"umarm host: {task.name}")

    def progress(app: HostApp) -> None:
        assert bar is not None
        bar(app.run_cycles / app.rate_hz, total)

    try:
        bus = open_bus(args.bus, proto.bitrate)
        app = build_host(arm, task, cfg, bus, proto, pose, folder, rate_hz=args.rate_hz,
                         duration_s=args.duration, listen_only=args.listen_only,
                         on_cycle=None if bar is None else progress, cpu_clock=time.perf_counter_ns,
                         realtime=True)  # the [realtime] measures and the worst-cycle table (host.realtime)
        print(f"umarm host: {'listening on' if args.listen_only else 'task ' + repr(task.name) + ' on'} "
              f"{args.bus} at {app.rate_hz:g} Hz; run folder {folder.root}", file=sys.stderr, flush=True)
        stale = discard_queued(bus)  # queued while the controller was built: older than the first cycle
        if stale:
            print(f"umarm host: discarded {stale} frames queued during start-up (older than the first cycle)",
                  file=sys.stderr, flush=True)
        try:
            code = app.run()
        finally:
            if bar is not None:
                bar.close()
        summary = app.summary()
        stop = app.stop
        print(f"umarm host: {stop.cause if stop else 'stopped'}; run folder {folder.root}")
        if not args.listen_only:
            for line in figure_lines(summary):
                print(line)
            print(f"result              {verdict(summary)}")
        return code
    finally:
        if pose is not None:
            pose.close()
        if bus is not None:
            bus.shutdown()
