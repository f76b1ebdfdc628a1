"""HOST_IDENTIFY: the addressed nodes answer with NODE_IDENTITY_nn (protocol and firmware version).

Commissioning asks this before it starts the nodes, so a node answers in every state after BOOT, and only
when the request names it (or all nodes, ``node_id`` 0).
"""

from __future__ import annotations

from dbc.names import IDENTIFY, PROTOCOL_VERSION, NmtCommand


def _identify(h, node_id: int) -> None:
    if not hasattr(h, "identify_tx"):  # one sender per run: its alive counter goes on
        h.identify_tx = h.proto.sender(IDENTIFY)
    h.bank.receive(h.identify_tx.encode({"node_id": node_id}))
    h.collect()


def test_every_node_answers_a_broadcast_with_the_protocol_and_its_firmware(host, cfg) -> None:
    host.run(0.06)  # booted: PRE_OPERATIONAL, never started
    _identify(host, 0)
    answers = host.frames("NODE_IDENTITY")
    assert sorted(f.node for f in answers) == list(range(1, 25))
    fw = cfg.identity
    assert {(f.signals["protocol"], f.signals["firmware_major"], f.signals["firmware_minor"])
            for f in answers} == {(PROTOCOL_VERSION, fw.firmware_major, fw.firmware_minor)}


def test_only_the_addressed_node_answers_and_none_while_booting(host) -> None:
    _identify(host, 0)  # at power-on, in BOOT: checked and counted, not acted on
    assert host.frames("NODE_IDENTITY") == []
    host.run(0.06)
    host.nmt(NmtCommand.START)
    _identify(host, 13)
    assert [f.node for f in host.frames("NODE_IDENTITY")] == [13]  # OPERATIONAL answers as well
