"""Where the points run: one interface (``Executor.run``), two engines.

- ``LocalExecutor``: worker processes on this machine (``concurrent.futures.ProcessPoolExecutor``,
  forkserver, spawn where there is none): every worker forked from a clean server process that has only
  imported the bench, nothing inherited from the parent's state (its threads, its open buses).
- ``DaskExecutor``: an existing Dask distributed scheduler (``--cluster tcp://host:8786``; dask-jobqueue
  puts the workers on Slurm/PBS nodes). Chosen over Ray for the install: dask + distributed are about
  2.5 MB of wheels (pure Python), Ray's wheel about 81 MB; both schedule Python callables on remote
  workers, which is all a campaign needs. Optional: ``pip install 'umarm[cluster]'``.

Both keep at most a few points per worker in flight, so results stream back as points finish (the
parent writes each row at once) and an interrupt loses only the points running. A worker process that
dies (a crash in native code) takes its in-flight points with it: they become error rows, a new pool
carries on with the rest.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol

from umarm_errors import UmarmError

Task = Callable[[Any], dict[str, Any]]
IN_FLIGHT_PER_WORKER = 2
# Imported once by the fork server; each worker forks from it instead of importing the bench (~2 s) anew.
PRELOAD = ["bench.campaign.point", "bench.hil_case", "bench.system", "bench.traces", "host.runlog.can_trace"]


class Executor(Protocol):
    workers: int
    where: str

    def run(self, fn: Task, items: Iterable[Any]) -> Iterator[tuple[Any, dict[str, Any] | BaseException]]:
        """Yield (item, fn(item)) as each finishes; an exception the engine raised in place of a result."""
        ...

    def close(self) -> None: ...


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


class LocalExecutor:
    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or default_workers()
        self.where = f"{self.workers} local worker process(es)"
        self._pool: Any = None

    def _new_pool(self) -> Any:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        if "forkserver" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)  # effective when the server starts (once per process)
        else:
            ctx = multiprocessing.get_context("spawn")
        return ProcessPoolExecutor(self.workers, mp_context=ctx)

    def run(self, fn: Task, items: Iterable[Any]) -> Iterator[tuple[Any, dict[str, Any] | BaseException]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        todo = iter(items)
        self._pool = self._new_pool()
        running: dict[Any, Any] = {}
        while True:
            while len(running) < self.workers * IN_FLIGHT_PER_WORKER:
                item = next(todo, None)
                if item is None:
                    break
                running[self._pool.submit(fn, item)] = item
            if not running:
                return
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                item = running.pop(fut)
                try:
                    yield item, fut.result()
                except BrokenProcessPool as exc:
                    broken = True
                    yield item, exc
            if broken:  # the pool is unusable: its other futures fail too; start a new one
                for fut, item in list(running.items()):
                    yield item, BrokenProcessPool("a worker process died while this point ran")
                    running.pop(fut)
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._new_pool()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor:
    def __init__(self, address: str, timeout_s: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise UmarmError(f"--cluster {address}: needs Dask distributed, the 'cluster' extra "
                             "(pip install 'umarm[cluster]')") from None
        from distributed.comm.addressing import parse_address, parse_host_port
        from distributed.comm.registry import get_backend

        try:  # before the Client: one built on a bad address hangs 20 s in its __del__ and prints a traceback
            scheme, loc = parse_address(address)
            get_backend(scheme)  # ValueError naming the known schemes
            if scheme in ("tcp", "tls", "ws", "wss", "ucx"):
                parse_host_port(loc)
        except (ValueError, TypeError) as exc:
            raise UmarmError(f"--cluster {address}: {exc}; expected a Dask scheduler address like "
                             "tcp://host:8786") from None
        try:
            self.client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            raise UmarmError(f"--cluster {address}: cannot connect to a Dask scheduler there "
                             f"({type(exc).__name__}: {exc}); expected an address like tcp://host:8786"
                             ) from None
        info = self.client.scheduler_info()
        self.workers = max(1, sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values()))
        self.where = f"Dask scheduler {address} ({self.workers} worker thread(s))"

    def run(self, fn: Task, items: Iterable[Any]) -> Iterator[tuple[Any, dict[str, Any] | BaseException]]:
        from distributed import as_completed

        todo = iter(items)
        running: dict[str, Any] = {}
        first = []
        for item in todo:
            fut = self.client.submit(fn, item, pure=False)
            running[fut.key] = item
            first.append(fut)
            if len(running) >= self.workers * IN_FLIGHT_PER_WORKER:
                break
        if not first:
            return
        pending = as_completed(first, loop=self.client.loop)
        for fut in pending:
            item = running.pop(fut.key)
            try:
                yield item, fut.result()
            except Exception as exc:  # KilledWorker, a lost connection: the point's error row
                yield item, exc
            nxt = next(todo, None)
            if nxt is not None:
                new = self.client.submit(fn, nxt, pure=False)
                running[new.key] = nxt
                pending.add(new)

    def close(self) -> None:
        self.client.close()


def make_executor(workers: int | None = None, cluster: str | None = None) -> Executor:
    return DaskExecutor(cluster) if cluster else LocalExecutor(workers)
