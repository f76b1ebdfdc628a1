"""Real-time measures for the host process and the per-cycle attribution of its slow cycles.

Why this exists: a Python host on a real PC stalls now and then -- the cyclic garbage collector runs
when an allocation crosses its threshold, wherever in the cycle that is; a page touched for the first
time (or swapped out) faults; another runnable task takes the core. On the bench the host once stalled
47 ms in 41 s. The standard practice, each switched by ``[realtime]`` of the host config:

* ``gc_freeze``: after start-up, ``gc.collect()`` then ``gc.freeze()`` -- the hundreds of thousands of
  long-lived objects of numpy, scipy, numba, cantools and the model move to the permanent generation,
  which no later collection traverses, so a full collection costs what the run itself allocated;
* ``gc_collect_in_slack``: the automatic collector is disabled during the control loop and the same
  generational policy (``gc.get_threshold``) is run by hand after the cycle's frames are sent and its
  logs written, when the time left before the next deadline allows it (:class:`SlackCollector`);
* ``mlockall``: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` through libc, so no page of the process is
  evicted and later allocations are faulted in at once (needs CAP_IPC_LOCK or RLIMIT_MEMLOCK above
  the process size: ``LimitMEMLOCK=infinity``);
* ``sched_fifo_priority``: SCHED_FIFO for the loop's thread, so no normal task pre-empts it (needs
  CAP_SYS_NICE or ``LimitRTPRIO``);
* ``cpu_affinity``: the loop's thread on the listed CPUs (with ``isolcpus``/``CPUAffinity=`` of the
  other services a core of its own).

A measure the OS refuses is not fatal: the host says so on stderr (one line per measure), runs
without it, and ``summary.json`` ``realtime`` records what was requested and what was applied.

:class:`CycleProbe` attributes each cycle: garbage collections inside the compute window (wake-up to
send; ``gc.callbacks`` start/stop), minor and major page faults and involuntary context switches
(``getrusage`` deltas, during the compute window and during the wait before it) and the wake-up
lateness, and keeps the worst cycles by compute time as a table. It costs two ``getrusage`` calls and
two clock reads per cycle (a few microseconds; ``benchmarks/host_jitter.py`` measures it).

Nothing here decides timing: the probe only records, the slack collector only runs when the cycle's
work is done. Only ``umarm host`` (the real-time entry, ``HostApp(realtime=True)``) uses it; the bench's
virtual-time runs do not.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import heapq
import os
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

MCL_CURRENT, MCL_FUTURE = 1, 2
# A collection runs in the slack only when at least this much time is left before the next wake-up:
# the young generations take 0.1-1 ms with the start-up frozen (benchmarks/host_jitter.py: slack_gc).
SLACK_MARGIN_S = 0.002
# With no slack for this many thresholds' worth of allocations, collect anyway (still after the send):
# an overloaded host must not grow without bound.
FORCE_FACTOR = 20
# A cycle whose compute window exceeds the thread's CPU time by more than this did not run for part of
# it (pre-empted, or the hypervisor took the CPU): counted as "off_cpu". Above clock-read noise.
OFF_CPU_NS = 200_000


@dataclass(frozen=True)
class RealtimeConfig:
    """``[realtime]`` of the host config. The defaults are the measures that helped here and are safe on
    any machine and any user (docs/deploy.md "Real-time settings"); the OS-level ones need rights the
    systemd unit grants, so they are off unless the config asks."""

    gc_freeze: bool = True
    gc_collect_in_slack: bool = True
    mlockall: bool = False
    sched_fifo_priority: int = 0  # 1..99: SCHED_FIFO at that priority; 0: keep the inherited policy
    cpu_affinity: tuple[int, ...] = ()  # CPU numbers; empty: keep the inherited set
    worst_cycles: int = 10  # rows of summary.json realtime.worst_cycles


def _warn(text: str) -> str:
    print(f"umarm host: realtime: {text}", file=sys.stderr, flush=True)
    return text


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


def _status_kb(field: str) -> int | None:
    """A ``/proc/self/status`` figure in kB (VmLck, VmSize), None where there is no procfs."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _limit(lim: int) -> str:
    return "unlimited" if lim == resource.RLIM_INFINITY else str(lim)


