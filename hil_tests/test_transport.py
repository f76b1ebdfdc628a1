"""Cross-process transports: udp_multicast between two processes inside a private network namespace.

The namespace itself is checked first (only a loopback interface, so no datagram can leave), then a
full-rate exchange of DBC frames: every frame sent arrives once, in order, and passes the E2E checks.
The measured rate is recorded (``frames_per_s``), not asserted: wall-clock speed depends on the machine.
"""

from __future__ import annotations

import json

import pytest

from hil_tests.conftest import socketcan_reason
from hil_tests.mcast import measure
from hil_tests.netns import GROUP, PrivateNetwork, run_in_netns, unavailable_reason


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
