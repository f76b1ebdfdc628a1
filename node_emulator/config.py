"""Node-emulator parameters: typed, unit-carrying dataclasses loaded from one TOML file.

Every number the firmware emulation and the valve/sensor physics use lives in ``node_params.toml``
(or a file the user passes), so a bench run can be reproduced from the file alone and no literal is
scattered in code. Loading validates every field and raises :class:`umarm_errors.ConfigError` naming
the file, the field, the value and what was expected.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from dbc.names import N_NODES, PRESSURE_MAX_KPA
from umarm_config import Fields, read_toml
from umarm_errors import ConfigError

DEFAULT_PATH = Path(__file__).with_name("node_params.toml")


_PACKAGED = read_toml(DEFAULT_PATH, "node parameter")


def _packaged(section: str) -> Callable[[type], type]:
    """A frozen dataclass whose field defaults are ``[section]`` of the packaged ``node_params.toml``.

    Why: the file is the one place every node number is written; the classes name the fields and their
    types, and take their values from the file instead of repeating each one as a literal (a user file
    that leaves a field out gets the packaged value, as before)."""
    def wrap(cls: type) -> type:
        values = _PACKAGED[section]
        for name in cls.__annotations__:
            value = values[name]
            setattr(cls, name, tuple(value) if isinstance(value, list) else value)
        return dataclass(frozen=True)(cls)

    return wrap


@_packaged("supply")
class SupplyParams:
    pressure_kpa: float
    atmosphere_kpa_abs: float
    temperature_k: float


@_packaged("clock")
class ClockParams:
    regulator_hz: float
    drift_ppm_sigma: float
    seed: int


@_packaged("boot")
class BootParams:
    duration_s: float


@_packaged("heartbeat")
class HeartbeatParams:
    period_s: float


@_packaged("identity")
class IdentityParams:
    firmware_major: int
    firmware_minor: int


@_packaged("sync")
class SyncParams:
    # HOST_SYNC this many of its periods overdue: the node sends its status anyway, once (0 = never)
    status_fallback_after_periods: float


@_packaged("watchdog")
class WatchdogParams:
    hold_after_s: float
    safe_after_s: float
    safe_pressure_kpa: float


@_packaged("limits")
class LimitParams:
    min_kpa: float
    max_kpa: float
    overpressure_kpa: float
    overpressure_after_s: float


@_packaged("faults")
class FaultParams:
    sensor_fault_after_s: float
    supply_low_after_s: float
    supply_low_error_kpa: float
    valve_mismatch: float
    valve_fault_after_s: float
    e2e_clear_after_s: float


@_packaged("sensor")
class SensorParams:
    full_scale_kpa: float
    adc_bits: int
    noise_kpa: float
    offset_sigma_kpa: float
    rail_low_fraction: float
    rail_high_fraction: float
    seed: int


@_packaged("chamber")
class ChamberParams:
    arm: str
    default_volume_ml: float


@dataclass(frozen=True)
class VariantParams:
    """Valve hardware and regulator gains of one node variant (standard or high-flow)."""

    fill_conductance_l_s_bar: float
    exhaust_conductance_l_s_bar: float
    critical_ratio: float
    valve_time_constant_s: float
    kp_per_kpa: float
    ki_per_kpa_s: float
    kd_s_per_kpa: float
    derivative_filter_s: float
    integral_limit: float
    max_gain_boost: float


@_packaged("nodes")
class NodesParams:
    count: int
    high_flow: tuple[int, ...]


@dataclass(frozen=True)
class NodeConfig:
    """The whole bank's parameters; ``variant_of(nn)`` gives a node's valve/regulator variant."""

    supply: SupplyParams
    clock: ClockParams
    boot: BootParams
    heartbeat: HeartbeatParams
    identity: IdentityParams
    sync: SyncParams
    watchdog: WatchdogParams
    limits: LimitParams
    faults: FaultParams
    sensor: SensorParams
    chamber: ChamberParams
    standard: VariantParams
    high_flow: VariantParams
    nodes: NodesParams
    source: str = field(default="<defaults>", compare=False)
    # Per-node clamp limits (min_kpa, max_kpa) for nodes 1..24, set by ``with_limits`` from the arm the
    # bank drives; None: every node uses the standalone firmware defaults in [limits].
    node_limits_kpa: tuple[tuple[float, float], ...] | None = None
    node_limits_source: str = field(default="", compare=False)
    node_limit_fields: tuple[tuple[str, str], ...] = field(default=(), compare=False)

    def is_high_flow(self, nn: int) -> bool:
        return nn in self.nodes.high_flow

    def variant_of(self, nn: int) -> VariantParams:
        return self.high_flow if self.is_high_flow(nn) else self.standard

    def limits_of(self, nn: int) -> tuple[float, float]:
        """Node nn's target clamp (min_kpa, max_kpa): the arm's limits for its muscle, else [limits]."""
        if self.node_limits_kpa is not None:
            return self.node_limits_kpa[nn - 1]
        return self.limits.min_kpa, self.limits.max_kpa

    def with_limits(self, p_min_kpa: Sequence[float], p_max_kpa: Sequence[float], source: str,
                    field_names: Sequence[tuple[str, str]] | None = None) -> NodeConfig:
        """A copy whose node nn clamps targets to [p_min_kpa[nn-1], p_max_kpa[nn-1]] (node nn = muscle nn-1).

        On the real arm the valve firmware is configured from the same arm description the host uses,
        so a bank built for an arm takes its clamp from the arm's per-muscle limits; [limits] min_kpa /
        max_kpa stay the firmware's standalone defaults. ``source`` names where the limits come from
        (the morphology file) and ``field_names[i]`` the (min, max) field names of muscle i there, so a limit
        the firmware cannot honour (e.g. at or above its own overpressure trip) raises a ConfigError
        naming both files and both fields.
        """
        n = self.nodes.count
        lo, hi = list(p_min_kpa), list(p_max_kpa)
        if len(lo) != n or len(hi) != n:
            raise ConfigError(f"{source}: per-muscle pressure limits: expected {n} minima and {n} maxima "
                              f"(one per node), got {len(lo)} and {len(hi)}")
        names = list(field_names) if field_names is not None else [
            (f"muscle {i} p_min_kpa", f"muscle {i} p_max_kpa") for i in range(n)]
        if len(names) != n:
            raise ConfigError(f"{source}: {len(names)} limit field names for {n} muscles")
        pairs = tuple((float(a), float(b)) for a, b in zip(lo, hi, strict=True))
        _validate_node_limits(self, pairs, source, names)
        return replace(self, node_limits_kpa=pairs, node_limits_source=source,
                       node_limit_fields=tuple((str(a), str(b)) for a, b in names))

    def with_run_seed(self, seed: int) -> NodeConfig:
        """A copy whose random sources (clock drift and phase, sensor offsets and noise) are drawn from
        the file's seeds combined with a run's ``seed`` (a scenario's): one seed decides a whole run."""
        def mix(base: int) -> int:
            return int(np.random.SeedSequence([base, seed]).generate_state(1)[0])

        return replace(self, clock=replace(self.clock, seed=mix(self.clock.seed)),
                       sensor=replace(self.sensor, seed=mix(self.sensor.seed)))

    def with_overrides(self, **sections: dict[str, Any]) -> NodeConfig:
        """A copy with some fields replaced, e.g. ``with_overrides(watchdog={"hold_after_s": 0.1})``.

        Goes through the same validation as a file, so tests and scenarios cannot build a config
        that a file could not express.
        """
        raw = _to_raw(self)
        for name, values in sections.items():
            if name not in raw:
                raise ConfigError(f"{self.source}: unknown section [{name}] in override")
            raw[name] = {**raw[name], **values}
        out = _from_raw(raw, self.source + " (overridden)")
        if self.node_limits_kpa is not None:  # an arm's limits survive overrides, checked again
            lo, hi = zip(*self.node_limits_kpa, strict=True)
            out = out.with_limits(lo, hi, self.node_limits_source, self.node_limit_fields)
        return out


_SECTIONS: dict[str, type] = {
    "supply": SupplyParams,
    "clock": ClockParams,
    "boot": BootParams,
    "heartbeat": HeartbeatParams,
    "identity": IdentityParams,
    "sync": SyncParams,
    "watchdog": WatchdogParams,
    "limits": LimitParams,
    "faults": FaultParams,
    "sensor": SensorParams,
    "chamber": ChamberParams,
    "nodes": NodesParams,
}


def load_config(path: str | Path | None = None) -> NodeConfig:
    """Load and validate a node parameter file (the packaged ``node_params.toml`` by default)."""
    p = Path(path) if path is not None else DEFAULT_PATH
    return _from_raw(read_toml(p, "node parameter"), str(p))


def _to_raw(cfg: NodeConfig) -> dict[str, Any]:
    raw: dict[str, Any] = {}
    for name in _SECTIONS:
        obj = getattr(cfg, name)
        raw[name] = {f.name: _as_toml(getattr(obj, f.name)) for f in fields(obj)}
    raw["variant"] = {
        v: {f.name: getattr(getattr(cfg, v), f.name) for f in fields(VariantParams)}
        for v in ("standard", "high_flow")
    }
    return raw


def _as_toml(value: Any) -> Any:
    """A field's value as a TOML file holds it (a tuple is an array), so overrides read like a file."""
    return list(value) if isinstance(value, tuple) else value


def _section(src: str, where: str, cls: type, data: Any) -> Any:
    """One ``[where]`` table as ``cls``, every field read through :class:`umarm_config.Fields` by the
    type of its packaged default (a variant has no defaults: every field is required there)."""
    f = Fields(data, src, where, sep=_SEP)  # not a table: 'file: where must be a table, got ...'
    f.reject_unknown([x.name for x in fields(cls)])
    base = cls() if cls is not VariantParams else None
    values: dict[str, Any] = {}
    for x in fields(cls):
        default = getattr(base, x.name) if base is not None else None
        if isinstance(default, bool):
            values[x.name] = f.boolean(x.name, default)
        elif isinstance(default, int):
            values[x.name] = f.integer(x.name, default)
        elif isinstance(default, str):
            values[x.name] = f.string(x.name, default)
        elif isinstance(default, tuple):
            values[x.name] = tuple(f.integers(x.name, default))
        else:  # a float, or a variant's field (all floats) that has no default
            values[x.name] = f.number(x.name, default)
    return cls(**values)


_SEP = ": expected"  # node_params.toml's errors read 'file: section.field = value: expected ...'


def _require(src: str, ok: bool, where: str, name: str, value: Any, expected: str) -> None:
    if not ok:
        raise Fields({}, src, where, sep=_SEP).fail(name, value, expected)


def _from_raw(raw: dict[str, Any], src: str) -> NodeConfig:
    Fields(raw, src, sep=_SEP).reject_unknown([*_SECTIONS, "variant"])
    parts = {name: _section(src, name, cls, raw.get(name, {})) for name, cls in _SECTIONS.items()}
    variants = raw.get("variant", {})
    if not isinstance(variants, dict) or set(variants) != {"standard", "high_flow"}:
        got = sorted(variants) if isinstance(variants, dict) else variants
        raise ConfigError(f"{src}: [variant] must hold exactly [variant.standard] and "
                          f"[variant.high_flow], got {got!r}")
    for v in ("standard", "high_flow"):
        parts[v] = _section(src, f"variant.{v}", VariantParams, variants[v])
    cfg = NodeConfig(**parts, source=src)
    _validate(cfg)
    return cfg


def _validate(cfg: NodeConfig) -> None:
    s = cfg.source
    r = _require
    r(s, cfg.supply.pressure_kpa > 0, "supply", "pressure_kpa", cfg.supply.pressure_kpa, "> 0")
    r(s, cfg.supply.atmosphere_kpa_abs > 0, "supply", "atmosphere_kpa_abs",
      cfg.supply.atmosphere_kpa_abs, "> 0")
    r(s, cfg.supply.temperature_k > 0, "supply", "temperature_k", cfg.supply.temperature_k, "> 0 K")
    r(s, cfg.clock.regulator_hz >= 1000.0, "clock", "regulator_hz", cfg.clock.regulator_hz,
      ">= 1000 Hz (the firmware regulator runs at least at 1 kHz)")
    r(s, 0 <= cfg.clock.drift_ppm_sigma <= 1000, "clock", "drift_ppm_sigma", cfg.clock.drift_ppm_sigma,
      "0 .. 1000 ppm")
    for sec, name in (("boot", "duration_s"), ("heartbeat", "period_s"), ("watchdog", "hold_after_s"),
                      ("limits", "overpressure_after_s"), ("faults", "supply_low_after_s"),
                      ("faults", "valve_fault_after_s"), ("faults", "sensor_fault_after_s"),
                      ("faults", "e2e_clear_after_s")):
        val = getattr(getattr(cfg, sec), name)
        r(s, val > 0, sec, name, val, "> 0 s")
    ident = cfg.identity
    r(s, 0 <= ident.firmware_major < 64, "identity", "firmware_major", ident.firmware_major,
      "0 .. 63 (6 bit in NODE_IDENTITY_nn)")
    r(s, 0 <= ident.firmware_minor < 256, "identity", "firmware_minor", ident.firmware_minor,
      "0 .. 255 (8 bit in NODE_IDENTITY_nn)")
    fb = cfg.sync.status_fallback_after_periods
    r(s, fb == 0 or 1.0 < fb < 2.0, "sync", "status_fallback_after_periods", fb,
      "0 (off) or between 1 and 2 SYNC periods (after the SYNC that is due, before the next)")
    w = cfg.watchdog
    r(s, w.safe_after_s > w.hold_after_s, "watchdog", "safe_after_s", w.safe_after_s,
      f"> hold_after_s ({w.hold_after_s})")
    lim = cfg.limits
    r(s, 0 <= lim.min_kpa < lim.max_kpa, "limits", "min_kpa", lim.min_kpa,
      f"0 <= min_kpa < max_kpa ({lim.max_kpa})")
    r(s, lim.max_kpa <= PRESSURE_MAX_KPA, "limits", "max_kpa", lim.max_kpa,
      f"<= {PRESSURE_MAX_KPA:g} kPa (the bus target range)")
    r(s, lim.max_kpa < cfg.supply.pressure_kpa, "limits", "max_kpa", lim.max_kpa,
      f"< the supply pressure ({cfg.supply.pressure_kpa} kPa)")
    r(s, lim.overpressure_kpa > lim.max_kpa, "limits", "overpressure_kpa", lim.overpressure_kpa,
      f"> max_kpa ({lim.max_kpa})")
    r(s, lim.min_kpa <= w.safe_pressure_kpa <= lim.max_kpa, "watchdog", "safe_pressure_kpa",
      w.safe_pressure_kpa, f"within the limits [{lim.min_kpa}, {lim.max_kpa}] kPa")
    sen = cfg.sensor
    r(s, 6 <= sen.adc_bits <= 24, "sensor", "adc_bits", sen.adc_bits, "6 .. 24")
    r(s, sen.full_scale_kpa > lim.overpressure_kpa, "sensor", "full_scale_kpa", sen.full_scale_kpa,
      f"> overpressure_kpa ({lim.overpressure_kpa}) so overpressure is measurable")
    r(s, sen.noise_kpa >= 0, "sensor", "noise_kpa", sen.noise_kpa, ">= 0")
    r(s, sen.offset_sigma_kpa >= 0, "sensor", "offset_sigma_kpa", sen.offset_sigma_kpa, ">= 0")
    r(s, 0 <= sen.rail_low_fraction < 0.1, "sensor", "rail_low_fraction", sen.rail_low_fraction,
      "0 .. 0.1 (the sensor's zero sits at 10 % of the rail)")
    r(s, 0.9 < sen.rail_high_fraction <= 1, "sensor", "rail_high_fraction", sen.rail_high_fraction,
      "0.9 .. 1 (the sensor's full scale sits at 90 % of the rail)")
    r(s, cfg.chamber.default_volume_ml > 0, "chamber", "default_volume_ml", cfg.chamber.default_volume_ml,
      "> 0 ml")
    n = cfg.nodes
    r(s, n.count == N_NODES, "nodes", "count", n.count, f"{N_NODES} (one node per muscle)")
    r(s, all(1 <= k <= n.count for k in n.high_flow) and len(set(n.high_flow)) == len(n.high_flow),
      "nodes", "high_flow", list(n.high_flow), f"distinct node numbers 1..{n.count}")
    for vname in ("standard", "high_flow"):
        v: VariantParams = getattr(cfg, vname)
        where = f"variant.{vname}"
        for name in ("fill_conductance_l_s_bar", "exhaust_conductance_l_s_bar", "valve_time_constant_s",
                     "kp_per_kpa", "derivative_filter_s"):
            val = getattr(v, name)
            r(s, val > 0, where, name, val, "> 0")
        for name in ("ki_per_kpa_s", "kd_s_per_kpa"):
            val = getattr(v, name)
            r(s, val >= 0, where, name, val, ">= 0")
        r(s, 0 < v.critical_ratio < 1, where, "critical_ratio", v.critical_ratio, "0 < b < 1")
        r(s, 0 <= v.integral_limit <= 1, where, "integral_limit", v.integral_limit, "0 .. 1")
        r(s, 1 <= v.max_gain_boost <= 50, where, "max_gain_boost", v.max_gain_boost, "1 .. 50")


def _validate_node_limits(cfg: NodeConfig, pairs: tuple[tuple[float, float], ...], src: str,
                          names: Sequence[tuple[str, str]]) -> None:
    """Each node's clamp must be one the firmware can regulate without tripping its own fault monitors."""
    lim, supply, safe = cfg.limits, cfg.supply.pressure_kpa, cfg.watchdog.safe_pressure_kpa
    for i, ((lo, hi), (lo_name, hi_name)) in enumerate(zip(pairs, names, strict=True)):
        node = f"(muscle {i}, node VALVE_{i + 1:02d})"
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
            raise ConfigError(f"{src}: {lo_name} = {lo} kPa, {hi_name} = {hi} kPa {node}: "
                              f"expected 0 <= min < max")
        if hi > PRESSURE_MAX_KPA:
            raise ConfigError(f"{src}: {hi_name} = {hi} kPa {node}: expected <= {PRESSURE_MAX_KPA:g} kPa "
                              f"(the bus target range)")
        if hi >= supply:
            raise ConfigError(f"{src}: {hi_name} = {hi} kPa {node}: expected < {cfg.source}: "
                              f"supply.pressure_kpa = {supply} kPa")
        if lim.overpressure_kpa <= hi:
            raise ConfigError(f"{cfg.source}: limits.overpressure_kpa = {lim.overpressure_kpa} kPa: "
                              f"expected above {src}: {hi_name} = {hi} kPa {node} (the node's "
                              f"overpressure trip must stay above the arm's maximum pressure)")
        if not lo <= safe <= hi:
            raise ConfigError(f"{cfg.source}: watchdog.safe_pressure_kpa = {safe} kPa: expected within "
                              f"{src}: {lo_name} .. {hi_name} = [{lo}, {hi}] kPa {node}")
