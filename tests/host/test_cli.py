"""The umarm host / perf / monitor commands: bad input is one line and exit 2; real runs against the
in-process bench write their run folder; monitor and --listen-only never send."""

from __future__ import annotations

import json
import socket
import sys

import pytest

from host.model.arm import load_arm
from tests.host.node_rig import NodeRig
from tools.cli import main

ARM = load_arm("baseline")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(autouse=True)
def _fast_thread_switching():
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    yield
    sys.setswitchinterval(old)


def host(*extra: str, bus: str = "virtual:cli-bad", pose: str = "udp://127.0.0.1:0",
         task: str = "figure8") -> list[str]:
    return ["host", "--bus", bus, "--pose", pose, "--arm", "baseline", "--task", task, *extra]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["host", "--bus", "virtual:x"], "missing --pose, --arm, --task"),
        (host("--arm", "nosuch_arm"), "nosuch_arm"),
        (host("--task", "nosuch_task"), "task 'nosuch_task'"),
        (host("--rate-hz", "2000"), "--rate-hz 2000"),
        (host(bus="warp:drive"), "unknown python-can interface 'warp'"),
        (host(pose="tcp://127.0.0.1:5"), "expected udp://ADDRESS:PORT"),
        (host(pose="udp://8.8.8.8:5"), "loopback or a private network"),
        (["perf", "--iterations", "3"], "--iterations 3"),
        (host("--dbc", "/nonexistent/umarm.dbc"), "cannot read DBC"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv: list[str], needle: str, capsys, tmp_path) -> None:
    code = main([*argv, "--out", str(tmp_path / "run")] if argv[0] == "host" else argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert needle in err
    assert "Traceback" not in err and len(err.splitlines()) == 1


def test_bad_config_and_task_files(tmp_path, capsys) -> None:
    cfg = tmp_path / "host.toml"
    cfg.write_text("[supervision]\npolicy = 'panic'\n")
    assert main([*host("--config", str(cfg)), "--out", str(tmp_path / "r1")]) == 2
    assert (
        f"{cfg}: supervision.policy = 'panic', expected one of 'hold-others', 'go-safe'"
        in capsys.readouterr().err
    )
    cfg.write_text("[controller]\np_min_kpa = 300\np_max_kpa = 100\n")
    assert main([*host("--config", str(cfg)), "--out", str(tmp_path / "r2")]) == 2
    assert "controller.p_max_kpa = 100" in capsys.readouterr().err
    task = tmp_path / "task.toml"
    task.write_text("[trajectory]\nkind = 'hold'\nduration_s = 'long'\n")
    assert main([*host(task=str(task)), "--out", str(tmp_path / "r3")]) == 2
    assert "trajectory.duration_s = 'long', expected a finite number" in capsys.readouterr().err


def test_perf_json(capsys) -> None:
    assert main(["perf", "--json", "--iterations", "40"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("controller_step_us_p50", "controller_step_us_p99", "model_eval_us_median"):
        assert out[key] > 0
    assert out["controller_step_us_p99"] >= out["controller_step_us_p50"]


def test_host_command_runs_a_task_on_the_bench(tmp_path, capsys) -> None:
    port = free_port()
    bench = NodeRig("cli-run", ARM, port)
    bench.start()
    try:
        code = main(
            [
                "host",
                "--bus",
                "virtual:cli-run",
                "--pose",
                f"udp://127.0.0.1:{port}",
                "--arm",
                "baseline",
                "--task",
                "whiteboard",
                "--rate-hz",
                "75",
                "--duration",
                "1.0",
                "--out",
                str(tmp_path / "run"),
            ]
        )
    finally:
        bench.close()
    # The bench thread shares the GIL and the machine: held off for longer than the host's 3-cycle rule
    # tolerates (1 cycle of margin, 13.3 ms at 75 Hz), it looks like lost nodes -- the machine, not the CLI.
    if bench.max_gap_s > 1.0 / 75.0:
        pytest.skip(f"real time not held: the bench thread was held off {bench.max_gap_s * 1e3:.1f} ms "
                    "(budget 13.3 ms at 75 Hz)")
    assert code == 0, capsys.readouterr().err
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["task"] == "whiteboard-writing" and s["exit_code"] == 0
    assert s["metrics"]["control_cycles"] >= 60
    assert {p.name for p in (tmp_path / "run").iterdir()} >= {
        "summary.json",
        "state.csv",
        "can_trace.asc",
        "run.rrd",
        "events.log",
    }


def test_listen_only_and_monitor_send_nothing(tmp_path, capsys) -> None:
    bench = NodeRig("cli-listen", ARM, free_port())
    bench.start()
    try:
        code = main(
            [
                "host",
                "--bus",
                "virtual:cli-listen",
                "--listen-only",
                "--duration",
                "0.5",
                "--out",
                str(tmp_path / "run"),
            ]
        )
        assert code == 0
        capsys.readouterr()
        assert (
            main(["monitor", "--bus", "virtual:cli-listen", "--duration", "0.6", "--refresh-s", "0.25"]) == 0
        )
        table = capsys.readouterr().out
    finally:
        bench.close()
    assert bench.frames_from_host == []
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["listen_only"] and s["can"]["frames_tx"] == 0 and s["can"]["frames_rx"] > 0
    assert all(n["state"] == "PRE_OPERATIONAL" for n in s["nodes"])  # nobody started them
    assert "VALVE_24 PRE_OPERATIONAL" in table and "VALVE_01" in table
