"""Run processes inside a private user + network namespace, so udp_multicast never leaves the machine.

Why: python-can's ``udp_multicast`` bus is the cross-process transport on kernels without SocketCAN,
but multicast on the default namespace could reach a real network. Inside ``unshare -rn`` the only
interface is a private loopback; we bring it up, enable multicast on it and route 239.0.0.0/8 to it
(``../shared/DESIGN.md``), and the buses use a 239.x group with ``hop_limit=0``.

Two ways in:

- ``run_in_netns(argv)``: one command in its own fresh namespace (``unshare -rn sh -c SETUP; exec``).
- ``PrivateNetwork()``: a namespace held open by a sleeping holder process; ``popen`` / ``run`` start
  any number of processes in it with ``nsenter -U -n -t HOLDER`` -- what two communicating processes
  (host and bench) need. ``python_call("module:function", ...)`` runs a Python function there in a
  subprocess and returns its JSON result.

``unavailable_reason()`` says why namespaces cannot be used here (no unshare/nsenter/ip, or user
namespaces disabled) so tests skip with that reason instead of failing. Only the holder process this
module started is ever killed, by its pid.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 239.0.0.0/8 dev lo"
GROUP = "239.74.163.2"  # administratively scoped group, only ever routed to the private loopback
HOP_LIMIT = 0
REPO = Path(__file__).resolve().parents[1]
CALL = Path(__file__).resolve().with_name("netns_call.py")


class NetnsUnavailableError(RuntimeError):
    """This machine cannot create a private network namespace (the message says why)."""


@lru_cache(maxsize=1)
def unavailable_reason() -> str | None:
    """None when private namespaces work here, else a one-line reason (used as the pytest skip reason)."""
    for tool in ("unshare", "nsenter", "ip"):
        if shutil.which(tool) is None:
            return f"{tool!r} not found on PATH; private network namespaces need util-linux and iproute2"
    try:
        res = subprocess.run(["unshare", "-rn", "sh", "-c", f"{SETUP} && ip -o link"], capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unshare -rn failed to run: {exc}"
    if res.returncode != 0:
        return f"unshare -rn not permitted here (user namespaces disabled?): {res.stderr.strip()[:200]}"
    links = [line.split(":")[1].strip() for line in res.stdout.splitlines() if ":" in line]
    if links != ["lo"]:
        return f"private namespace unexpectedly has interfaces {links}; refusing to send multicast there"
    return None


def run_in_netns(argv: Sequence[str], timeout: float = 60.0, **kwargs: Any) -> subprocess.CompletedProcess:
    """Run ``argv`` in a fresh private namespace with the multicast loopback set up; wait for it."""
    reason = unavailable_reason()
    if reason:
        raise NetnsUnavailableError(reason)
    cmd = ["unshare", "-rn", "sh", "-c", f'{SETUP} && exec "$@"', "sh", *argv]
    kwargs.setdefault("capture_output", True)
    kwargs.setdefault("text", True)
    return subprocess.run(cmd, timeout=timeout, check=False, **kwargs)


def default_sigint() -> None:
    """Runs in the child before exec: SIGINT back to its default action.

    Why: a non-interactive shell starts background jobs (``pytest ... &``, nohup) with SIGINT ignored,
    and an ignored signal stays ignored across exec -- Python then installs no KeyboardInterrupt
    handler, so the bench would never end on the harness's SIGINT (nor write its report)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def child_env() -> dict[str, str]:
    """This environment with the repository on PYTHONPATH (``python -m hil_tests...`` in a child)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH", "")]))
    return env


class PrivateNetwork:
    """A private user + network namespace that stays up while the context is open."""

    def __init__(self, ready_timeout_s: float = 10.0) -> None:
        self.ready_timeout_s = ready_timeout_s
        self._holder: subprocess.Popen | None = None
        self._children: list[subprocess.Popen] = []

    def __enter__(self) -> PrivateNetwork:
        reason = unavailable_reason()
        if reason:
            raise NetnsUnavailableError(reason)
        self._holder = subprocess.Popen(
            ["unshare", "-rn", "sh", "-c", f"{SETUP} && echo ready && exec sleep 86400"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self._holder.stdout.readline() if self._holder.stdout else ""
        if line.strip() != "ready":
            err = self._holder.stderr.read() if self._holder.stderr else ""
            self.close()
            raise NetnsUnavailableError(f"could not set up the private namespace: {err.strip()[:200]}")
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def pid(self) -> int:
        if self._holder is None:
            raise NetnsUnavailableError("the private network is not open")
        return self._holder.pid

    def command(self, argv: Sequence[str]) -> list[str]:
        """``argv`` prefixed so that it runs inside this namespace."""
        return ["nsenter", "--preserve-credentials", "-U", "-n", "-t", str(self.pid), *argv]

    def popen(self, argv: Sequence[str], **kwargs: Any) -> subprocess.Popen:
        """Start ``argv`` in the namespace (PYTHONPATH gets the repository, so ``python -m`` works)."""
        kwargs.setdefault("env", child_env())
        kwargs.setdefault("preexec_fn", default_sigint)
        proc = subprocess.Popen(self.command(argv), **kwargs)
        self._children.append(proc)
        return proc

    def run(self, argv: Sequence[str], timeout: float = 60.0, **kwargs: Any) -> subprocess.CompletedProcess:
        kwargs.setdefault("capture_output", True)
        kwargs.setdefault("text", True)
        kwargs.setdefault("env", child_env())
        return subprocess.run(self.command(argv), timeout=timeout, check=False, **kwargs)

    def python_call(self, target: str, *args: Any, timeout: float = 60.0) -> Any:
        """Run ``module:function(*args)`` in a Python subprocess in the namespace; its JSON result."""
        return _call_result(self.run([sys.executable, str(CALL), target, json.dumps(list(args))],
                                     timeout=timeout), target)

    def python_popen(self, target: str, *args: Any, **kwargs: Any) -> subprocess.Popen:
        """As ``python_call`` but not waited for; read the result with ``call_result(proc)``."""
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.PIPE)
        kwargs.setdefault("text", True)
        return self.popen([sys.executable, str(CALL), target, json.dumps(list(args))], **kwargs)

    def close(self) -> None:
        end_processes(self._children)
        if self._holder is not None:
            if self._holder.poll() is None:
                self._holder.kill()
            self._holder.wait(timeout=5)
            for stream in (self._holder.stdout, self._holder.stderr):
                if stream:
                    stream.close()
            self._holder = None


def end_processes(procs: list[subprocess.Popen]) -> None:
    """Kill those of ``procs`` (started by this harness, by their pid) still running; empty the list."""
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    procs.clear()


def call_result(proc: subprocess.Popen, timeout: float = 60.0, target: str = "") -> Any:
    """Wait for a ``python_popen`` process; its JSON result (RuntimeError with its stderr if it failed)."""
    out, err = proc.communicate(timeout=timeout)
    return _call_result(subprocess.CompletedProcess(proc.args, proc.returncode, out, err), target)


def _call_result(res: subprocess.CompletedProcess, target: str) -> Any:
    if res.returncode != 0:
        raise RuntimeError(f"{target} in the private namespace exited {res.returncode}: "
                           f"{(res.stderr or '').strip()[-2000:]}")
    lines = [ln for ln in (res.stdout or "").splitlines() if ln.startswith("RESULT ")]
    if not lines:
        raise RuntimeError(f"{target} printed no RESULT line; stdout: {(res.stdout or '')[-500:]}")
    return json.loads(lines[-1].removeprefix("RESULT "))
