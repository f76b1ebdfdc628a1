"""``umarm pose-bridge``: link poses from a motion-capture system -> the host's pose datagrams.

    umarm pose-bridge --mocap vicon:192.168.1.10 --arm baseline --pose udp://127.0.0.1:47120 \\
        --calibration /etc/umarm/mocap-calibration.toml
    umarm pose-bridge --mocap vicon:192.168.1.10 --arm baseline --calibrate /etc/umarm/mocap-calibration.toml
    umarm pose-bridge --mocap mock:hanging --arm baseline --pose udp://127.0.0.1:47120

The 7 link rigid bodies (``--bodies``, link 0 first) become 12 joint angles and the tip pose
(``host.joint_reconstruction``); a sample whose twist about a link axis exceeds ``--max-twist-deg`` is not
sent (logged with the joint and its two bodies). ``--calibrate FILE`` records the bodies at the hanging
pose (q = 0) and writes each one's marker-frame offset; ``--calibration FILE`` applies it. Needs the
``mocap`` extra (``pip install 'umarm[mocap]'``). SIGINT/SIGTERM end the run with the summary (exit 0).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading

from tools.argtypes import positive_float


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mocap", required=True,
                   help="KIND:HOST, KIND one of vicon, optitrack, qualisys, vrpn, nokov, ... or mock "
                        "(mock:hanging: libmotioncapture's mock backend holding the hanging arm's bodies)")
    p.add_argument("--bodies", help="the 7 rigid-body names, link 0 (base) first, comma-separated "
                                    "(default link0,...,link6)")
    p.add_argument("--arm", required=True,
                   help="arm morphology: a built-in name (baseline, s_curve) or a TOML path")
    p.add_argument("--pose", help="send the datagrams to udp://ADDRESS:PORT (the host's --pose)")
    p.add_argument("--calibrate", metavar="FILE",
                   help="record the marker offsets at the hanging pose into FILE")
    p.add_argument("--calibration", metavar="FILE", help="apply the marker offsets of FILE")
    p.add_argument("--samples", type=int, default=100, help="frames averaged by --calibrate (default 100)")
    p.add_argument("--max-twist-deg", type=positive_float, default=3.0,
                   help="refuse q when a joint's twist about its link axis exceeds this (default 3 deg)")
    p.add_argument("--mocap-option", action="append", metavar="KEY=VALUE",
                   help="extra libmotioncapture option (e.g. interface_ip=..., rigid_bodies=... for mock)")
    p.add_argument("--duration", type=positive_float, help="stop after this many seconds (default: never)")
    p.add_argument("--json", action="store_true", help="print the end-of-run summary as JSON")


def run(args: argparse.Namespace) -> int:
    from host.joint_reconstruction import JointReconstructor
    from host.model import load_arm
    from host.pose_bridge import (
        Bridge,
        MocapClient,
        PoseSender,
        load_calibration,
        mock_config,
        parse_bodies,
        parse_mocap,
        parse_options,
        record_calibration,
        write_calibration,
    )
    from umarm_errors import UmarmError

    kind, host = parse_mocap(args.mocap)
    bodies = parse_bodies(args.bodies)
    options = parse_options(args.mocap_option)
    arm = load_arm(args.arm)
    if args.calibrate and args.calibration:
        raise UmarmError("--calibrate and --calibration: record a calibration or apply one, not both")
    if not args.calibrate and not args.pose:
        raise UmarmError("--pose udp://ADDRESS:PORT is required (unless --calibrate)")
    if args.samples < 1:
        raise UmarmError(f"--samples {args.samples}: expected at least 1 frame")
    offsets = load_calibration(args.calibration, arm, bodies) if args.calibration else None
    sender = PoseSender(args.pose) if args.pose and not args.calibrate else None
    config = {"hostname": host, **options}
    if kind == "mock" and "rigid_bodies" not in options:
        config["rigid_bodies"] = mock_config(host, bodies, arm, None)
    client = MocapClient(kind, config, bodies)
    try:
        if args.calibrate:
            found, spread = record_calibration(client, arm, args.samples)
            write_calibration(args.calibrate, arm, bodies, found, args.samples, spread)
            print(f"umarm pose-bridge: calibration of {len(bodies)} bodies from {args.samples} frames "
                  f"written to {args.calibrate} (bodies moved up to {spread['position_m'] * 1e3:.2f} mm, "
                  f"{math.degrees(spread['rotation_rad']):.3f} deg meanwhile)")
            return 0
        bridge = Bridge(client, JointReconstructor(arm, offsets), sender, math.radians(args.max_twist_deg))
        restore = _stop_on_signals(bridge)
        print(f"umarm pose-bridge: {args.mocap} bodies {','.join(bodies)} -> {args.pose} "
              f"(twist bound {args.max_twist_deg:g} deg)", file=sys.stderr, flush=True)
        try:
            stats = bridge.run(duration_s=args.duration or math.inf).as_dict()
        finally:
            restore()
        if args.json:
            print(json.dumps(stats))
        else:
            refused = ", ".join(f"{k} {v}" for k, v in stats["refused"].items()) or "none"
            print(f"umarm pose-bridge: {stats['frames']} frames at {stats['rate_hz']:g} Hz, {stats['sent']} "
                  f"sent, refused: {refused}; max twist per joint (deg) {stats['max_twist_deg']}")
        return 0
    finally:
        client.close()
        if sender is not None:
            sender.close()


def _stop_on_signals(bridge: object) -> object:
    """SIGINT and SIGTERM end the loop after the current frame (the summary still prints)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def stop(signum: int, frame: object) -> None:
        bridge.stop_requested = True  # type: ignore[attr-defined]

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    return lambda: [signal.signal(s, h) for s, h in old.items()]
