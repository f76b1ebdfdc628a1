"""`umarm dbc-c`: the generated C packs and unpacks byte-identically to Python, and its E2E CRC agrees."""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest

from dbc import e2e
from tools.cli import main

GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc is not installed; the C cross-check needs it")


def _harness(messages) -> str:
    """A C program: 'P idx v0 v1 ..' packs raw values, 'U idx b0 b1 ..' unpacks bytes (signal order)."""
    cases = []
    for idx, m in enumerate(messages):
        c = m.name.lower()
        sigs = [s.name for s in m.signals]
        pack = "".join(f"s.{n} = v[{i}]; " for i, n in enumerate(sigs))
        show = " ".join(f'printf(" %lld", (long long)s.{n});' for n in sigs)
        cases.append(f"""
    case {idx}: {{
        struct umarm_{c}_t s;
        if (op == 'P') {{
            for (int i = 0; i < {len(sigs)}; i++) if (scanf("%lld", &v[i]) != 1) return 3;
            {pack}
            int n = umarm_{c}_pack(buf, &s, sizeof buf);
            if (n != {m.length}) return 4;
            for (int i = 0; i < n; i++) printf("%02x", buf[i]);
            printf(" %02x\\n", umarm_frame_crc({m.frame_id}u, buf, (size_t)n));
        }} else {{
            for (int i = 0; i < {m.length}; i++) {{ unsigned int b; if (scanf("%x", &b) != 1) return 5;
                buf[i] = (uint8_t)b; }}
            if (umarm_{c}_unpack(&s, buf, {m.length}) != 0) return 6;
            {show}
            printf("\\n");
        }}
    }} break;""")
    return """#include <stdio.h>
#include <stdint.h>
#include "umarm.h"
#include "umarm_e2e.h"
int main(void) {
    char op; int idx; long long v[16]; uint8_t buf[8];
    while (scanf(" %c %d", &op, &idx) == 2) {
        switch (idx) {""" + "".join(cases) + """
        default: return 2;
        }
    }
    return 0;
}
"""


def _raw_range(sig) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


@pytest.fixture(scope="module")
def harness(tmp_path_factory, proto) -> Path:
    out = tmp_path_factory.mktemp("dbc_c")
    assert main(["dbc-c", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {"umarm.h", "umarm.c", "umarm_e2e.h"}
    (out / "harness.c").write_text(_harness(proto.messages), encoding="ascii")
    exe = out / "harness"
    subprocess.run([GCC, "-std=c99", "-O0", "-Wall", "-Werror", "-Wno-unused-variable", "-I", str(out),
                    str(out / "harness.c"), str(out / "umarm.c"), "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    return exe


@needs_gcc
def test_c_and_python_encodings_are_byte_identical(proto, harness: Path) -> None:
    rng = random.Random(20261213)
    cases = []  # (message, raw values in signal order)
    for m in proto.messages:
        ranges = [_raw_range(s) for s in m.signals]
        cases.append((m, [lo for lo, _ in ranges]))
        cases.append((m, [hi for _, hi in ranges]))
        cases += [(m, [rng.randint(lo, hi) for lo, hi in ranges]) for _ in range(12)]
    index = {m.name: i for i, m in enumerate(proto.messages)}
    lines = []
    expected_pack, expected_unpack = [], []
    for m, raw in cases:
        values = dict(zip([s.name for s in m.signals], raw, strict=True))
        data = m.encode(values, scaling=False, strict=False)
        lines.append(f"P {index[m.name]} " + " ".join(map(str, raw)))
        with_zero = m.encode({**values, "crc": 0}, scaling=False, strict=False)
        expected_pack.append(f"{data.hex()} {e2e.frame_crc(m.frame_id, with_zero):02x}")
        lines.append(f"U {index[m.name]} " + " ".join(f"{b:02x}" for b in data))
        expected_unpack.append(" " + " ".join(map(str, raw)))
    run = subprocess.run([str(harness)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                         check=True)
    out = run.stdout.splitlines()
    assert len(out) == 2 * len(cases)
    assert out[0::2] == expected_pack
    assert out[1::2] == expected_unpack
    assert len(cases) == 14 * 105


def test_dbc_c_reports_unwritable_output(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="ascii")
    assert main(["dbc-c", str(blocker / "sub")]) == 2
    assert "cannot create output directory" in capsys.readouterr().err