class ProcessMeasures:
    """The OS-level measures (mlockall, SCHED_FIFO, affinity) and the start-up freeze, applied to the
    calling thread (the event loop's) and undone by :meth:`restore` (an in-process caller, e.g. a test,
    gets its process back). ``record`` is what goes to summary.json."""

    def __init__(self, cfg: RealtimeConfig) -> None:
        self.cfg = cfg
        self.warnings: list[str] = []
        self.applied: dict[str, Any] = {}
        self._locked = False
        self._froze = False
        self._old_sched: tuple[int, int] | None = None
        self._old_affinity: set[int] | None = None

    def apply(self) -> None:
        cfg = self.cfg
        if cfg.gc_freeze:
            gc.collect()  # the start-up's garbage goes; what survives is frozen
            gc.freeze()
            self._froze = True
        self.applied["gc_freeze"] = cfg.gc_freeze
        self.applied["frozen_objects"] = gc.get_freeze_count()
        self.applied["gc_collect_in_slack"] = cfg.gc_collect_in_slack
        self.applied["mlockall"] = self._mlockall() if cfg.mlockall else False
        self.applied["scheduler"] = self._sched_fifo() if cfg.sched_fifo_priority else _policy_name()
        self.applied["cpu_affinity"] = self._affinity() if cfg.cpu_affinity else _affinity_now()

    def _mlockall(self) -> bool:
        soft, hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
        if soft != hard:  # the soft limit may be raised to the hard one without privileges
            with contextlib.suppress(ValueError, OSError):
                resource.setrlimit(resource.RLIMIT_MEMLOCK, (hard, hard))
        try:
            libc = _libc()
            rc = libc.mlockall(MCL_CURRENT | MCL_FUTURE)
            err = ctypes.get_errno()
        except (OSError, AttributeError) as exc:
            self.warnings.append(_warn(f"mlockall = true not applied: no mlockall in libc ({exc}); "
                                       "memory not locked"))
            return False
        if rc != 0:
            soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
            mapped = _status_kb("VmSize")  # MCL_CURRENT locks every mapping, not only what is resident
            self.warnings.append(_warn(
                f"mlockall = true not applied: {os.strerror(err)} (RLIMIT_MEMLOCK {_limit(soft)} bytes, "
                f"mapped {mapped} kB; needs CAP_IPC_LOCK or LimitMEMLOCK=infinity); memory not locked"))
            return False
        self._locked = True
        self.applied["locked_kb"] = _status_kb("VmLck")
        return True

    def _sched_fifo(self) -> str:
        prio = self.cfg.sched_fifo_priority
        try:
            self._old_sched = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        except (PermissionError, OSError) as exc:
            soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
            self._old_sched = None
            self.warnings.append(_warn(
                f"sched_fifo_priority = {prio} not applied: {exc.strerror or exc} (RLIMIT_RTPRIO "
                f"{_limit(soft)}; needs CAP_SYS_NICE or LimitRTPRIO={prio}); running {_policy_name()}"))
        return _policy_name()

    def _affinity(self) -> list[int]:
        want = set(self.cfg.cpu_affinity)
        have = os.sched_getaffinity(0)
        if not want <= have:
            self.warnings.append(_warn(
                f"cpu_affinity = {sorted(want)} not applied: CPU(s) {sorted(want - have)} not available "
                f"to this process (it may run on {sorted(have)}); affinity unchanged"))
            return sorted(have)
        try:
            os.sched_setaffinity(0, want)
            self._old_affinity = have
        except OSError as exc:
            self.warnings.append(_warn(f"cpu_affinity = {sorted(want)} not applied: "
                                       f"{exc.strerror or exc}; affinity unchanged"))
        return _affinity_now()

    def record(self) -> dict[str, Any]:
        return {"requested": {**asdict(self.cfg), "cpu_affinity": list(self.cfg.cpu_affinity)},
                "applied": dict(self.applied), "warnings": list(self.warnings)}

    def restore(self) -> None:
        """Undo what :meth:`apply` did (best effort: a process about to exit does not care)."""
        if self._froze:
            gc.unfreeze()
            self._froze = False
        if self._locked:
            _libc().munlockall()
            self._locked = False
        if self._old_sched is not None:
            policy, prio = self._old_sched
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, policy, os.sched_param(prio))
            self._old_sched = None
        if self._old_affinity is not None:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, self._old_affinity)
            self._old_affinity = None


