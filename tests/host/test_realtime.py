"""host.realtime: the [realtime] config, the measures as the OS grants or refuses them, the collector
moved into the slack, and the per-cycle attribution -- observed through the interpreter's own gc state
(``gc.get_freeze_count``, ``gc.callbacks``) and ``getrusage``, nothing mocked. No timing is asserted.

The OS-level measures (mlockall, SCHED_FIFO, affinity) are only ever *applied* in a child process
(the refusal test) or to a CPU that does not exist (nothing changes): the test process keeps its own."""

from __future__ import annotations

import gc
import json
import os
import shutil
import subprocess
import sys
import weakref
from pathlib import Path

import numpy as np
import pytest

from host.config import load_host_config, parse_host_config
from host.realtime import FORCE_FACTOR, CycleProbe, ProcessMeasures, RealtimeConfig, SlackCollector
from tools.cli import main
from umarm_errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]


class _Node:
    """A reference cycle: only the cyclic collector frees it."""

    def __init__(self) -> None:
        self.me = self


def _collections() -> tuple[list[int], object]:
    """A list that gc.callbacks fills with the generation of every collection that finishes."""
    seen: list[int] = []

    def cb(phase: str, info: dict) -> None:
        if phase == "stop":
            seen.append(info["generation"])

    gc.callbacks.append(cb)
    return seen, cb


# -- config ----------------------------------------------------------------------------------------
def test_realtime_defaults_and_a_full_section() -> None:
    d = load_host_config(None).realtime
    assert (d.gc_freeze, d.gc_collect_in_slack, d.mlockall, d.sched_fifo_priority, d.cpu_affinity) == (
        True, True, False, 0, ())
    cfg = parse_host_config({"realtime": {"gc_freeze": False, "gc_collect_in_slack": False, "mlockall": True,
                                          "sched_fifo_priority": 50, "cpu_affinity": [3, 1],
                                          "worst_cycles": 20}}, "h.toml").realtime
    assert cfg == RealtimeConfig(False, False, True, 50, (1, 3), 20)


@pytest.mark.parametrize(("table", "needle"), [
    ({"sched_fifo_priority": 150}, "realtime.sched_fifo_priority = 150, expected <= 99"),
    ({"sched_fifo_priority": -1}, "realtime.sched_fifo_priority = -1, expected >= 0"),
    ({"sched_fifo_priority": 5.5}, "realtime.sched_fifo_priority = 5.5, expected an integer"),
    ({"cpu_affinity": 1}, "realtime.cpu_affinity = 1, expected an array of CPU numbers 0..4095"),
    ({"cpu_affinity": [0, -2]}, "realtime.cpu_affinity = [0, -2], expected an array of CPU numbers"),
    ({"cpu_affinity": [True]}, "realtime.cpu_affinity = [True], expected an array of CPU numbers"),
    ({"cpu_affinity": [1, 1]}, "realtime.cpu_affinity = [1, 1], expected CPU numbers without duplicates"),
    ({"mlockall": "yes"}, "realtime.mlockall = 'yes', expected true or false"),
    ({"gc_freez": True}, "unknown field 'realtime.gc_freez', expected one of gc_freeze"),
])
def test_bad_realtime_fields_are_one_line_naming_file_field_value_expected(
        tmp_path: Path, table: dict, needle: str) -> None:
    path = tmp_path / "host.toml"
    _write_toml(path, table)
    with pytest.raises(ConfigError) as err:
        load_host_config(path)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(str(path)) and needle in msg, msg


def _write_toml(path: Path, table: dict) -> None:
    """A [realtime] table as TOML (values: ints, floats, bools, strings, arrays of those)."""
    def val(v: object) -> str:
        if isinstance(v, bool):
            return str(v).lower()
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)
    path.write_text("[realtime]\n" + "".join(f"{k} = {val(v)}\n" for k, v in table.items()), encoding="utf-8")


