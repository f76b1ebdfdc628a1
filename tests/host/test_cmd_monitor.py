"""``umarm monitor`` as a command: its help shows buses that reach across processes, and a run prints the
table with host line and legend while sending nothing.

The run test checks what is on screen, not when: the sender keeps a SAFE node's heartbeats going for the
whole run, and the row reads SAFE whether or not the machine held the sender up (``[SAFE]`` when STALE).
"""

from __future__ import annotations

import threading

import can

from dbc.names import NodeState, heartbeat_name
from dbc.protocol import load_protocol
from tools.cli import main

PROTO = load_protocol()


def test_help_examples_use_buses_that_cross_processes(capsys) -> None:
    try:
        code = main(["monitor", "--help"])
    except SystemExit as exc:  # argparse's own exit, where the CLI does not turn it into a return code
        code = exc.code
    assert code == 0
    out = capsys.readouterr().out
    assert "umarm monitor --bus unix:/tmp/umarm-bus" in out and "umarm bench --bus unix:/tmp/umarm-bus" in out
    assert "umarm monitor --bus socketcan:can0" in out
    assert "virtual:bench" not in out  # only reaches buses of the same process


def test_monitor_run_shows_the_node_and_no_host_and_sends_nothing(capsys) -> None:
    channel = "test-cmd-monitor"
    sender = can.Bus(interface="virtual", channel=channel)
    spy = can.Bus(interface="virtual", channel=channel)  # hears the sender's frames and the monitor's
    stop = threading.Event()
    hb = PROTO.sender(heartbeat_name(7))

    def node_07() -> None:
        while not stop.wait(0.02):
            sender.send(hb.encode({"state": int(NodeState.SAFE), "fault_flags": 0}))

    thread = threading.Thread(target=node_07, daemon=True)
    thread.start()
    try:
        code = main(["monitor", "--bus", f"virtual:{channel}", "--duration", "0.4", "--refresh-s", "0.2"])
    finally:
        stop.set()
        thread.join()
    heard = []
    while (msg := spy.recv(timeout=0.0)) is not None:
        heard.append(msg.arbitration_id)
    sender.shutdown()
    spy.shutdown()
    assert code == 0
    out = capsys.readouterr().out
    last = out.split("umarm monitor  bus")[-1]  # the table printed at the end of --duration
    row = next(ln for ln in last.splitlines() if ln.startswith("VALVE_07 "))
    assert row.split()[1].strip("[]") == NodeState.SAFE.name
    assert "no host (no SYNC seen)" in last and "live: OK" in last
    assert heard and set(heard) == {PROTO.message(heartbeat_name(7)).frame_id}  # nothing from the monitor
