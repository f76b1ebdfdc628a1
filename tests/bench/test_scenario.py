"""Scenario files: every shipped example loads; every kind of mistake names file, field and value."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.scenario import FAULT_TYPES, example_scenarios, load_scenario
from umarm_errors import ConfigError

GOOD = """
[scenario]
name = "x"
duration_s = 3.0
seed = 9

[bus]
stuffing = "actual"

[[faults]]
type = "frame_loss"
start_s = 1.0
duration_s = 0.5
messages = ["NODE_STATUS_0*"]
direction = "nodes_to_host"
probability = 0.25
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_shipped_examples_load_and_cover_every_fault_type() -> None:
    """Every fault type has a shipped scenario: the bench's examples, or (for the faults of the simulated
    host, which need the host) the HIL cases."""
    paths = example_scenarios()
    assert paths
    seen = {f.type for p in paths for f in load_scenario(p).faults}
    hil = {f.type for p in sorted((paths[0].parent / "hil").glob("*.toml")) for f in load_scenario(p).faults}
    assert seen | hil == set(FAULT_TYPES)
    assert {t for t in hil - seen if FAULT_TYPES[t].layer != "host"} == set()


def test_good_file_parses_with_defaults(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, GOOD))
    assert (s.name, s.duration_s, s.seed, s.stuffing, s.bitrate) == ("x", 3.0, 9, "actual", 1e6)
    (f,) = s.faults
    assert f.params == {"probability": 0.25}
    assert f.active(1.0) and f.active(1.49) and not f.active(1.5) and not f.active(0.99)


def test_babbler_defaults_to_its_own_emcy(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, '[[faults]]\ntype = "babbling_node"\nstart_s = 0\nnodes = [4]\n'))
    assert s.faults[0].params["message"] == "NODE_EMCY_04"
    assert s.faults[0].end_s == float("inf")


@pytest.mark.parametrize(("text", "needle"), [
    ('[[faults]]\ntype = "gremlin"\nstart_s = 0\n', "faults[0].type = 'gremlin': expected one of latency"),
    ('[[faults]]\ntype = "stuck_valve"\nstart_s = 0\n', "faults[0].nodes is missing"),
    ('[[faults]]\ntype = "stuck_valve"\nstart_s = 0\nnodes = [25]\n',
     "faults[0].nodes = 25: expected a node"),
    ('[[faults]]\ntype = "frame_loss"\nstart_s = 0\nprobability = 1.5\n',
     "faults[0].probability = 1.5: expected a probability 0..1"),
    ('[[faults]]\ntype = "frame_loss"\nstart_s = -1\n', "faults[0].start_s = -1.0: expected a start time"),
    ('[[faults]]\ntype = "frame_loss"\nstart_s = 0\nduration_s = 0\n', "faults[0].duration_s = 0.0"),
    ('[[faults]]\ntype = "frame_loss"\n', "faults[0].start_s is missing"),
    ('[[faults]]\ntype = "frame_loss"\nstart_s = 0\nmessages = ["NODE_STAT_*"]\n',
     "faults[0].messages = 'NODE_STAT_*': expected a DBC message name"),
    ('[[faults]]\ntype = "frame_loss"\nstart_s = 0\nprobabilty = 0.5\n', "unknown key 'probabilty'"),
    ('[[faults]]\ntype = "stuck_valve"\nstart_s = 0\nnodes = [1]\nmessages = ["HOST_SYNC"]\n',
     "unknown key 'messages'"),
    ('[[faults]]\ntype = "sensor_bias"\nstart_s = 0\nnodes = [1]\n', "faults[0].bias_kpa is missing"),
    ('[[faults]]\ntype = "sensor_bias"\nstart_s = 0\nnodes = [1]\nbias_kpa = "high"\n',
     "faults[0].bias_kpa = 'high'"),
    ('[[faults]]\ntype = "babbling_node"\nstart_s = 0\nnodes = [1, 2]\n', "exactly one node"),
    ('[[faults]]\ntype = "latency"\nstart_s = 0\nlatency_s = 0.001\ndirection = "up"\n',
     "faults[0].direction = 'up'"),
    ('[[faults]]\ntype = "corrupt_crc"\nstart_s = 0\nmode = "zap"\n', "faults[0].mode = 'zap'"),
    ('[bus]\nbitrate = 5e6\n', "bus.bitrate = 5000000.0"),
    ('[bus]\nstuffing = "none"\n', "bus.stuffing = 'none'"),
    ('[scenario]\nduration = 3\n', "[scenario]: unknown key 'duration'"),
    ('[[faults]]\ntype = "mocap_dropout"\nstart_s = 0\nnodes = [1]\n', "unknown key 'nodes'"),
    ("[[faults]\n", "not valid TOML"),
])
def test_mistakes_are_config_errors_naming_the_field(tmp_path: Path, text: str, needle: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert str(path) in msg
    assert needle in msg


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="scenario file not found"):
        load_scenario(tmp_path / "nope.toml")
