"""Pressure-target replay (paper Fig. 7): the host's recorded commands driven into the plant, simulated
joint angles against the recorded ones.

Inputs: a CAN trace (ASC or BLF, as the host writes it: both directions) and the recorded joint angles.
A CAN trace has no joint angles (the pose comes over UDP), so they come from the host run's per-cycle
log ``state.csv`` (measured q of every control cycle), matched to the trace by the control-cycle number
that each HOST_SYNC carries: state row ``cycle`` c <-> the run phase's HOST_SYNC with ``cycle`` c, whose
timestamp puts the sample on the trace's clock. (The host's start-up phase counts cycles from 0 too; the
run phase is the last such sequence.)

Two sources, both fed from the trace only:

* ``regulators`` (default): every host-to-node frame of the trace (NMT, SYNC, HOST_TARGETS, e-stop), as
  recorded, at its recorded instant, into the bench's emulated arm (``bench.runner.EmulatedArm``: the 24
  node firmwares behind the wire model, the MuJoCo plant with valve-driven chambers, no faults). The
  nodes regulate exactly the command sequence the real valves got.
* ``ideal``: the HOST_TARGETS decoded through the DBC (cantools, E2E checked) held by ideal pressure
  sources from each cycle's HOST_SYNC on: the mechanics alone, no valve dynamics.

The plant starts at rest at the first recorded posture, chambers at the pressures of the first
NODE_STATUS frames in the trace (0 where a node never reported). Which frames are the host's is read
off the DBC's senders (``bench.frames``), never from ID arithmetic.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
from can.io.blf import BLFParseError

from bench.frames import HOST_TO_NODES, FrameTable
from dbc.names import N_NODES, SYNC, TARGET_SIGNALS, slot_muscle
from dbc.protocol import Protocol, load_protocol
from host.controller.config import PROTOCOL_MAX_KPA
from host.model import ArmModel
from host.runlog.state_log import read_state_log
from umarm_errors import UmarmError

SOURCES = ("regulators", "ideal")
TRACE_NAMES = ("can_trace.asc", "can_trace.blf")
CYCLE_MOD = 1 << 16  # HOST_SYNC.cycle is 16 bit
Progress = Callable[[float, float], None]


@dataclass
class TraceRecording:
    """What the replay needs from a trace; times in s from the first host frame."""

    path: Path
    host_frames: list[tuple[float, can.Message]]  # every host-to-node frame, in order
    sync_t: np.ndarray  # (n,) HOST_SYNC instants
    sync_cycle: np.ndarray  # (n,) their cycle numbers (16 bit)
    targets_kpa: np.ndarray  # (n, 24) the targets in force at each SYNC (NaN before the first)
    first_status_kpa: np.ndarray  # (24,) first NODE_STATUS pressure per node (NaN if none)
    targets_frames: int  # HOST_TARGETS frames that passed the DBC checks
    rejected: dict[str, int]  # frames the DBC checks dropped, by reason


@dataclass
class RecordedAngles:
    path: Path
    cycle: np.ndarray  # (m,) control cycle numbers
    q: np.ndarray  # (m, 12) measured joint angles, rad
    p_cmd_kpa: np.ndarray | None  # (m, 24) what the host commanded that cycle (to check the pairing)


@dataclass
class ReplayResult:
    t: np.ndarray  # (m,) recorded sample instants on the trace's clock
    q_recorded: np.ndarray  # (m, 12)
    q_simulated: np.ndarray  # (m, 12)
    joint_rmse_rad: np.ndarray  # (12,)
    source: str
    host_frames: int
    targets_frames: int


def resolve_inputs(trace: str | Path, state: str | Path | None) -> tuple[Path, Path]:
    """A host run folder (can_trace.asc/.blf + state.csv), or a trace file with state.csv beside it or
    named by ``state``."""
    p = Path(trace)
    if p.is_dir():
        found = [p / n for n in TRACE_NAMES if (p / n).is_file()]
        if not found:
            raise UmarmError(f"{p}: no {' or '.join(TRACE_NAMES)} in this run folder")
        trace_path = found[0]
    elif p.is_file():
        if p.suffix.lower() not in (".asc", ".blf"):
            raise UmarmError(f"{p}: expected a CAN trace (.asc or .blf) or a host run folder")
        trace_path = p
    else:
        raise UmarmError(f"{p}: no such trace file or run folder")
    state_path = Path(state) if state is not None else trace_path.parent / "state.csv"
    if not state_path.is_file():
        raise UmarmError(f"{state_path}: no state.csv with the recorded joint angles (give --state FILE; the "
                         "host writes it into its run folder)")
    return trace_path, state_path


def read_trace(path: Path, proto: Protocol | None = None) -> TraceRecording:
    """Host frames (raw, for the regulators), targets per SYNC and first node pressures (decoded)."""
    proto = proto or load_protocol()
    table = FrameTable(proto)
    rx = proto.receiver(accept=None, max_delta=14)  # a recording may miss frames; repeats/CRC still drop
    frames: list[tuple[float, can.Message]] = []
    sync_t: list[float] = []
    sync_cycle: list[int] = []
    snaps: list[np.ndarray] = []
    targets = np.full(N_NODES, np.nan)
    first_status = np.full(N_NODES, np.nan)
    t0: float | None = None
    n_targets = 0
    try:
        reader = can.LogReader(str(path))
        for msg in reader:
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            info = table.info(msg.arbitration_id)
            host = info.direction == HOST_TO_NODES
            if host and t0 is None:
                t0 = float(msg.timestamp)
            if host:  # replayed as recorded, even a frame the checks below drop: the valves got it too
                frames.append((float(msg.timestamp) - t0, msg))
            dec = rx.receive(msg)
            if dec is None:
                continue
            if t0 is None:  # node frames before the host's first frame: only their pressures count
                if dec.kind == "NODE_STATUS" and np.isnan(first_status[dec.node - 1]):
                    first_status[dec.node - 1] = float(dec.signals["pressure"])
                continue
            t = float(msg.timestamp) - t0
            if dec.kind == "HOST_TARGETS":
                n_targets += 1
                for sig in TARGET_SIGNALS:
                    i = slot_muscle(dec.name, sig)
                    if i is not None:  # HOST_TARGETS_5.target_e is unused
                        targets[i] = float(dec.signals[sig])
            elif dec.name == SYNC:
                sync_t.append(t)
                sync_cycle.append(int(dec.signals["cycle"]))
                snaps.append(targets.copy())
            elif dec.kind == "NODE_STATUS" and np.isnan(first_status[dec.node - 1]):
                first_status[dec.node - 1] = float(dec.signals["pressure"])
    except (OSError, ValueError, EOFError, struct.error, zlib.error, BLFParseError) as exc:
        raise UmarmError(f"{path}: cannot read the CAN trace ({type(exc).__name__}: {exc})") from None
    if not sync_t or n_targets == 0:
        raise UmarmError(f"{path}: no host HOST_SYNC / HOST_TARGETS frames that pass the DBC checks "
                         f"(rejected: {_nonzero(rx.rejected_by_reason())})")
    return TraceRecording(path, frames, np.array(sync_t), np.array(sync_cycle), np.array(snaps), first_status,
                          n_targets, _nonzero(rx.rejected_by_reason()))


def _nonzero(counts: dict[str, int]) -> dict[str, int]:
    return {k: int(v) for k, v in counts.items() if v}


def read_angles(path: Path) -> RecordedAngles:
    rows = read_state_log(path)
    need = ["cycle"] + [f"q{k}" for k in range(12)]
    missing = [c for c in need if c not in rows[0]]
    if missing:
        raise UmarmError(f"{path}: not a host state.csv, missing columns {', '.join(missing)}")
    try:
        cycle = np.array([int(r["cycle"]) for r in rows])
        q = np.array([[float(r[f"q{k}"]) for k in range(12)] for r in rows])
        cmd = [f"p_cmd{i:02d}_kpa" for i in range(N_NODES)]
        p_cmd = np.array([[float(r[c]) for c in cmd] for r in rows]) if cmd[0] in rows[0] else None
    except ValueError as exc:
        raise UmarmError(f"{path}: bad number in the cycle, q or p_cmd columns: {exc}") from None
    return RecordedAngles(path, cycle, q, p_cmd)


def sample_times(rec: TraceRecording, angles: RecordedAngles) -> tuple[np.ndarray, np.ndarray]:
    """Trace-clock instants of the recorded samples (NaN: no match) and the index of the HOST_SYNC each
    was matched to (-1): each state row's cycle -> its run-phase HOST_SYNC."""
    c = rec.sync_cycle.astype(np.int64)
    d = np.diff(c)
    # a phase starts where the counter falls back by less than half its range (start-up -> run restart
    # at 0); a fall by more than half is the 16-bit wrap of a long run
    restarts = np.flatnonzero((d < 0) & (d > -CYCLE_MOD // 2))
    start = int(restarts[-1]) + 1 if restarts.size else 0
    seg = c[start:]
    unwrapped = seg + CYCLE_MOD * np.concatenate([[0], np.cumsum(np.diff(seg) <= -CYCLE_MOD // 2)])
    index: dict[int, int] = {}
    for n, k in enumerate(unwrapped.tolist()):
        index.setdefault(k, start + n)  # the safe stop repeats its last SYNC: the first one is the cycle's
    idx = np.array([index.get(int(k), -1) for k in angles.cycle])
    t = np.where(idx >= 0, rec.sync_t[np.maximum(idx, 0)], np.nan)
    if np.isnan(t).all():
        raise UmarmError(f"{angles.path}: none of its control cycles {angles.cycle[0]}..{angles.cycle[-1]} "
                         f"appears as a HOST_SYNC of {rec.path} (state.csv from another run?)")
    return t, idx


def check_pairing(rec: TraceRecording, angles: RecordedAngles, idx: np.ndarray,
                  tol_kpa: float = 2.0) -> None:
    """The targets the trace carries at each matched cycle must be what state.csv says was commanded;
    otherwise the two files are from different runs (cycle numbers alone would pair anything)."""
    if angles.p_cmd_kpa is None:
        return
    ok = idx >= 0
    sent = rec.targets_kpa[idx[ok]]
    both = np.isfinite(sent).all(axis=1)
    if not both.any():
        return
    diff = float(np.median(np.abs(sent[both] - np.clip(angles.p_cmd_kpa[ok][both], 0.0, PROTOCOL_MAX_KPA))))
    if diff > tol_kpa:
        raise UmarmError(f"{angles.path}: its p_cmd columns differ from the HOST_TARGETS of {rec.path} by "
                         f"{diff:.1f} kPa (median), expected <= {tol_kpa:g}: state.csv from another run?")


def simulate(arm: ArmModel, rec: TraceRecording, t_samples: np.ndarray, q0: np.ndarray, source: str,
             progress: Progress | None = None) -> np.ndarray:
    """Joint angles of the plant at ``t_samples`` (trace clock) when driven by the recording."""
    from bench.runner import EmulatedArm  # MuJoCo loads only when a replay runs
    from plant.arm_plant import ArmPlant

    if source not in SOURCES:
        raise UmarmError(f"source {source!r}: expected one of {', '.join(SOURCES)}")
    p0 = np.nan_to_num(rec.first_status_kpa, nan=0.0) * 1e3
    t_end = float(np.nanmax(t_samples))
    emulated = EmulatedArm(arm, with_mocap=False) if source == "regulators" else None
    plant = emulated.plant if emulated is not None else ArmPlant(arm)
    if emulated is None:
        plant.set_ideal_pressures(np.clip(p0, arm.p_min, arm.p_max))
    plant.reset(q=q0, gauge_pa=p0)
    t_base = plant.time if emulated is None else emulated.time
    dt = plant.dt
    n_steps = int(np.ceil(t_end / dt)) + 1
    ts = np.empty(n_steps + 1)
    qs = np.empty((n_steps + 1, 12))
    ts[0], qs[0] = 0.0, plant.q
    frames = rec.host_frames
    fi = 0
    ki = 0  # next SYNC whose targets the ideal sources take
    for n in range(n_steps):
        now = n * dt
        if emulated is not None:
            while fi < len(frames) and frames[fi][0] < now + dt:
                emulated.from_host(frames[fi][1], t_base + max(frames[fi][0], now))
                fi += 1
            emulated.step()
            emulated.take_to_host()
        else:
            while ki < len(rec.sync_t) and rec.sync_t[ki] < now + dt:
                p = rec.targets_kpa[ki]
                if np.isfinite(p).all():
                    plant.set_ideal_pressures(np.clip(p * 1e3, arm.p_min, arm.p_max))
                ki += 1
            plant.step()
        ts[n + 1], qs[n + 1] = now + dt, plant.q
        if progress is not None and (n + 1) % 500 == 0:
            progress(now + dt, t_end)
    ok = np.isfinite(t_samples)
    out = np.full((t_samples.size, 12), np.nan)
    for k in range(12):
        out[ok, k] = np.interp(t_samples[ok], ts, qs[:, k])
    return out


def joint_rmse(q_rec: np.ndarray, q_sim: np.ndarray) -> np.ndarray:
    """Per-joint RMSE over the samples both have (rad)."""
    ok = np.isfinite(q_sim).all(axis=1) & np.isfinite(q_rec).all(axis=1)
    if not ok.any():
        raise UmarmError("no recorded sample could be matched with the simulation")
    d = q_sim[ok] - q_rec[ok]
    return np.sqrt(np.mean(d * d, axis=0))


def skeleton_points(arm: ArmModel, q: np.ndarray) -> np.ndarray:
    """(m, 8, 3): the 7 link-frame origins and the tip of each posture in ``q`` (m, 12); NaN rows stay NaN."""
    out = np.full((q.shape[0], 8, 3), np.nan)
    for i in np.flatnonzero(np.isfinite(q).all(axis=1)):
        pose = arm.pose(q[i])
        out[i, :7] = pose.link_frames[:, :3, 3]
        out[i, 7] = pose.tip
    return out


def run_replay(arm: ArmModel, trace: str | Path, state: str | Path | None = None, source: str = "regulators",
               progress: Progress | None = None) -> ReplayResult:
    trace_path, state_path = resolve_inputs(trace, state)
    rec = read_trace(trace_path)
    angles = read_angles(state_path)
    t, idx = sample_times(rec, angles)
    check_pairing(rec, angles, idx)
    first = int(np.flatnonzero(np.isfinite(t))[0])
    q_sim = simulate(arm, rec, t, np.clip(angles.q[first], arm.q_min, arm.q_max), source, progress)
    return ReplayResult(t, angles.q, q_sim, joint_rmse(angles.q, q_sim), source, len(rec.host_frames),
                        rec.targets_frames)
