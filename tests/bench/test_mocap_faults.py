"""Mocap faults between the plant's mocap emulator and the UDP emitter: dropout and added latency."""

from __future__ import annotations

import numpy as np

from bench.can_faults import FaultLog
from bench.mocap_faults import MocapFaults
from bench.scenario import parse_scenario
from host.pose_format import MocapFrame
from plant.mocap_emulation import MocapConfig, MocapEmulator


def _faults(*specs: dict) -> MocapFaults:
    sc = parse_scenario({"faults": list(specs)}, "<test>")
    return MocapFaults(list(sc.faults), FaultLog(), sc.seed)


def _run(faults: MocapFaults, seconds: float = 1.0, dt: float = 0.002) -> list[tuple[float, MocapFrame]]:
    """The plant's emulator (120 Hz, fixed 4 ms latency, no loss) through the faults, as the bench runs it."""
    emu = MocapEmulator(MocapConfig(latency_jitter_s=0.0, dropout_prob=0.0))
    out = []
    for k in range(round(seconds / dt)):
        t = k * dt
        pose = np.array([0, 0, -1.0, 1, 0, 0, 0])
        emu.offer(t, np.zeros(12), pose, np.tile(pose, (7, 1)))
        out += [(t, f) for f in faults.filter(t, emu.due(t))]
    return out


def test_dropout_window_loses_every_frame_and_counts_it() -> None:
    f = _faults({"type": "mocap_dropout", "start_s": 0.3, "duration_s": 0.2})
    got = _run(f)
    times = np.array([t for t, _ in got])
    assert not np.any((times > 0.31) & (times < 0.5))
    assert np.any(times > 0.5)
    seqs = [fr.sequence for _, fr in got]
    lost = f.log.counts["faults[0] mocap_dropout"]["mocap frames lost"]
    assert lost == 24  # 0.2 s at 120 Hz
    assert seqs[-1] - seqs[0] + 1 == len(seqs) + lost  # the gap shows in the sequence numbers


def test_added_latency_delays_delivery_and_keeps_every_frame() -> None:
    base = _run(_faults())
    late = _run(_faults({"type": "mocap_latency", "start_s": 0.0, "latency_s": 0.03}))
    age = {fr.sequence: t - fr.timestamp_s for t, fr in base}
    age_late = {fr.sequence: t - fr.timestamp_s for t, fr in late}
    common = sorted(set(age) & set(age_late))
    assert len(common) > 100
    extra = np.array([age_late[s] - age[s] for s in common])
    assert np.all(np.abs(extra - 0.03) <= 0.002 + 1e-9)  # +30 ms, quantised to the 2 ms step
