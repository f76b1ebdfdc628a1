"""Host configuration (``--config FILE``, TOML): controller gains and limits, supervision, logging.

Every field has a default, so the file only lists what a bench or the real arm changes. Unknown fields
are errors (a misspelt safety setting must not silently fall back to its default).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from dbc.names import N_NODES, FaultFlag
from host.controller.config import ControllerConfig, parse_controller
from host.fields import Fields, read_toml
from host.realtime import RealtimeConfig
from host.residuals import POLICIES as RESIDUAL_POLICIES
from host.residuals import ResidualConfig
from host.supervision import POLICIES, SupervisionConfig


@dataclass(frozen=True)
class LoggingConfig:
    trace_format: str = "asc"  # asc | blf
    rrd: bool = True
    rrd_every: int = 5


@dataclass(frozen=True)
class HostConfig:
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    supervision: SupervisionConfig = field(default_factory=SupervisionConfig)
    residuals: ResidualConfig = field(default_factory=ResidualConfig)  # model-based fault detection
    pose_timeout_s: float = 0.25
    startup_pose_timeout_s: float = 5.0
    # Wake this long before each deadline and yield to the loop until it (real time only; host.scheduler):
    # a bare loop timer wakes ~0.6 ms late because epoll counts in whole milliseconds.
    spin_s: float = 0.001
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)  # process measures (host.realtime)
    source: str = "(defaults)"


def load_host_config(path: str | Path | None) -> HostConfig:
    if path is None:
        return HostConfig()
    return parse_host_config(read_toml(path, "host config"), str(path))


def _stop_flags(s: Fields, default: tuple[str, ...]) -> tuple[str, ...]:
    """[supervision] stop_on_flags: fault flag names of the DBC's value table (an empty array: none)."""
    raw = s.table.get("stop_on_flags", list(default))
    names = [f.name for f in FaultFlag]
    if not isinstance(raw, list) or not all(isinstance(v, str) and v in names for v in raw):
        raise s.fail("stop_on_flags", raw, f"an array of fault flag names from {', '.join(names)}")
    return tuple(raw)


def parse_host_config(table: dict, source: str) -> HostConfig:
    top = Fields(table, source)
    top.reject_unknown(["controller", "supervision", "residuals", "pose", "timing", "logging", "realtime"])
    ctl = parse_controller(top.sub("controller"))
    s = top.sub("supervision")
    if s.has("max_e2e_errors"):  # was a host setting; the protocol's now, so every receiver uses one number
        raise s.fail("max_e2e_errors", s.table["max_e2e_errors"],
                     "no such field: the limit is the DBC's E2EMaxCrcErrorsPerNode attribute (dbc/umarm.dbc)")
    s.reject_unknown(["nodes", "lost_after_cycles", "policy", "startup_timeout_s",
                      "node_vent_s", "stop_ramp_s", "bus_fault_fraction", "tx_fail_after_cycles",
                      "stop_on_flags"])
    d = SupervisionConfig()
    nodes_raw = s.table.get("nodes", "all")
    if nodes_raw == "all":
        nodes = d.nodes
    else:
        if (
            not isinstance(nodes_raw, list)
            or not nodes_raw
            or not all(
                isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= N_NODES for n in nodes_raw
            )
        ):
            raise s.fail("nodes", nodes_raw, f'"all" or a non-empty array of node numbers 1..{N_NODES}')
        if len(set(nodes_raw)) != len(nodes_raw):
            raise s.fail("nodes", nodes_raw, "node numbers without duplicates")
        nodes = tuple(sorted(nodes_raw))
    sup = SupervisionConfig(
        nodes=nodes,
        lost_after_cycles=s.integer("lost_after_cycles", d.lost_after_cycles, lo=1, hi=1000),
        policy=s.string("policy", d.policy, choices=POLICIES),
        startup_timeout_s=s.number("startup_timeout_s", d.startup_timeout_s, lo=0.0, lo_open=True),
        node_vent_s=s.number("node_vent_s", d.node_vent_s, lo=0.0, hi=10.0),
        stop_ramp_s=s.number("stop_ramp_s", d.stop_ramp_s, lo=0.0, hi=10.0),
        bus_fault_fraction=s.number("bus_fault_fraction", d.bus_fault_fraction, lo=0.0, hi=1.0),
        tx_fail_after_cycles=s.integer("tx_fail_after_cycles", d.tx_fail_after_cycles, lo=1, hi=1000),
        stop_on_flags=_stop_flags(s, d.stop_on_flags),
    )
    res = parse_residuals(top.sub("residuals"))
    pose = top.sub("pose")
    pose.reject_unknown(["timeout_s", "startup_timeout_s"])
    timing = top.sub("timing")
    timing.reject_unknown(["spin_s"])
    lg = top.sub("logging")
    lg.reject_unknown(["trace_format", "rrd", "rrd_every"])
    dl = LoggingConfig()
    return HostConfig(
        controller=ctl,
        supervision=sup,
        residuals=res,
        pose_timeout_s=pose.number("timeout_s", HostConfig.pose_timeout_s, lo=0.0, lo_open=True),
        startup_pose_timeout_s=pose.number(
            "startup_timeout_s", HostConfig.startup_pose_timeout_s, lo=0.0, lo_open=True
        ),
        spin_s=timing.number("spin_s", HostConfig.spin_s, lo=0.0, hi=0.005),
        logging=LoggingConfig(
            trace_format=lg.string("trace_format", dl.trace_format, choices=["asc", "blf"]),
            rrd=lg.boolean("rrd", dl.rrd),
            rrd_every=lg.integer("rrd_every", dl.rrd_every, lo=1),
        ),
        realtime=parse_realtime(top.sub("realtime")),
        source=source,
    )


