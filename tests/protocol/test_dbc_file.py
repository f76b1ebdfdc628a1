"""The committed DBC: what CONVENTIONS.md promises, parsed identically by cantools and canmatrix."""

from __future__ import annotations

import re
from pathlib import Path

import canmatrix.formats
import cantools
import pytest

from dbc.names import N_NODES
from dbc.protocol import DEFAULT_DBC
from tools import gen_dbc

CONVENTIONS = Path(__file__).resolve().parents[2] / "docs" / "CONVENTIONS.md"


def test_committed_dbc_is_the_generator_output(dbc_text: str) -> None:
    assert dbc_text == gen_dbc.render(), "dbc/umarm.dbc drifted from tools/gen_dbc.py: rerun the generator"


def test_105_messages_with_senders_and_nodes(proto) -> None:
    db = proto.db
    assert len(db.messages) == 4 + 24 + 5 + 24 + 24 + 24
    assert [n.name for n in db.nodes] == ["HOST"] + [f"VALVE_{nn:02d}" for nn in range(1, 25)]
    for m in db.messages:
        assert len(m.senders) == 1
        expected = "HOST" if m.name.startswith("HOST_") else f"VALVE_{m.name[-2:]}"
        assert m.senders[0] == expected, m.name


def _conventions_rows() -> dict[str, tuple[str, int]]:
    """message pattern -> (ID text, DLC) from the protocol table in docs/CONVENTIONS.md."""
    rows = {}
    for line in CONVENTIONS.read_text(encoding="utf-8").splitlines():
        m = re.match(r"\| (0x[0-9A-Fa-f+.a-z]+) \| `([A-Z_0-9.n]+)` \| \S+ \| (\d) \|", line)
        if m:
            rows[m.group(2)] = (m.group(1), int(m.group(3)))
    return rows


def test_ids_and_dlcs_match_the_conventions_table(proto) -> None:
    rows = _conventions_rows()
    assert rows["HOST_ESTOP"] == ("0x000", 2)
    expected: dict[str, tuple[int, int]] = {
        "HOST_ESTOP": (0x000, rows["HOST_ESTOP"][1]),
        "HOST_NMT": (0x001, rows["HOST_NMT"][1]),
        "HOST_SYNC": (0x080, rows["HOST_SYNC"][1]),
        "HOST_IDENTIFY": (0x7E5, rows["HOST_IDENTIFY"][1]),
    }
    for k in range(1, 6):
        expected[f"HOST_TARGETS_{k}"] = (0x0FF + k, rows["HOST_TARGETS_1..5"][1])
    for nn in range(1, N_NODES + 1):
        expected[f"NODE_EMCY_{nn:02d}"] = (0x080 + nn, rows["NODE_EMCY_nn"][1])
        expected[f"NODE_STATUS_{nn:02d}"] = (0x180 + nn, rows["NODE_STATUS_nn"][1])
        expected[f"NODE_HEARTBEAT_{nn:02d}"] = (0x700 + nn, rows["NODE_HEARTBEAT_nn"][1])
        expected[f"NODE_IDENTITY_{nn:02d}"] = (0x740 + nn, rows["NODE_IDENTITY_nn"][1])
    got = {m.name: (m.frame_id, m.length) for m in proto.db.messages}
    assert got == expected


def test_periods_and_send_types(proto) -> None:
    for m in proto.db.messages:
        attrs = m.dbc.attributes
        if m.name in ("HOST_ESTOP", "HOST_NMT", "HOST_IDENTIFY") or m.name.startswith(("NODE_EMCY",
                                                                                       "NODE_IDENTITY")):
            assert attrs["GenMsgSendType"].value == 1 and m.cycle_time in (None, 0), m.name
            assert attrs["GenMsgDelayTime"].value > 0, m.name
        elif m.name.startswith("NODE_HEARTBEAT"):
            assert m.cycle_time == 100.0
        else:
            assert m.cycle_time == pytest.approx(1000 / 150, abs=1e-3), m.name
            assert attrs["UmarmControlCycle"].value == 1


