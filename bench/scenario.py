"""Scenario files: what the bench does to the arm and when (TOML, validated with clear errors).

Why a file and not code: a HIL regression scenario is data a safety reviewer reads; the bench and the
suite both load it, and every value is checked here so a typo fails at load with the file, the field,
the value and what was expected -- never half-way through a run.

Layout (see docs/bench.md for every fault type and parameter)::

    [scenario]
    name = "status loss on node 5"
    duration_s = 6.0          # optional: how long the bench runs (CLI --seconds overrides)
    seed = 1                  # every random fault draws from a generator seeded from this

    [bus]                     # optional
    bitrate = 1000000
    stuffing = "worst"        # "worst" (the budget's bound) or "actual" (real stuffed length)

    [plant]                   # optional: the emulated arm built to tolerance (plant.mismatch)
    preset = "realistic"      # "nominal" or "realistic"; any tolerance may be overridden
    seed = 3                  # default: [scenario] seed

    [[faults]]
    type = "frame_loss"
    start_s = 2.0
    duration_s = 1.0          # optional: absent = until the end of the run
    messages = ["NODE_STATUS_05"]   # glob patterns over DBC message names (CAN faults)
    nodes = [5]               # node numbers 1..24 (node faults; CAN faults: frames those nodes send)
    direction = "nodes_to_host"     # CAN faults: "both", "host_to_nodes" or "nodes_to_host"
    probability = 0.5         # the type's parameters

Pure parsing and validation; the only I/O is reading the one file.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.wire import STUFFING_MODES
from dbc.names import N_NODES
from plant.mismatch import PlantMismatch, parse_mismatch
from umarm_config import Fields, read_toml
from umarm_errors import ConfigError

DIRECTIONS = ("both", "host_to_nodes", "nodes_to_host")
REQUIRED = object()

CAN = "can"  # acts on frames in the wire model
NODE = "node"  # acts on the emulated node hardware/firmware through the bank hooks
MOCAP = "mocap"  # acts on the motion-capture frames before the emitter sends them
HOST = "host"  # acts on the simulated host platform (virtual time only, bench.cosim)


@dataclass(frozen=True)
class Param:
    """One fault parameter: its kind, default (REQUIRED if none) and the check with its description."""

    kind: type
    default: Any
    ok: Callable[[Any], bool]
    expected: str


def _prob(default: Any = 1.0) -> Param:
    return Param(float, default, lambda v: 0.0 <= v <= 1.0, "a probability 0..1")


def _nonneg(default: Any = REQUIRED, unit: str = "s") -> Param:
    return Param(float, default, lambda v: v >= 0.0, f"a finite number >= 0 ({unit})")


def _choice(default: str, *choices: str) -> Param:
    return Param(str, default, lambda v: v in choices, f"one of {', '.join(map(repr, choices))}")


@dataclass(frozen=True)
class FaultType:
    layer: str
    params: Mapping[str, Param]
    nodes: str = "optional"  # "required", "optional" or "none"
    one_node: bool = False
    node_count: int = 0  # exactly this many nodes (0: any number)
    help: str = ""


FAULT_TYPES: dict[str, FaultType] = {
    "latency": FaultType(CAN, {"latency_s": _nonneg(), "jitter_s": _nonneg(0.0)},
                         help="extra delay before a frame reaches the bus, + uniform jitter 0..jitter_s"),
    "frame_loss": FaultType(CAN, {"probability": _prob()}, help="each matching frame lost at random"),
    "burst_loss": FaultType(CAN, {"enter_probability": _prob(REQUIRED),
                                  "mean_burst_frames": Param(float, 8.0, lambda v: v >= 1.0,
                                                             "a number >= 1")},
                            help="Gilbert-Elliott: a burst starts with enter_probability per frame and "
                                 "loses a geometric number of frames (mean mean_burst_frames)"),
    "corrupt_crc": FaultType(CAN, {"probability": _prob(), "mode": _choice("crc", "crc", "bitflip")},
                             help="crc: re-encoded with a wrong crc value; bitflip: one payload bit flipped"),
    "corrupt_counter": FaultType(CAN, {"probability": _prob(), "mode": _choice("repeat", "repeat", "skip")},
                                 help="re-encoded with a repeated or skipped alive counter and a valid crc"),
    "node_dropout": FaultType(NODE, {}, nodes="required",
                              help="the node goes silent: sends and receives nothing, firmware runs on"),
    "node_reboot": FaultType(NODE, {}, nodes="required",
                             help="power cycle: off (silent, valve closed) for duration_s, then BOOT"),
    "babbling_node": FaultType(CAN, {"message": Param(str, "", lambda v: True, "a DBC message name"),
                                     "rate_hz": _nonneg(0.0, "Hz, 0 = back-to-back")},
                               nodes="required", one_node=True,
                               help="the node floods a high-priority message (default its NODE_EMCY)"),
    "bus_off": FaultType(NODE, {"error_frames": Param(int, 0, lambda v: 0 <= v <= 1000,
                                                      "an integer 0..1000")},
                         nodes="required",
                         help="the node's controller goes bus-off (after error_frames error frames on "
                              "the bus) and recovers when the fault ends"),
    "stuck_valve": FaultType(NODE, {}, nodes="required", help="the valve spool freezes where it is"),
    "sensor_bias": FaultType(NODE, {"bias_kpa": Param(float, REQUIRED, lambda v: abs(v) <= 1000.0,
                                                      "a number of kPa within +-1000")},
                             nodes="required", help="constant offset on the pressure sensor"),
    "sensor_drift": FaultType(NODE, {"rate_kpa_s": Param(float, REQUIRED, lambda v: abs(v) <= 1000.0,
                                                         "a number of kPa/s within +-1000")},
                              nodes="required", help="sensor offset growing at rate_kpa_s from start_s"),
    "leak": FaultType(NODE, {"conductance_l_s_bar": Param(float, REQUIRED, lambda v: 0.0 < v <= 1.0,
                                                          "a sonic conductance in (0, 1] dm^3/(s bar)")},
                      nodes="required",
                      help="the chamber leaks to atmosphere through an orifice of this conductance "
                           "(ISO 6358, b = 0.5): a cracked tube or a loose fitting"),
    "supply_drop": FaultType(NODE, {"supply_kpa": Param(float, REQUIRED, lambda v: 0.0 <= v <= 1000.0,
                                                        "a gauge pressure 0..1000 kPa")},
                             help="the supply pressure at the nodes' valves (default all nodes) falls to "
                                  "supply_kpa: a compressor or regulator failing, a kinked supply line"),
    "miswired": FaultType(NODE, {"mode": _choice("tubes", "tubes", "node_id")}, nodes="required",
                          node_count=2,
                          help="an assembly error commissioning must find. mode 'tubes': the two nodes' "
                               "tubes are swapped (each node's valve fills, and its sensor reads, the "
                               "other's muscle); mode 'node_id': the first node is set to the second's ID "
                               "(read at power-on: the first ID goes silent, the second answers twice)"),
    "sensor_dead": FaultType(NODE, {}, nodes="required",
                             help="the sensor output is stuck at its 0 kPa code (in range, so the firmware "
                                  "flags nothing): the regulator opens the valve fully on any target"),
    "sensor_inverted": FaultType(NODE, {}, nodes="required",
                                 help="the sensor reads minus the pressure (leads or ports swapped): the "
                                      "regulator fills while the reading falls, until its rail check trips"),
    "mocap_dropout": FaultType(MOCAP, {"probability": _prob()}, nodes="none",
                               help="motion-capture frames lost"),
    "mocap_latency": FaultType(MOCAP, {"latency_s": _nonneg(), "jitter_s": _nonneg(0.0)}, nodes="none",
                               help="motion-capture frames delivered later (uniform jitter 0..jitter_s)"),
    "host_tx_failure": FaultType(HOST, {"probability": _prob(),
                                        "mode": _choice("raise", "raise", "queue_full")}, nodes="none",
                                 help="virtual time: each frame the host sends from start_s for duration_s "
                                      "is refused with the probability (its bus send raises: raise = a "
                                      "CanOperationError, queue_full = the transmit queue full, ENOBUFS)"),
    "host_bus_off": FaultType(HOST, {}, nodes="none",
                              help="virtual time: the host's CAN controller is bus-off from start_s for "
                                   "duration_s: every send raises and nothing reaches the host"),
    "host_stall": FaultType(HOST, {}, nodes="none",
                            help="virtual time: the host is off its core from start_s for duration_s (frames "
                                 "wait in its buffers, its deadlines are met late)"),
}


@dataclass(frozen=True)
class FaultSpec:
    """One scheduled fault; ``index`` is its position in ``faults`` (messages name it as faults[index])."""

    index: int
    type: str
    start_s: float
    duration_s: float | None
    nodes: tuple[int, ...] = ()
    messages: tuple[str, ...] = ()
    direction: str = "both"
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def layer(self) -> str:
        return FAULT_TYPES[self.type].layer

    @property
    def end_s(self) -> float:
        return math.inf if self.duration_s is None else self.start_s + self.duration_s

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s

    @property
    def label(self) -> str:
        return f"faults[{self.index}] {self.type}"


@dataclass(frozen=True)
class Scenario:
    name: str
    faults: tuple[FaultSpec, ...] = ()
    duration_s: float | None = None
    seed: int = 0
    bitrate: float = 1_000_000.0
    stuffing: str = "worst"
    description: str = ""
    path: Path | None = None
    # [host]: the simulated host platform of a lock-step run (bench.cosim.HostTiming): its frames reach
    # the wire tx_delay_s +- tx_jitter_s after the cycle's deadline (the host's read-to-send time).
    host_tx_delay_s: float = 0.0008
    host_tx_jitter_s: float = 0.0002
    # [hil] and [expect]: the host side of a HIL test case and what must hold (bench.hil_case)
    hil: Mapping[str, Any] = field(default_factory=dict)
    expect: Mapping[str, Any] = field(default_factory=dict)
    # [plant]: the emulated arm built to tolerance (plant.mismatch); None = exactly the host's model
    plant: PlantMismatch | None = None


EMPTY = Scenario(name="no faults")
_TOP_KEYS = {"scenario", "bus", "host", "faults", "hil", "expect", "plant"}
_SCENARIO_KEYS = {"name", "description", "duration_s", "seed"}
_BUS_KEYS = {"bitrate", "stuffing"}
_HOST_KEYS = {"tx_delay_s", "tx_jitter_s"}
_COMMON_KEYS = {"type", "start_s", "duration_s", "nodes", "messages", "direction"}


class _Checker:
    """Builds ConfigErrors that all name the file and the field the same way (umarm_config's wording,
    "file: faults[0].start_s = -1.0: expected a start time >= 0 s")."""

    def __init__(self, source: str, message_names: tuple[str, ...]) -> None:
        self.source = source
        self.message_names = message_names
        self.fail = Fields({}, source, sep=": expected").fail

    def table(self, where: str, value: Any) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, value, "a table")
        return value

    def keys(self, where: str, table: Mapping[str, Any], allowed: set[str]) -> None:
        extra = sorted(set(table) - allowed)
        if extra:
            raise ConfigError(f"{self.source}: {where}: unknown key {extra[0]!r}; expected one of "
                              f"{', '.join(sorted(allowed))}")

    def number(self, where: str, value: Any, kind: type = float) -> float | int:
        """``value`` (found at ``where``) as a finite float or an integer, through Fields' own checks."""
        f = Fields({where: value}, self.source, sep=": expected")
        return f.integer(where) if kind is int else f.number(where)

    def param(self, where: str, value: Any, spec: Param) -> Any:
        if spec.kind is str:
            if not isinstance(value, str):
                raise self.fail(where, value, spec.expected)
            v: Any = value
        else:
            v = self.number(where, value, spec.kind)
        if not spec.ok(v):
            raise self.fail(where, value, spec.expected)
        return v

    def nodes(self, where: str, value: Any) -> tuple[int, ...]:
        if isinstance(value, int) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, list) or not value:
            raise self.fail(where, value, f"a non-empty list of node numbers 1..{N_NODES}")
        for nn in value:
            if isinstance(nn, bool) or not isinstance(nn, int) or not 1 <= nn <= N_NODES:
                raise self.fail(where, nn, f"a node number 1..{N_NODES}")
        if len(set(value)) != len(value):
            raise self.fail(where, value, "each node listed once")
        return tuple(value)

    def messages(self, where: str, value: Any) -> tuple[str, ...]:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise self.fail(where, value, "a non-empty list of DBC message names or glob patterns")
        for pattern in value:
            if not fnmatch.filter(self.message_names, pattern):
                raise self.fail(where, pattern, "a DBC message name or a glob pattern matching one "
                                                "(e.g. 'NODE_STATUS_05', 'HOST_TARGETS_*')")
        return tuple(value)


