"""What a mocap system does to the truth: sample at its own rate, add noise, lose frames, arrive late.

Why separate from the socket: the emulation is pure and seeded (deterministic in lock-step runs and tests),
the sender in ``plant.mocap_udp`` only moves bytes. The plant offers its true state every physics step; the
emulator takes a sample whenever a mocap period has elapsed and releases it ``latency_s`` (+ jitter) later.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from host.pose_format import MocapFrame
from umarm_errors import UmarmError


@dataclass(frozen=True)
class MocapConfig:
    rate_hz: float = 120.0
    latency_s: float = 0.004  # mean transport + processing delay of a marker-based system
    latency_jitter_s: float = 0.0005  # uniform +/- jitter on top of the latency
    noise_q_rad: float = 0.002  # std of the joint-angle noise (reconstructed from markers)
    noise_pos_m: float = 0.0003  # std of the position noise of link and tip poses
    noise_rot_rad: float = 0.002  # std of the orientation noise (small random rotation per pose)
    dropout_prob: float = 0.01  # probability a sample is lost (its sequence number is still consumed)
    seed: int = 0

    def __post_init__(self) -> None:
        checks = {
            "rate_hz": self.rate_hz > 0,
            "latency_s": self.latency_s >= 0,
            "latency_jitter_s": 0 <= self.latency_jitter_s <= self.latency_s,
            "noise_q_rad": self.noise_q_rad >= 0,
            "noise_pos_m": self.noise_pos_m >= 0,
            "noise_rot_rad": self.noise_rot_rad >= 0,
            "dropout_prob": 0 <= self.dropout_prob < 1,
        }
        for field, ok in checks.items():
            if not ok:
                raise UmarmError(f"mocap config: {field} = {getattr(self, field)!r} is out of range "
                                 "(rate > 0, latency >= jitter >= 0, noise >= 0, 0 <= dropout < 1)")


def _perturb(quat: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """quat (n, 4, w x y z) times the small rotations exp(rotvec / 2), renormalised."""
    half = 0.5 * np.linalg.norm(rotvec, axis=1, keepdims=True)
    axis = np.divide(rotvec, 2 * half, out=np.zeros_like(rotvec), where=half > 0)
    dw, dv = np.cos(half)[:, 0], np.sin(half) * axis
    w, v = quat[:, 0], quat[:, 1:]
    out = np.empty_like(quat)
    out[:, 0] = w * dw - np.einsum("ij,ij->i", v, dv)
    out[:, 1:] = w[:, None] * dv + dw[:, None] * v + np.cross(v, dv)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


class MocapEmulator:
    """Turns true plant states into the frames a mocap system would deliver, and when."""

    def __init__(self, config: MocapConfig | None = None) -> None:
        self.config = config or MocapConfig()
        self._rng = np.random.default_rng(self.config.seed)
        self._period = 1.0 / self.config.rate_hz
        self._next_sample_t = 0.0
        self._sequence = 0
        self._queue: list[tuple[float, int, MocapFrame]] = []
        self.dropped = 0
        self.sampled = 0

    def sample_due(self, t: float) -> bool:
        """True when a mocap sample should be taken at time t (lets the plant skip computing poses)."""
        return t + 1e-12 >= self._next_sample_t

    def offer(self, t: float, q: np.ndarray, tip_pose: np.ndarray, link_poses: np.ndarray) -> None:
        """Take a sample of the true state if one is due at time t; queue it for delivery."""
        if not self.sample_due(t):
            return
        self._next_sample_t += self._period * max(1, int((t - self._next_sample_t) // self._period) + 1)
        cfg = self.config
        seq = self._sequence
        self._sequence = (self._sequence + 1) & 0xFFFFFFFF
        self.sampled += 1
        if self._rng.random() < cfg.dropout_prob:
            self.dropped += 1
            return
        qn = np.asarray(q, dtype=float) + self._rng.normal(0.0, cfg.noise_q_rad, np.shape(q))
        poses = np.vstack([tip_pose, link_poses]).astype(float)  # row 0 the tip, then the links
        poses[:, :3] += self._rng.normal(0.0, cfg.noise_pos_m, (poses.shape[0], 3))
        if cfg.noise_rot_rad > 0:
            rotvec = self._rng.normal(0.0, cfg.noise_rot_rad, (poses.shape[0], 3))
            poses[:, 3:] = _perturb(poses[:, 3:], rotvec)
        tip, links = poses[0], poses[1:]
        frame = MocapFrame(sequence=seq, timestamp_us=round(t * 1e6), q=qn, tip_pose=tip, link_poses=links)
        release = t + cfg.latency_s + self._rng.uniform(-cfg.latency_jitter_s, cfg.latency_jitter_s)
        heapq.heappush(self._queue, (release, seq, frame))

    def due(self, t: float) -> list[MocapFrame]:
        """Frames whose delivery time has come by time t, in delivery order."""
        out = []
        while self._queue and self._queue[0][0] <= t:
            out.append(heapq.heappop(self._queue)[2])
        return out