def _policy_name() -> str:
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    policy = os.sched_getscheduler(0)
    name = names.get(policy, f"policy {policy}")
    prio = os.sched_getparam(0).sched_priority
    return f"{name} {prio}" if policy in (os.SCHED_FIFO, os.SCHED_RR) else name


def _affinity_now() -> list[int]:
    return sorted(os.sched_getaffinity(0))


class SlackCollector:
    """The cyclic collector's own policy, run at a point of the cycle where a pause costs nothing.

    Why not just ``gc.disable()``: reference cycles (asyncio futures, exceptions with tracebacks, numpy
    views in closures) would then pile up for the whole run. CPython starts a young collection when the
    net allocations exceed ``threshold[0]`` and an older generation when its own count exceeds its
    threshold; :meth:`after_cycle` does exactly that, once per cycle, after the send, and only when at
    least ``SLACK_MARGIN_S`` is left before the next wake-up -- unless it was put off so long
    (``FORCE_FACTOR`` thresholds) that memory must win."""

    def __init__(self) -> None:
        self.collections = [0, 0, 0]
        self.deferred = 0
        self.forced = 0
        self.max_ns = 0
        self.total_ns = 0
        self._was_enabled: bool | None = None

    def start(self) -> None:
        self._was_enabled = gc.isenabled()
        gc.disable()

    def stop(self) -> None:
        if self._was_enabled:
            gc.enable()
        self._was_enabled = None

    def after_cycle(self, slack_s: float) -> int | None:
        """Collect if the policy calls for it and ``slack_s`` allows; the generation collected or None."""
        counts, thresholds = gc.get_count(), gc.get_threshold()
        if counts[0] <= thresholds[0]:
            return None
        if slack_s < SLACK_MARGIN_S:
            if counts[0] <= FORCE_FACTOR * thresholds[0]:
                self.deferred += 1
                return None
            self.forced += 1
        gen = next(g for g in (2, 1, 0) if g == 0 or counts[g] > thresholds[g])
        t0 = time.perf_counter_ns()
        gc.collect(gen)
        dt = time.perf_counter_ns() - t0
        self.collections[gen] += 1
        self.max_ns = max(self.max_ns, dt)
        self.total_ns += dt
        return gen

    def summary(self) -> dict[str, Any]:
        n = sum(self.collections)
        return {"collections_by_generation": list(self.collections), "deferred_cycles": self.deferred,
                "forced": self.forced, "max_ms": round(self.max_ns / 1e6, 3),
                "mean_ms": round(self.total_ns / n / 1e6, 3) if n else None}


def _rusage() -> tuple[int, int, int]:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_minflt, r.ru_majflt, r.ru_nivcsw