def parse_scenario(data: Mapping[str, Any], source: str = "<scenario>",
                   message_names: tuple[str, ...] | None = None) -> Scenario:
    """Validate a scenario already parsed from TOML; ``source`` names it in every error."""
    if message_names is None:
        from dbc.protocol import load_protocol

        message_names = tuple(m.name for m in load_protocol().messages)
    c = _Checker(source, message_names)
    c.keys("top level", data, _TOP_KEYS)
    head = c.table("[scenario]", data.get("scenario", {}))
    c.keys("[scenario]", head, _SCENARIO_KEYS)
    name = head.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise c.fail("scenario.name", name, "a non-empty string")
    description = head.get("description", "")
    if not isinstance(description, str):
        raise c.fail("scenario.description", description, "a string")
    duration = head.get("duration_s")
    if duration is not None:
        duration = c.number("scenario.duration_s", duration)
        if duration <= 0:
            raise c.fail("scenario.duration_s", duration, "a duration > 0 s")
    seed = c.number("scenario.seed", head.get("seed", 0), int)
    bus = c.table("[bus]", data.get("bus", {}))
    c.keys("[bus]", bus, _BUS_KEYS)
    bitrate = c.number("bus.bitrate", bus.get("bitrate", 1_000_000))
    if not 10_000 <= bitrate <= 1_000_000:
        raise c.fail("bus.bitrate", bitrate, "a classic CAN bitrate 10000..1000000 bit/s")
    stuffing = bus.get("stuffing", "worst")
    if stuffing not in STUFFING_MODES:
        raise c.fail("bus.stuffing", stuffing, f"one of {', '.join(map(repr, STUFFING_MODES))}")
    host = c.table("[host]", data.get("host", {}))
    c.keys("[host]", host, _HOST_KEYS)
    timing = {}
    defaults = (("tx_delay_s", Scenario.host_tx_delay_s), ("tx_jitter_s", Scenario.host_tx_jitter_s))
    for key, default in defaults:
        v = c.number(f"host.{key}", host.get(key, default))
        if not 0.0 <= v <= 0.1:
            raise c.fail(f"host.{key}", v, "a time in [0, 0.1] s")
        timing[key] = float(v)
    if timing["tx_jitter_s"] > timing["tx_delay_s"]:
        raise c.fail("host.tx_jitter_s", timing["tx_jitter_s"],
                     f"at most host.tx_delay_s ({timing['tx_delay_s']:g} s)")
    raw_faults = data.get("faults", [])
    if not isinstance(raw_faults, list):
        raise c.fail("faults", raw_faults, "an array of tables ([[faults]])")
    faults = tuple(_parse_fault(c, k, raw) for k, raw in enumerate(raw_faults))
    plant = None
    if "plant" in data:
        plant = parse_mismatch(c.table("[plant]", data["plant"]), source, default_seed=seed)
    hil = c.table("[hil]", data.get("hil", {}))
    expect = c.table("[expect]", data.get("expect", {}))
    sc = Scenario(name=name, faults=faults, duration_s=duration, seed=seed, bitrate=float(bitrate),
                  stuffing=stuffing, description=description,
                  path=None if source.startswith("<") else Path(source),
                  host_tx_delay_s=timing["tx_delay_s"], host_tx_jitter_s=timing["tx_jitter_s"],
                  hil=hil, expect=expect, plant=plant)
    if hil or expect:
        from bench.hil_case import parse_case  # the test-case sections: validated here, at load

        parse_case(sc, source)
    return sc


