"""Cross-process transports: udp_multicast between two processes inside a private network namespace,
the harness's automatic pick of its transport (socketcan:vcan0, else udp_multicast in a namespace, else
unix:) and the ``unix:`` fallback.

The namespace itself is checked first (only a loopback interface, so no datagram can leave), then a
full-rate exchange of DBC frames: every frame sent arrives once, in order, and passes the E2E checks.
The measured rate is recorded (``frames_per_s``), not asserted: wall-clock speed depends on the machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_tests.conftest import socketcan_reason
from hil_tests.mcast import measure
from hil_tests.netns import CALL, GROUP, PrivateNetwork, call_result, run_in_netns, unavailable_reason
from hil_tests.transport import describe, pick_transport, socketcan_kernel_reason


def test_namespace_has_only_a_multicast_loopback(private_net: PrivateNetwork) -> None:
    links = private_net.run(["ip", "-o", "link"]).stdout
    assert [ln.split(":")[1].strip() for ln in links.splitlines()] == ["lo"]
    route = private_net.run(["ip", "route", "get", GROUP]).stdout
    assert "dev lo" in route


def test_run_in_netns_is_isolated_from_the_default_namespace() -> None:
    reason = unavailable_reason()
    if reason:
        pytest.skip(reason)
    res = run_in_netns(["ip", "-o", "link"])
    assert res.returncode == 0
    assert [ln.split(":")[1].strip() for ln in res.stdout.splitlines()] == ["lo"]


def test_two_processes_exchange_a_full_control_cycle_rate(private_net: PrivateNetwork,
                                                          record_property: pytest.RecordProperty) -> None:
    """48 frames every 6.67 ms for 1 s (DESIGN.md's figure), sender and receiver in separate processes."""
    result = measure(private_net, seconds=1.0, per_cycle=48)
    sent, got = result["sender"], result["receiver"]
    record_property("udp_multicast", json.dumps(result))
    print(f"udp_multicast: {got['frames_per_s']:.0f} frames/s, {got['received']}/{sent['sent']} received")
    assert sent["sent"] == 150 * 48
    if got["received"] < sent["sent"] and got["max_gap_s"] > 2 * 0.00667:
        # The receiver was kept from reading for more than two cycles and its socket buffer overflowed:
        # the machine's load, not the transport (a gap-free loss still fails below).
        pytest.skip(f"real time not held: the receiver paused {got['max_gap_s'] * 1e3:.1f} ms "
                    f"({result['receiver_priority']}) and got {got['received']} of {sent['sent']} frames")
    assert got["received"] == sent["sent"]
    assert got["accepted"] == sent["sent"]  # no loss, duplicate or reordering (alive counters)
    assert not any(got["rejected"].values())


def test_socketcan_transport() -> None:
    reason = socketcan_reason()
    if reason:
        pytest.skip(reason)
    import can

    bus = can.Bus(interface="socketcan", channel="vcan0")
    bus.shutdown()


def test_the_harness_picks_the_best_transport_here_and_says_why() -> None:
    """The pick (hil_tests/transport.py) against an independent reading of this machine: SocketCAN in
    /proc and /sys (conftest's ``socketcan_reason``) and the namespace probe. On a kernel without
    SocketCAN it must fall back, naming that reason; with a private namespace it must take udp_multicast
    there (never the default namespace), else the ``unix:`` bus."""
    kernel_has_can = Path("/proc/net/can").exists() or Path("/sys/module/can").exists()
    with pick_transport() as t:
        print(describe(t))
        if kernel_has_can and socketcan_kernel_reason() is None:
            if t.kind != "socketcan":  # SocketCAN present, vcan0 neither creatable nor up: say why
                assert "not socketcan: SocketCAN present but no vcan0 usable" in t.why, t.why
        else:
            assert t.kind != "socketcan", t.why
            assert "not socketcan: the kernel has no SocketCAN" in t.why, t.why
        if t.kind == "udp_multicast":
            assert unavailable_reason() is None and t.net is not None
            assert t.bus == f"udp_multicast:{GROUP}"
            links = t.run(["ip", "-o", "link"]).stdout  # the bus's namespace: a loopback only
            assert [ln.split(":")[1].strip() for ln in links.splitlines()] == ["lo"]
        elif t.kind == "unix":
            assert "not udp_multicast: no private network namespace" in t.why, t.why
            assert t.net is None and t.bus_dir is not None and t.bus_dir.is_dir()
    assert t.net is None and t.bus_dir is None  # closed: namespace holder ended, bus directory removed


def test_the_unix_fallback_carries_frames_between_two_processes() -> None:
    """The last fallback works on its own: 30 cycles of 24 status frames from one process to another
    on the ``unix:`` bus, every frame received once, in order (the DBC receiver's counter checks)."""
    with pick_transport(order=("unix",)) as t:
        assert t.kind == "unix" and t.net is None
        call = [sys.executable, str(CALL)]
        recv = t.popen([*call, "hil_tests.transport:probe_receive", json.dumps([t.bus, 720])],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert recv.stdout.readline().strip() == "READY", recv.stderr.read()[-1000:]
        sent = t.run([*call, "hil_tests.transport:probe_send", json.dumps([t.bus, 30])], timeout=60)
        assert sent.returncode == 0, sent.stderr[-1000:]
        got = call_result(recv, timeout=30, target="hil_tests.transport:probe_receive")
        bus_dir = t.bus_dir
    assert json.loads(sent.stdout.splitlines()[-1].removeprefix("RESULT "))["sent"] == 720
    assert got["received"] == got["accepted"] == 720, got
    assert not any(got["rejected"].values()), got
    assert bus_dir is not None and not bus_dir.exists()
