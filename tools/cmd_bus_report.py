"""``umarm bus-report``: worst-case bus load and response times of the DBC's messages.

Reads periods from the DBC: ``GenMsgCycleTime`` for periodic messages (those marked
``UmarmControlCycle`` = 1 run once per control cycle, so their period follows ``--rate-hz``), and
``GenMsgDelayTime`` (the minimum inter-arrival time) for event messages (``GenMsgSendType`` = Event).
The maths is in tools/bus_budget.py.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import cantools

from dbc.protocol import load_dbc
from dbc.table import BITRATE, CONTROL_RATE_HZ
from tools.argtypes import non_negative_float, positive_float
from tools.bus_budget import BudgetResult, Frame, analyse, highest_feasible_rate
from umarm_errors import ConfigError, UmarmError


def _attr(msg: cantools.database.can.Message, name: str) -> object | None:
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    return attrs[name].value if name in attrs else None


def _is_event(msg: cantools.database.can.Message) -> bool:
    send_type = _attr(msg, "GenMsgSendType")
    if send_type is not None:
        return str(send_type) == "Event" or send_type == 1
    return not msg.cycle_time


def frames_from_db(db: cantools.database.can.Database, path: str, rate_hz: float,
                   jitter_s: float = 0.0) -> list[Frame]:
    """The analysis' view of every message at control rate ``rate_hz`` (ConfigError when a period is
    missing, naming the message and the attribute expected)."""
    frames = []
    for msg in db.messages:
        if msg.is_fd or msg.length > 8:
            raise ConfigError(f"{path}: message {msg.name} is CAN FD or longer than 8 bytes; "
                              "the budget covers classic CAN only")
        if _is_event(msg):
            gap = _attr(msg, "GenMsgDelayTime")
            if not gap or float(gap) <= 0:
                raise ConfigError(f"{path}: event message {msg.name} has no GenMsgDelayTime (minimum "
                                  f"inter-arrival time, ms) > 0; got {gap!r}")
            period, sporadic = float(gap) / 1000.0, True
        elif _attr(msg, "UmarmControlCycle") == 1:
            period, sporadic = 1.0 / rate_hz, False
        else:
            if not msg.cycle_time or msg.cycle_time <= 0:
                raise ConfigError(f"{path}: periodic message {msg.name} has GenMsgCycleTime "
                                  f"{msg.cycle_time!r}; expected a period in ms > 0")
            period, sporadic = float(msg.cycle_time) / 1000.0, False
        frames.append(Frame(msg.name, msg.frame_id, msg.length, period,
                            jitter_s=0.0 if sporadic else jitter_s, sporadic=sporadic,
                            extended=msg.is_extended_frame))
    return frames


def report_dict(result: BudgetResult, rate_hz: float) -> dict:
    return {
        "bitrate": int(result.bitrate) if float(result.bitrate).is_integer() else result.bitrate,
        "rate_hz": rate_hz,
        "total_load": result.total_load,
        "deadlines_met": result.deadlines_met,
        "messages": [
            {
                "name": r.frame.name,
                "frame_id": r.frame.frame_id,
                "dlc": r.frame.dlc,
                "period_ms": r.frame.period_s * 1e3,
                "frame_bits": r.frame_bits,
                "load": r.load,
                "wcrt_ms": None if r.wcrt_s == float("inf") else r.wcrt_s * 1e3,
            }
            for r in result.results
        ],
    }


def _table(result: BudgetResult, rate_hz: float, best_hz: float) -> str:
    lines = [f"{'message':<20} {'id':>5} {'dlc':>3} {'period ms':>10} {'bits':>5} {'load %':>7} "
             f"{'wcrt ms':>8}  ok"]
    for r in sorted(result.results, key=lambda r: r.frame.frame_id):
        f = r.frame
        wcrt = "inf" if r.wcrt_s == float("inf") else f"{r.wcrt_s * 1e3:.3f}"
        period = f"{f.period_s * 1e3:.3f}" + ("*" if f.sporadic else " ")
        lines.append(f"{f.name:<20} 0x{f.frame_id:03X} {f.dlc:>3} {period:>10} {r.frame_bits:>5} "
                     f"{100 * r.load:>7.3f} {wcrt:>8}  {'yes' if r.deadline_met else 'MISSED'}")
    missed = sum(not r.deadline_met for r in result.results)
    lines += [
        "(* event message: period = minimum inter-arrival time, GenMsgDelayTime)",
        f"bitrate {result.bitrate:.0f} bit/s, control rate {rate_hz:g} Hz",
        f"total worst-case load {100 * result.total_load:.2f} %",
        f"deadlines met: {'yes' if result.deadlines_met else f'NO ({missed} missed)'}",
        f"highest control rate with all deadlines met: {best_hz:.1f} Hz",
    ]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dbc", default=None, help="DBC file (default: the packaged dbc/umarm.dbc)")
    parser.add_argument("--bitrate", type=positive_float, default=None,
                        help="bus bitrate in bit/s (default: the DBC's Baudrate, else 1000000)")
    parser.add_argument("--rate-hz", type=positive_float, default=None,
                        help="control rate in Hz (default: the DBC's UmarmControlRateHz, else 150)")
    parser.add_argument("--jitter-ms", type=non_negative_float, default=0.0,
                        help="queuing jitter of every periodic message in ms (default 0)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    db = load_dbc(args.dbc)
    path = str(args.dbc or "dbc/umarm.dbc")
    attrs = db.dbc.attributes if db.dbc is not None else {}
    bitrate = args.bitrate if args.bitrate is not None else (
        float(attrs["Baudrate"].value) if "Baudrate" in attrs else float(BITRATE))
    rate = args.rate_hz if args.rate_hz is not None else (
        float(attrs["UmarmControlRateHz"].value) if "UmarmControlRateHz" in attrs else CONTROL_RATE_HZ)
    if not bitrate > 0:
        raise UmarmError(f"--bitrate must be > 0 bit/s, got {bitrate}")
    if not rate > 0:
        raise UmarmError(f"--rate-hz must be > 0 Hz, got {rate}")
    if not args.jitter_ms >= 0:
        raise UmarmError(f"--jitter-ms must be >= 0, got {args.jitter_ms}")
    jitter = args.jitter_ms / 1e3
    result = analyse(frames_from_db(db, path, rate, jitter), bitrate)
    if args.json:
        text = json.dumps(report_dict(result, rate), indent=2)
    else:
        best = highest_feasible_rate(lambda r: frames_from_db(db, path, r, jitter), bitrate)
        text = _table(result, rate, best)
    try:
        print(text, flush=True)
    except BrokenPipeError:  # `umarm bus-report | head`: the reader left, which is not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0 if result.deadlines_met else 1