def _parse_fault(c: _Checker, k: int, raw: Any) -> FaultSpec:
    where = f"faults[{k}]"
    raw = c.table(where, raw)
    kind = raw.get("type")
    if not isinstance(kind, str) or kind not in FAULT_TYPES:  # a list or table is not hashable
        raise c.fail(f"{where}.type", kind, f"one of {', '.join(FAULT_TYPES)}")
    ft = FAULT_TYPES[kind]
    allowed = set(_COMMON_KEYS) | set(ft.params)
    if ft.layer != CAN:
        allowed -= {"messages", "direction"}
    if ft.nodes == "none":
        allowed -= {"nodes"}
    if kind == "babbling_node":
        allowed -= {"messages", "direction"}
    c.keys(f"{where} ({kind})", raw, allowed)
    if ft.layer == HOST and "duration_s" not in raw:
        raise ConfigError(f"{c.source}: {where}.duration_s is missing: {kind} acts on the host for a "
                          "stated time (a number of seconds > 0)")
    if "start_s" not in raw:
        raise ConfigError(f"{c.source}: {where}.start_s is missing: expected a start time >= 0 s")
    start = c.number(f"{where}.start_s", raw["start_s"])
    if start < 0:
        raise c.fail(f"{where}.start_s", start, "a start time >= 0 s")
    duration = raw.get("duration_s")
    if duration is not None:
        duration = c.number(f"{where}.duration_s", duration)
        if duration <= 0:
            raise c.fail(f"{where}.duration_s", duration, "a duration > 0 s (omit it for 'until the end')")
    nodes: tuple[int, ...] = ()
    if "nodes" in raw:
        nodes = c.nodes(f"{where}.nodes", raw["nodes"])
    elif ft.nodes == "required":
        raise ConfigError(f"{c.source}: {where}.nodes is missing: {kind} needs the node numbers it acts on")
    if ft.one_node and len(nodes) != 1:
        raise c.fail(f"{where}.nodes", list(nodes), f"exactly one node for {kind}")
    if ft.node_count and len(nodes) != ft.node_count:
        raise c.fail(f"{where}.nodes", list(nodes), f"exactly {ft.node_count} nodes for {kind}")
    messages = c.messages(f"{where}.messages", raw["messages"]) if "messages" in raw else ()
    direction = raw.get("direction", "both")
    if direction not in DIRECTIONS:
        raise c.fail(f"{where}.direction", direction, f"one of {', '.join(map(repr, DIRECTIONS))}")
    params: dict[str, Any] = {}
    for pname, spec in ft.params.items():
        if pname in raw:
            params[pname] = c.param(f"{where}.{pname}", raw[pname], spec)
        elif spec.default is REQUIRED:
            raise ConfigError(f"{c.source}: {where}.{pname} is missing: {kind} needs it ({spec.expected})")
        else:
            params[pname] = spec.default
    if kind == "babbling_node":
        if not params["message"]:
            params["message"] = f"NODE_EMCY_{nodes[0]:02d}"
        elif params["message"] not in c.message_names:
            raise c.fail(f"{where}.message", params["message"], "a message name defined in the DBC")
    return FaultSpec(k, kind, float(start), duration, nodes, messages, direction, params)


def load_scenario(path: str | Path, message_names: tuple[str, ...] | None = None) -> Scenario:
    """Read and validate a scenario TOML file (ConfigError naming the file on any problem)."""
    p = Path(path)
    return parse_scenario(read_toml(p, "scenario"), str(p), message_names)


SCENARIO_DIR = Path(__file__).resolve().with_name("scenarios")


def example_scenarios() -> list[Path]:
    """The scenarios shipped with the bench (bench/scenarios/*.toml)."""
    return sorted(SCENARIO_DIR.glob("*.toml"))