def parse_residuals(f: Fields) -> ResidualConfig:
    """``[residuals]``: the model-based fault detection (host.residuals). On by default: switching it off
    is a choice the file must make."""
    f.reject_unknown(["enabled", "policy", "filter_s", "allowance_kpa", "decision_kpa_s", "onset_s"])
    d = ResidualConfig()
    return ResidualConfig(
        enabled=f.boolean("enabled", d.enabled),
        policy=f.string("policy", d.policy, choices=RESIDUAL_POLICIES),
        filter_s=f.number("filter_s", d.filter_s, lo=0.0, hi=1.0),
        allowance_kpa=f.number("allowance_kpa", d.allowance_kpa, lo=0.0, hi=400.0, lo_open=True),
        decision_kpa_s=f.number("decision_kpa_s", d.decision_kpa_s, lo=0.0, hi=100.0, lo_open=True),
        onset_s=f.number("onset_s", d.onset_s, lo=0.0, hi=2.0, lo_open=True),
    )


MAX_CPU = 4095  # the kernel's largest CONFIG_NR_CPUS; whether the CPU exists is checked at start-up


def parse_realtime(f: Fields) -> RealtimeConfig:
    """``[realtime]``: the process measures of host.realtime. A priority outside SCHED_FIFO's 1..99 is an
    error here; a CPU this machine does not have is only known where the host runs, so that is a warning
    at start-up (the same file may serve several PCs)."""
    f.reject_unknown(["gc_freeze", "gc_collect_in_slack", "mlockall", "sched_fifo_priority", "cpu_affinity",
                      "worst_cycles"])
    d = RealtimeConfig()
    cpus = f.table.get("cpu_affinity", list(d.cpu_affinity))
    if (not isinstance(cpus, list)
            or not all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= MAX_CPU for c in cpus)):
        raise f.fail("cpu_affinity", cpus,
                     f"an array of CPU numbers 0..{MAX_CPU} (empty: keep the inherited set)")
    if len(set(cpus)) != len(cpus):
        raise f.fail("cpu_affinity", cpus, "CPU numbers without duplicates")
    prio = f.integer("sched_fifo_priority", d.sched_fifo_priority, lo=0, hi=99)
    return RealtimeConfig(
        gc_freeze=f.boolean("gc_freeze", d.gc_freeze),
        gc_collect_in_slack=f.boolean("gc_collect_in_slack", d.gc_collect_in_slack),
        mlockall=f.boolean("mlockall", d.mlockall),
        sched_fifo_priority=prio,
        cpu_affinity=tuple(sorted(cpus)),
        worst_cycles=f.integer("worst_cycles", d.worst_cycles, lo=0, hi=1000),
    )
