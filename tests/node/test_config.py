"""Node parameter files: the packaged one loads; bad input names file, field, value and expectation."""

from __future__ import annotations

from pathlib import Path

import pytest

from node_emulator.config import DEFAULT_PATH, load_config
from tools.cli import main
from umarm_errors import ConfigError


def test_packaged_config_loads_with_both_variants():
    cfg = load_config()
    assert cfg.nodes.high_flow == tuple(range(1, 9))
    assert cfg.is_high_flow(8) and not cfg.is_high_flow(9)
    assert cfg.variant_of(1).fill_conductance_l_s_bar > cfg.variant_of(24).fill_conductance_l_s_bar
    assert cfg.clock.regulator_hz >= 1000.0
    assert cfg.watchdog.safe_after_s > cfg.watchdog.hold_after_s


def _write(tmp_path: Path, old: str, new: str) -> Path:
    text = DEFAULT_PATH.read_text()
    assert old in text
    p = tmp_path / "nodes.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(("old", "new", "expect"), [
    ("regulator_hz = 1000.0", "regulator_hz = 500.0", ["clock.regulator_hz = 500.0", ">= 1000 Hz"]),
    ("safe_after_s = 0.5", "safe_after_s = 0.01", ["watchdog.safe_after_s = 0.01", "hold_after_s"]),
    ("max_kpa = 400.0", "max_kpa = 700.0", ["limits.max_kpa = 700.0", "511.5"]),
    ("max_kpa = 400.0", 'max_kpa = "high"', ["limits.max_kpa = 'high'", "expected a finite number"]),
    ("critical_ratio = 0.3", "critical_ratio = 1.2",
     ["variant.standard.critical_ratio = 1.2", "0 < b < 1"]),
    ("adc_bits = 12", "adc_bits = 12\nadc_bist = 3", ["unknown field 'sensor.adc_bist'"]),
    ("high_flow = [1, 2, 3, 4, 5, 6, 7, 8]", "high_flow = [0, 30]", ["nodes.high_flow = [0, 30]", "1..24"]),
    ("kp_per_kpa = 0.04 ", "#kp_per_kpa = 0.04 ", ["missing field 'variant.standard.kp_per_kpa'"]),
    ("adc_bits = 12", "adc_bits = true", ["sensor.adc_bits = True: expected an integer"]),
    ("high_flow = [1, 2, 3, 4, 5, 6, 7, 8]", "high_flow = [1, 2.5]",
     ["nodes.high_flow = [1, 2.5]: expected an array of integers"]),
    ("[sensor]", "[sensors]\nx = 1\n[sensor]", ["unknown field 'sensors', expected one of supply"]),
])
def test_bad_values_are_named(tmp_path, old, new, expect):
    path = _write(tmp_path, old, new)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    msg = str(err.value)
    assert str(path) in msg
    for part in expect:
        assert part in msg


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[clock\nregulator_hz = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_overrides_go_through_validation():
    cfg = load_config()
    assert cfg.with_overrides(watchdog={"hold_after_s": 0.1}).watchdog.hold_after_s == 0.1
    with pytest.raises(ConfigError, match="hold_after_s"):
        cfg.with_overrides(watchdog={"hold_after_s": 0.9})


def test_cli_reports_a_bad_config_on_one_line(tmp_path, capsys):
    path = _write(tmp_path, "noise_kpa = 0.15", "noise_kpa = -1")
    assert main(["step-response", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "sensor.noise_kpa = -1" in err


def test_a_dbc_without_a_node_message_fails_at_start(tmp_path):
    from dbc.protocol import DEFAULT_DBC, load_protocol
    from node_emulator.bank import NodeBank

    lines = DEFAULT_DBC.read_text().splitlines(keepends=True)
    start = next(k for k, line in enumerate(lines) if line.startswith("BO_ 389 NODE_STATUS_05"))
    end = next(k for k in range(start + 1, len(lines)) if not lines[k].startswith(" SG_"))
    bad = tmp_path / "umarm.dbc"
    rest = [line for line in lines[:start] + lines[end:]
            if not any(tag in line for tag in ("BO_ 389 ", "SG_ 389 ", "VAL_ 389 "))]
    bad.write_text("".join(rest))
    with pytest.raises(ConfigError) as err:
        NodeBank(protocol=load_protocol(bad))
    assert "NODE_STATUS_05" in str(err.value) and str(bad) in str(err.value)
