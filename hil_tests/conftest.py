"""HIL harness fixtures: a private user + network namespace for the cross-process transports.

The repository root goes on sys.path so ``hil_tests.*`` helpers import the same way here as in the
subprocesses started inside the namespace (``PYTHONPATH`` is set there by ``hil_tests.netns``).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

_REPO = str(Path(__file__).resolve().parents[1])
if _REPO not in sys.path:
    sys.path.insert(0, _REPO)

from hil_tests.netns import NetnsUnavailableError, PrivateNetwork, unavailable_reason  # noqa: E402
from hil_tests.transport import Transport, describe, pick_transport  # noqa: E402

BULKY = ("*.asc", "*.rrd", "*.csv")


def _terminate(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def pytest_sessionstart(session: pytest.Session) -> None:
    """SIGTERM (and SIGINT, which a shell's background job starts ignored) end the session like Ctrl-C,
    so the fixtures' cleanup runs: host, bench and namespace holder are ended by their pids, not
    orphaned."""
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, _terminate)


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """The virtual-time cases' speed, when the session ran any."""
    from hil_tests.lockstep import TALLY

    if TALLY.cases and TALLY.wall_s > 0:
        terminalreporter.write_line(TALLY.line())


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Iterator[None]:
    """Remember each phase's outcome on the test item, so fixtures can tell a failed test at teardown."""
    rep = yield
    setattr(item, f"rep_{rep.when}", rep)
    return rep


@pytest.fixture
def hil_run_dir(request: pytest.FixtureRequest) -> Iterator[Path]:
    """A run folder under runs/hil/ (or $UMARM_HIL_RUNS) named after the test.

    Kept whole when the test fails or XFAILs (and named in the report); after a pass the traces,
    recordings and state logs are deleted and metrics.json, summaries and logs stay for ``umarm compare``.
    """
    base = Path(os.environ.get("UMARM_HIL_RUNS", Path(_REPO) / "runs" / "hil"))
    run_dir = base / f"{request.node.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True, exist_ok=True)
    yield run_dir
    rep = getattr(request.node, "rep_call", None)
    # Kept on a failure and on an XFAIL (a reported finding names the folder in its reason).
    if rep is not None and (rep.failed or hasattr(rep, "wasxfail")):
        print(f"\nHIL run folder kept: {run_dir}")
        request.node.user_properties.append(("hil_run_dir", str(run_dir)))
    elif not os.environ.get("UMARM_HIL_KEEP"):
        for pattern in BULKY:
            for p in run_dir.rglob(pattern):
                p.unlink()


@pytest.fixture
def private_net() -> Iterator[PrivateNetwork]:
    """A private network namespace (loopback with a multicast route); skips where none can be made."""
    reason = unavailable_reason()
    if reason:
        pytest.skip(f"no private network namespace: {reason}")
    try:
        with PrivateNetwork() as net:
            yield net
    except NetnsUnavailableError as exc:
        pytest.skip(f"no private network namespace: {exc}")


@pytest.fixture
def hil_transport(record_property: pytest.RecordProperty) -> Iterator[Transport]:
    """The real-time harness's cross-process bus, picked for this machine (``hil_tests.transport``):
    ``socketcan:vcan0`` where the kernel has SocketCAN, else udp_multicast in a private network
    namespace, else ``unix:``. Which one and why is printed (``-s``) and recorded in the report."""
    with pick_transport() as transport:
        print(f"\n{describe(transport)}")
        record_property("hil_transport", describe(transport))
        yield transport


def socketcan_reason(channel: str = "vcan0") -> str | None:
    """None if SocketCAN interface ``channel`` exists, else why the socketcan tests skip."""
    if not Path("/proc/net/can").exists() and not Path("/sys/module/can").exists():
        return "the kernel has no SocketCAN (CONFIG_CAN unset): vcan cannot be created here"
    if not Path(f"/sys/class/net/{channel}").exists():
        return f"SocketCAN interface {channel} does not exist (ip link add {channel} type vcan)"
    return None