class CycleProbe:
    """Per cycle: collections, page faults and involuntary switches inside the compute window, the
    thread's CPU time in it (compute minus CPU is time the loop's thread did not run: pre-empted, or the
    hypervisor's steal on a VM), switches in the wait before it, and the lateness; the ``worst_n``
    slowest cycles as a table, and over every cycle how many had each kind of disturbance (the
    attribution counts).

    Page faults and switches are process-wide (RUSAGE_SELF): one in another thread of the host (rerun's
    writer) counts too. ``clock``: ns, for the collector's own pause only."""

    def __init__(self, worst_n: int = 10, clock: Callable[[], int] = time.perf_counter_ns) -> None:
        self.worst_n = worst_n
        self._clock = clock
        self._gc_t0 = 0
        self.reset()
        gc.callbacks.append(self._on_gc)

    def reset(self) -> None:
        self.cycles = 0
        self.with_gc = self.with_minflt = self.with_majflt = self.with_nivcsw = self.wait_nivcsw = 0
        self.with_off_cpu = 0
        self.gc_in_compute = 0
        self.gc_in_compute_ns = self.gc_in_compute_max_ns = 0
        self.gc_outside = 0
        self.gc_outside_ns = 0
        self.minflt = self.majflt = self.nivcsw = 0
        self._worst: list[tuple[int, int, dict[str, Any]]] = []  # min-heap on compute ns
        self._in_cycle = False
        self._cycle = self._lateness_ns = self._gc_ns = self._gc_count = 0
        self._gc_gen = -1
        self._ru_wake = self._ru_done = _rusage()
        self._cpu_wake = 0

    def close(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        now = self._clock()
        if phase == "start":
            self._gc_t0 = now
        elif self._in_cycle:
            self._gc_ns += now - self._gc_t0
            self._gc_count += 1
            self._gc_gen = max(self._gc_gen, int(info.get("generation", 0)))
        else:
            self.gc_outside += 1
            self.gc_outside_ns += now - self._gc_t0

    def woke(self, cycle: int, lateness_ns: int) -> None:
        self._ru_wake = _rusage()
        self._cpu_wake = time.thread_time_ns()
        self._in_cycle = True
        self._cycle, self._lateness_ns = cycle, lateness_ns
        self._gc_ns = self._gc_count = 0
        self._gc_gen = -1

    def done(self, compute_ns: int) -> None:
        if not self._in_cycle:
            return
        cpu_ns = time.thread_time_ns() - self._cpu_wake
        ru = _rusage()
        self._in_cycle = False
        w, prev = self._ru_wake, self._ru_done
        self._ru_done = ru
        minflt, majflt, nivcsw = ru[0] - w[0], ru[1] - w[1], ru[2] - w[2]
        wait_nivcsw = w[2] - prev[2]
        self.cycles += 1
        if self._gc_count:
            self.with_gc += 1
            self.gc_in_compute += self._gc_count
            self.gc_in_compute_ns += self._gc_ns
            self.gc_in_compute_max_ns = max(self.gc_in_compute_max_ns, self._gc_ns)
        if minflt:
            self.with_minflt += 1
            self.minflt += minflt
        if majflt:
            self.with_majflt += 1
            self.majflt += majflt
        if nivcsw:
            self.with_nivcsw += 1
            self.nivcsw += nivcsw
        if wait_nivcsw:
            self.wait_nivcsw += 1
        off_cpu_ns = compute_ns - cpu_ns
        if off_cpu_ns > OFF_CPU_NS:
            self.with_off_cpu += 1
        worst = self._worst
        if len(worst) < self.worst_n or (worst and compute_ns > worst[0][0]):
            row = {"cycle": self._cycle, "compute_us": round(compute_ns / 1e3, 1),
                   "cpu_us": round(cpu_ns / 1e3, 1), "lateness_us": round(self._lateness_ns / 1e3, 1),
                   "gc_ms": round(self._gc_ns / 1e6, 3),
                   "gc_generation": self._gc_gen if self._gc_count else None, "minflt": minflt,
                   "majflt": majflt, "nivcsw": nivcsw, "wait_nivcsw": wait_nivcsw}
            item = (compute_ns, self.cycles, row)  # the count: a unique tie-break
            if len(worst) < self.worst_n:
                heapq.heappush(worst, item)
            else:
                heapq.heapreplace(worst, item)

    def worst(self) -> list[dict[str, Any]]:
        return [row for _, _, row in sorted(self._worst, key=lambda it: (-it[0], it[2]["cycle"]))]

    def summary(self) -> dict[str, Any]:
        return {
            "cycles": self.cycles,
            "cycles_with": {"gc": self.with_gc, "minflt": self.with_minflt, "majflt": self.with_majflt,
                            "nivcsw": self.with_nivcsw, "nivcsw_while_waiting": self.wait_nivcsw,
                            "off_cpu": self.with_off_cpu},
            "off_cpu_threshold_us": OFF_CPU_NS / 1e3,
            "totals": {"gc_in_compute": self.gc_in_compute,
                       "gc_in_compute_ms": round(self.gc_in_compute_ns / 1e6, 3),
                       "gc_in_compute_max_ms": round(self.gc_in_compute_max_ns / 1e6, 3),
                       "gc_outside_compute": self.gc_outside,
                       "gc_outside_compute_ms": round(self.gc_outside_ns / 1e6, 3), "minflt": self.minflt,
                       "majflt": self.majflt, "nivcsw": self.nivcsw},
            "worst_cycles": self.worst(),
        }
