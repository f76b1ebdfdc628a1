"""Commissioning's listen phase judged: ``listen_suspects`` (which IDs are silent or doubled) and
``judge_identity`` (the answer to HOST_IDENTIFY).

Pure numbers in, node numbers out: the heartbeat counts and E2E error counts a ``Recorder`` holds after
the silent listen of ``umarm commission`` (the bench runs of tests/bench/test_commission.py show the same
on the emulated arm).
"""

from __future__ import annotations

import numpy as np

from dbc.names import PROTOCOL_VERSION
from host.commission_checks import NodeResult, judge_identity, listen_suspects


def _counts(**per_node: int) -> np.ndarray:
    hb = np.full(24, 3)
    for key, n in per_node.items():
        hb[int(key[1:]) - 1] = n
    return hb


def test_a_silent_id_and_a_doubled_one_are_both_named() -> None:
    hb, e2e = _counts(n07=0, n08=4), np.zeros(24, dtype=int)
    e2e[7] = 2  # the second node's repeated alive counters
    assert listen_suspects(hb, e2e) == ([7], [8])


def test_a_doubled_heartbeat_count_alone_names_the_id() -> None:
    """Counters that happen to interleave give no E2E error: twice the heartbeats still say two nodes."""
    assert listen_suspects(_counts(n07=0, n08=6), np.zeros(24, dtype=int)) == ([7], [8])


def test_counter_errors_without_a_silent_id_are_not_a_doubled_id() -> None:
    e2e = np.zeros(24, dtype=int)
    e2e[3] = 5  # a bad cable or a babbler: every ID still answers, at its own rate
    assert listen_suspects(_counts(), e2e) == ([], [])


def test_the_nominal_bus_has_no_suspects() -> None:
    assert listen_suspects(_counts(), np.zeros(24, dtype=int)) == ([], [])


def test_an_identity_with_the_hosts_protocol_passes_and_an_odd_firmware_is_noted() -> None:
    r = NodeResult(3)
    judge_identity(r, (PROTOCOL_VERSION, 1, 3), "1.4", PROTOCOL_VERSION)
    assert r.passed and (r.protocol, r.firmware) == (PROTOCOL_VERSION, "1.3")
    assert r.notes == ["firmware 1.3, most nodes run 1.4"]


def test_another_protocol_or_no_answer_fails() -> None:
    old = NodeResult(4)
    judge_identity(old, (1, 0, 9), "1.4", 2)
    assert old.problems == ["speaks protocol umarm-1, the host's DBC is umarm-2: update its firmware (or the "
                            "host)"]
    mute = NodeResult(5)
    judge_identity(mute, None, "1.4", 2)
    assert mute.problems == ["no answer to HOST_IDENTIFY: firmware older than protocol umarm-2?"]
