"""The E2E limits live in the DBC and nowhere else: the host's verdict follows the DBC's value, the host
config refuses the old setting, and the generator, the committed DBC and the code agree."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import can
import pytest

from dbc.names import status_name
from dbc.protocol import load_protocol
from host.can_io import TxRx
from host.config import HostConfig, parse_host_config
from host.supervision import NodeSupervisor, SupervisionConfig
from tools import gen_dbc
from umarm_errors import ConfigError

_channels = itertools.count()
LIMIT_LINE = f'BA_ "E2EMaxCrcErrorsPerNode" {gen_dbc.E2E_MAX_CRC_ERRORS_PER_NODE};'


def _corrupt_status_cycles(proto, n_corrupt: int, node: int = 9) -> tuple[NodeSupervisor, list[bool]]:
    """Every node sends a good status each cycle; ``node`` also sends one frame with a flipped payload
    bit per cycle for ``n_corrupt`` cycles. Returns the supervisor and each cycle's go-safe verdict."""
    ch = f"e2e-attr-{next(_channels)}"
    host_bus = can.Bus(interface="virtual", channel=ch)
    node_bus = can.Bus(interface="virtual", channel=ch)
    try:
        sup = NodeSupervisor(SupervisionConfig(policy="go-safe"),
                             max_crc_errors=proto.e2e_max_crc_errors_per_node)
        io = TxRx(host_bus, proto, sup, clock=time.monotonic)
        senders = {nn: proto.sender(status_name(nn)) for nn in range(1, 25)}
        stops = []
        for cycle in range(n_corrupt + 1):
            for nn, tx in senders.items():
                good = tx.encode({"pressure": 100.0, "valve_cmd": 0.0, "state": 2, "fault": 0})
                node_bus.send(good)
                if nn == node and cycle < n_corrupt:
                    bad = bytearray(good.data)
                    bad[2] ^= 0x10  # a flipped bit on the wire: CRC fails
                    node_bus.send(can.Message(arbitration_id=good.arbitration_id, data=bad,
                                              is_extended_id=False))
            io.poll()
            stops.append(sup.end_cycle(cycle / 150.0).safe_stop)
        return sup, stops
    finally:
        host_bus.shutdown()
        node_bus.shutdown()


def test_the_hosts_crc_limit_is_the_dbcs(tmp_path: Path, dbc_text: str) -> None:
    """A DBC saying 2 stops a go-safe host at the second CRC failure of one node; the shipped 10 does not."""
    assert LIMIT_LINE in dbc_text
    edited = tmp_path / "limit2.dbc"
    edited.write_text(dbc_text.replace(LIMIT_LINE, 'BA_ "E2EMaxCrcErrorsPerNode" 2;'), encoding="ascii")
    strict = load_protocol(edited)
    assert strict.e2e_max_crc_errors_per_node == 2
    sup, stops = _corrupt_status_cycles(strict, 2)
    assert sup.e2e_errors[8] == 2 and stops == [False, True, True]
    shipped = load_protocol()
    sup, stops = _corrupt_status_cycles(shipped, 2)
    assert sup.e2e_errors[8] == 2 and not any(stops)


def test_generator_dbc_and_host_agree(proto) -> None:
    assert proto.e2e_max_crc_errors_per_node == gen_dbc.E2E_MAX_CRC_ERRORS_PER_NODE
    assert NodeSupervisor(SupervisionConfig()).max_crc_errors == proto.e2e_max_crc_errors_per_node
    assert not hasattr(HostConfig().supervision, "max_e2e_errors")


def test_host_config_refuses_the_old_setting() -> None:
    with pytest.raises(ConfigError) as err:
        parse_host_config({"supervision": {"max_e2e_errors": 10}}, "host.toml")
    msg = str(err.value)
    assert "host.toml" in msg and "max_e2e_errors" in msg and "E2EMaxCrcErrorsPerNode" in msg
    assert "\n" not in msg


def test_a_dbc_without_the_attribute_is_refused(tmp_path: Path, dbc_text: str) -> None:
    lines = [ln for ln in dbc_text.splitlines() if "E2EMaxCrcErrorsPerNode" not in ln]
    path = tmp_path / "no_limit.dbc"
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    with pytest.raises(ConfigError, match=r"no_limit\.dbc.*E2EMaxCrcErrorsPerNode"):
        load_protocol(path)


def test_the_host_program_takes_the_limit_from_its_protocol(tmp_path: Path, dbc_text: str) -> None:
    """HostApp hands its Protocol's value to its supervisor (the wiring the two tests above assume)."""
    from host.app import HostApp
    from host.model.arm import load_arm
    from host.tasks.spec import load_task

    edited = tmp_path / "limit3.dbc"
    edited.write_text(dbc_text.replace(LIMIT_LINE, 'BA_ "E2EMaxCrcErrorsPerNode" 3;'), encoding="ascii")
    bus = can.Bus(interface="virtual", channel=f"e2e-attr-{next(_channels)}")
    try:
        app = HostApp(load_arm("baseline"), load_task("hold"), HostConfig(), bus, load_protocol(edited), None,
                      150.0, None, install_signals=False)
        assert app.sup.max_crc_errors == 3
    finally:
        bus.shutdown()