def _cantools_view(db: cantools.database.can.Database) -> dict:
    out = {}
    for m in db.messages:
        sigs = {}
        for s in m.signals:
            choices = {int(k): str(v) for k, v in (s.choices or {}).items()}
            sigs[s.name] = (s.start, s.length, s.byte_order == "little_endian", s.is_signed,
                            float(s.scale), float(s.offset), float(s.minimum), float(s.maximum),
                            s.unit or "", choices, tuple(s.receivers))
        attrs = m.dbc.attributes
        cycle = attrs.get("GenMsgCycleTime")
        timing = (["Cyclic", "Event"][attrs["GenMsgSendType"].value], str(attrs["GenMsgDelayTime"].value)
                  if "GenMsgDelayTime" in attrs else None)
        out[m.name] = (m.frame_id, m.length, tuple(m.senders), str(cycle.value) if cycle else None, sigs,
                       timing)
    return out


def _canmatrix_view(path: Path) -> dict:
    cm = canmatrix.formats.loadp_flat(str(path))
    out = {}
    for f in cm.frames:
        sigs = {}
        for s in f.signals:
            sigs[s.name] = (s.start_bit, s.size, s.is_little_endian, s.is_signed, float(s.factor),
                            float(s.offset), float(s.min), float(s.max), s.unit or "",
                            {int(k): str(v) for k, v in s.values.items()}, tuple(s.receivers))
        cycle = f.attributes.get("GenMsgCycleTime")
        cycle_text = None if cycle is None else str(cycle)
        timing = (f.attributes.get("GenMsgSendType"), f.attributes.get("GenMsgDelayTime"))
        out[f.name] = (f.arbitration_id.id, f.size, tuple(f.transmitters), cycle_text, sigs, timing)
    return out


def test_cantools_and_canmatrix_agree(proto) -> None:
    a = _cantools_view(proto.db)
    b = _canmatrix_view(DEFAULT_DBC)
    assert a.keys() == b.keys()
    for name in a:
        fa, fb = a[name], b[name]
        assert fa[:3] == fb[:3], name
        if fa[3] is not None:
            assert float(fa[3]) == pytest.approx(float(fb[3]), abs=1e-9), name
        assert fa[4].keys() == fb[4].keys(), name
        for sig in fa[4]:
            sa, sb = fa[4][sig], fb[4][sig]
            assert sa[:4] == sb[:4], (name, sig)
            assert sa[4:8] == pytest.approx(sb[4:8], rel=1e-12), (name, sig)
            assert sa[8:] == sb[8:], (name, sig)
        assert fa[5] == fb[5], name


def test_units_and_value_tables_present(proto) -> None:
    status = proto.message("NODE_STATUS_07")
    assert status.get_signal_by_name("pressure").unit == "kPa"
    assert status.get_signal_by_name("valve_cmd").minimum == -1.0
    assert {int(k): str(v) for k, v in status.get_signal_by_name("state").choices.items()} == {
        0: "BOOT", 1: "PRE_OPERATIONAL", 2: "OPERATIONAL", 3: "SAFE", 4: "FAULT"}
    nmt = proto.message("HOST_NMT").get_signal_by_name("command")
    assert {str(v) for v in nmt.choices.values()} == {"START", "STOP", "RESET", "ENTER_SAFE"}
    assert proto.message("HOST_TARGETS_3").get_signal_by_name("target_c").unit == "kPa"


def test_emcy_codes_are_the_fault_bits_plus_one() -> None:
    """docs/CONVENTIONS.md: EmcyErrorCode 1..8 = fault flag bit 0..7 + 1, by the same names (the table
    writes both enums; node_emulator.firmware maps a bit to its code by name)."""
    from dbc.names import EmcyErrorCode, FaultFlag

    for f in FaultFlag:
        assert EmcyErrorCode[str(f.name)] == int(f).bit_length()


def test_the_constants_code_imports_are_the_dbc_s(proto) -> None:
    """The control rate, bitrate and bus pressure range that configs and defaults import from the table
    are the loaded DBC's (the DBC itself is the table's rendering: the first test of this file)."""
    from dbc.names import BITRATE, CONTROL_RATE_HZ, PRESSURE_MAX_KPA

    assert proto.control_rate_hz == CONTROL_RATE_HZ and proto.bitrate == BITRATE
    for name, sig in (("HOST_TARGETS_1", "target_a"), ("NODE_STATUS_01", "pressure")):
        assert proto.message(name).get_signal_by_name(sig).maximum == PRESSURE_MAX_KPA