# -- the collector -----------------------------------------------------------------------------------
def test_freeze_moves_the_start_up_out_of_every_collection_and_restore_undoes_it() -> None:
    assert gc.get_freeze_count() == 0
    m = ProcessMeasures(RealtimeConfig(gc_collect_in_slack=False))
    m.apply()
    try:
        assert gc.get_freeze_count() > 1000  # the interpreter, numpy, the test modules: all frozen
        rec = m.record()
        assert rec["applied"]["gc_freeze"] is True and rec["applied"]["frozen_objects"] > 1000
        assert rec["applied"]["mlockall"] is False and rec["warnings"] == []
        assert rec["applied"]["cpu_affinity"] == sorted(os.sched_getaffinity(0))  # untouched
    finally:
        m.restore()
    assert gc.get_freeze_count() == 0


def test_the_collector_waits_for_slack_and_then_frees_the_cycles() -> None:
    slack = SlackCollector()
    seen, cb = _collections()
    was = gc.isenabled()
    slack.start()
    try:
        assert not gc.isenabled()
        junk = [_Node() for _ in range(3 * gc.get_threshold()[0])]
        ref = weakref.ref(junk[0])
        del junk
        assert slack.after_cycle(slack_s=0.0) is None  # no slack: put off
        assert slack.deferred == 1 and seen == [] and ref() is not None
        gen = slack.after_cycle(slack_s=1.0)  # the cycle's work done, time left: collect now
        assert gen is not None and seen == [gen] and ref() is None
        assert slack.summary()["collections_by_generation"][gen] == 1
        assert slack.after_cycle(slack_s=1.0) is None  # below the threshold again: nothing to do
    finally:
        slack.stop()
        gc.callbacks.remove(cb)
    assert gc.isenabled() == was


def test_a_collector_put_off_too_long_collects_anyway() -> None:
    slack = SlackCollector()
    slack.start()
    try:
        junk = [_Node() for _ in range((FORCE_FACTOR + 2) * gc.get_threshold()[0])]
        del junk
        assert slack.after_cycle(slack_s=-0.001) is not None  # an overrun cycle, but memory wins
        assert slack.forced == 1
    finally:
        slack.stop()


# -- attribution -----------------------------------------------------------------------------------
def test_the_probe_attributes_collections_and_page_faults_to_their_cycle() -> None:
    probe = CycleProbe(worst_n=2)
    try:
        probe.woke(7, 1500)
        gc.collect()  # inside the compute window
        probe.done(9_000_000)
        probe.woke(8, 0)
        block = np.ones(32 << 20, np.uint8)  # 32 MiB touched for the first time: minor faults
        probe.done(5_000_000)
        del block
        probe.woke(9, 0)
        probe.done(1_000)  # a quiet cycle: not among the 2 worst
        gc.collect()  # between cycles: outside the compute window
        s = probe.summary()
    finally:
        probe.close()
    assert probe._on_gc not in gc.callbacks
    assert s["cycles"] == 3 and s["cycles_with"]["gc"] == 1 and s["totals"]["gc_outside_compute"] == 1
    assert s["totals"]["gc_in_compute_ms"] == s["totals"]["gc_in_compute_max_ms"] > 0
    # 32 MiB: 8192 faults of 4 KiB pages, or 16 where transparent huge pages (2 MiB) back the block
    assert s["cycles_with"]["minflt"] >= 1 and s["totals"]["minflt"] >= 16
    first, second = s["worst_cycles"]
    assert (first["cycle"], first["compute_us"], first["lateness_us"]) == (7, 9000.0, 1.5)
    assert first["gc_generation"] == 2 and first["gc_ms"] > 0
    assert second["cycle"] == 8 and second["gc_generation"] is None and second["minflt"] >= 16


# -- refusals ----------------------------------------------------------------------------------------
def test_a_cpu_this_machine_does_not_have_is_a_warning_not_a_traceback(capsys) -> None:
    m = ProcessMeasures(RealtimeConfig(gc_freeze=False, cpu_affinity=(4095,)))
    before = os.sched_getaffinity(0)
    m.apply()
    m.restore()
    err = capsys.readouterr().err
    assert os.sched_getaffinity(0) == before
    assert err.count("\n") == 1
    assert "umarm host: realtime: cpu_affinity = [4095] not applied: CPU(s) [4095] not available" in err
    assert m.record()["applied"]["cpu_affinity"] == sorted(before) and m.record()["warnings"]


