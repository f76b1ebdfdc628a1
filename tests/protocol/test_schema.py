"""A DBC that lacks what the code needs fails at load with one ConfigError naming the file and the item."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from dbc.protocol import load_protocol
from umarm_errors import ConfigError


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "edited.dbc"
    p.write_text(text, encoding="ascii")
    return p


def _drop_message(text: str, frame_id: int) -> str:
    """Remove one BO_ block and every line that refers to the message."""
    text = re.sub(rf"^BO_ {frame_id} .*?\n\n", "", text, count=1, flags=re.S | re.M)
    return "\n".join(line for line in text.splitlines()
                     if not re.search(rf"(BO_|SG_|VAL_) {frame_id} ", line)) + "\n"


def test_packaged_dbc_loads_and_is_cached(proto) -> None:
    assert load_protocol() is proto
    assert proto.bitrate == 1_000_000 and proto.control_rate_hz == 150.0


def test_missing_message(tmp_path: Path, dbc_text: str) -> None:
    path = _write(tmp_path, _drop_message(dbc_text, 0x185))
    with pytest.raises(ConfigError) as exc:
        load_protocol(path)
    msg = str(exc.value)
    assert str(path) in msg and "NODE_STATUS_05 is missing" in msg


def test_missing_signal(tmp_path: Path, dbc_text: str) -> None:
    text = re.sub(r"^ SG_ valve_cmd .*\n", "", dbc_text, count=1, flags=re.M)
    text = text.replace("CM_ SG_ 385 valve_cmd", "CM_ SG_ 385 pressure")
    with pytest.raises(ConfigError, match=r"edited\.dbc.*NODE_STATUS_01\.valve_cmd is missing"):
        load_protocol(_write(tmp_path, text))


def test_wrong_signal_size_and_dlc(tmp_path: Path, dbc_text: str) -> None:
    text = dbc_text.replace(" SG_ cycle : 16|16@1+", " SG_ cycle : 16|12@1+", 1)
    text = text.replace("BO_ 129 NODE_EMCY_01: 4 VALVE_01", "BO_ 129 NODE_EMCY_01: 5 VALVE_01")
    with pytest.raises(ConfigError) as exc:
        load_protocol(_write(tmp_path, text))
    assert "HOST_SYNC.cycle is 12 bit; expected 16 bit" in str(exc.value)
    assert "NODE_EMCY_01 has DLC 5; expected 4" in str(exc.value)


def test_renumbered_value_table(tmp_path: Path, dbc_text: str) -> None:
    old = 'VAL_ 1 command 4 "ENTER_SAFE" 3 "RESET"'
    text = dbc_text.replace(old, 'VAL_ 1 command 4 "RESET" 3 "ENTER_SAFE"')
    expected = r"HOST_NMT\.command value table maps 3 to ENTER_SAFE; expected RESET"
    with pytest.raises(ConfigError, match=expected):
        load_protocol(_write(tmp_path, text))


def test_crc_not_byte_aligned(tmp_path: Path, dbc_text: str) -> None:
    head = "BO_ 0 HOST_ESTOP: 2 HOST\n SG_ crc : 0|8@1+"
    assert head in dbc_text
    text = dbc_text.replace(head, "BO_ 0 HOST_ESTOP: 2 HOST\n SG_ crc : 4|8@1+", 1)
    text = text.replace(" SG_ alive : 8|4@1+", " SG_ alive : 0|4@1+", 1)  # first message: HOST_ESTOP
    with pytest.raises(ConfigError, match=r"HOST_ESTOP\.crc must fill exactly one whole payload byte"):
        load_protocol(_write(tmp_path, text))


def test_unreadable_and_unparsable_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.dbc: cannot read DBC file"):
        load_protocol(tmp_path / "nope.dbc")
    with pytest.raises(ConfigError, match="expected a DBC file"):
        load_protocol(tmp_path)
    bad = tmp_path / "garbage.dbc"
    bad.write_text("BO_ this is not a dbc\n", encoding="ascii")
    with pytest.raises(ConfigError, match=r"garbage\.dbc: not a valid DBC file"):
        load_protocol(bad)


def test_cli_reports_config_errors_on_one_line(tmp_path: Path, capsys) -> None:
    from tools.cli import main

    assert main(["bus-report", "--dbc", str(tmp_path / "missing.dbc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.dbc" in err[0]


def test_timing_attributes_are_readable(proto) -> None:
    assert proto.min_interval_s("HOST_NMT") == 0.050 and proto.min_interval_s("HOST_ESTOP") == 0.020
    assert proto.min_interval_s("NODE_EMCY_24") == 0.5 and proto.min_interval_s("HOST_SYNC") is None
    assert proto.period_s("NODE_HEARTBEAT_01") == 0.1 and proto.period_s("HOST_NMT") is None