CHILD = """
import json, sys
from host.realtime import ProcessMeasures, RealtimeConfig
m = ProcessMeasures(RealtimeConfig(gc_freeze=False, mlockall=True, sched_fifo_priority=10))
m.apply()
print(json.dumps(m.record()))
"""


def test_refused_mlockall_and_sched_fifo_fall_back_with_a_warning() -> None:
    """An unprivileged process (the container's root drops to nobody with setpriv): both measures are
    refused by the OS, the host says which and why on stderr and records what it runs with."""
    cmd = [sys.executable, "-c", CHILD]
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root without setpriv: cannot run an unprivileged child")
        drop = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "--inh-caps=-all",
                "--bounding-set=-all"]
        probe = subprocess.run([*drop, sys.executable, "-c", "import host.realtime"], cwd=ROOT,
                               capture_output=True, text=True, timeout=60,
                               env={**os.environ, "PYTHONPATH": str(ROOT)})
        if probe.returncode != 0:  # the interpreter or the checkout is not readable by nobody here
            pytest.skip(f"user nobody cannot run this interpreter: {probe.stderr.strip()[-200:]}")
        cmd = [*drop, *cmd]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    rec = json.loads(proc.stdout)
    applied, warnings = rec["applied"], rec["warnings"]
    assert rec["requested"]["sched_fifo_priority"] == 10 and rec["requested"]["mlockall"] is True
    # whatever this OS grants an unprivileged process, the record and the warnings agree with it
    fifo = applied["scheduler"] == "SCHED_FIFO 10"
    assert fifo == (not any("sched_fifo_priority" in w for w in warnings))
    assert applied["mlockall"] == (not any("mlockall" in w for w in warnings))
    if applied["scheduler"] != "SCHED_FIFO 10":
        assert "sched_fifo_priority = 10 not applied" in proc.stderr and "LimitRTPRIO=10" in proc.stderr
    if not applied["mlockall"]:
        assert "mlockall = true not applied" in proc.stderr and "LimitMEMLOCK=infinity" in proc.stderr
    if os.geteuid() == 0:  # dropped to nobody: RLIMIT_RTPRIO 0, memlock far below a Python process
        assert applied["scheduler"] == "SCHED_OTHER" and applied["mlockall"] is False


# -- through umarm host ------------------------------------------------------------------------------
def test_umarm_host_records_what_was_requested_and_applied_in_summary_json(tmp_path: Path, capsys) -> None:
    _write_toml(tmp_path / "host.toml", {"cpu_affinity": [4095], "worst_cycles": 3})
    code = main(["host", "--bus", "virtual:rt-summary", "--listen-only", "--duration", "0.3", "--config",
                 str(tmp_path / "host.toml"), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "umarm host: realtime: cpu_affinity = [4095] not applied" in err
    rt = json.loads((tmp_path / "run" / "summary.json").read_text())["realtime"]
    assert rt["requested"]["cpu_affinity"] == [4095] and rt["requested"]["gc_freeze"] is True
    assert rt["applied"]["gc_freeze"] is True and rt["applied"]["frozen_objects"] > 1000
    # sched_fifo_priority 0: the policy this (test) process was started with, left as it was
    inherited = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}[
        os.sched_getscheduler(0)]
    assert rt["applied"]["scheduler"].split()[0] == inherited
    assert len(rt["warnings"]) == 1 and "4095" in rt["warnings"][0]
    assert rt["cycles"] > 0 and 0 < len(rt["worst_cycles"]) <= 3
    assert set(rt["worst_cycles"][0]) >= {"compute_us", "cpu_us", "lateness_us", "gc_ms", "minflt", "majflt",
                                          "nivcsw"}
    assert gc.get_freeze_count() == 0 and gc.isenabled()  # the process handed back as it was
