"""The pose bridge's I/O: a motion-capture client in, pose datagrams out, the calibration file.

Why a separate program beside the host: the mocap SDK (libmotioncapture through its ``motioncapture``
binding: Vicon, OptiTrack/NatNet, Qualisys, VRPN, NOKOV, a mock) lives on the machine next to the cameras
and has its own timing; the host reads only the versioned datagram of ``host/pose_format.py``, the
same bytes the bench's mocap emulation sends. The maths (joint angles, twist, marker offsets) is
``host.joint_reconstruction``; nothing here computes anything but counts.

The client's ``waitForNextFrame`` blocks in C (it releases the GIL), so it runs in a reader thread that
hands (arrival time, poses) to the main thread through a small queue; the main thread keeps the signals
(SIGINT/SIGTERM end the run with the summary) and notices a mocap system that went quiet.
"""

from __future__ import annotations

import math
import queue
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from host.geometry import rotation_to_quaternion_wxyz
from host.joint_reconstruction import (
    JointReconstructor,
    MarkerOffsets,
    apply_offsets,
    calibrate,
    offsets_as_parts,
    offsets_from_parts,
)
from host.model import N_LINKS, ArmModel
from host.pose_format import FLAG_LINKS, FLAG_Q, FLAG_TIP, MocapFrame, encode
from host.pose_source import parse_pose_url
from umarm_config import is_finite_number, read_toml
from umarm_errors import ConfigError, UmarmError

KINDS = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "vrpn", "nokov", "motionanalysis",
         "fzmotion", "mock")
MOCK_PRESETS = ("hanging",)
DEFAULT_BODIES = tuple(f"link{k}" for k in range(N_LINKS))  # the plant's body names (plant/mjcf.py)
DEFAULT_MAX_TWIST_DEG = 3.0
QUIET_S = 1.0  # no frame for this long: logged (and again every QUIET_S)


def parse_mocap(text: str) -> tuple[str, str]:
    """``KIND:HOST`` -> (kind, host). Why the kind list here: libmotioncapture only says "Unknown motion
    capture type!"; a one-line error naming the choices is the user's next step."""
    kind, sep, host = text.partition(":")
    if not sep or kind not in KINDS or not host:
        raise UmarmError(f"--mocap {text!r}: expected KIND:HOST with KIND one of {', '.join(KINDS)} "
                         "(e.g. vicon:192.168.1.10, mock:hanging)")
    if kind == "mock" and host not in MOCK_PRESETS:
        raise UmarmError(f"--mocap {text!r}: the mock backend takes a pose preset: "
                         f"{', '.join(MOCK_PRESETS)} (or --mocap-option rigid_bodies=...)")
    return kind, host


def parse_bodies(text: str | None) -> tuple[str, ...]:
    if text is None:
        return DEFAULT_BODIES
    names = tuple(n.strip() for n in text.split(","))
    if len(names) != N_LINKS or any(not n for n in names) or len(set(names)) != N_LINKS:
        raise UmarmError(f"--bodies {text!r}: expected {N_LINKS} distinct rigid-body names, link 0 (base) "
                         "first, comma-separated")
    return names


def parse_options(items: list[str] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UmarmError(f"--mocap-option {item!r}: expected KEY=VALUE (e.g. interface_ip=192.168.1.5)")
        out[key] = value
    return out


def mock_rigid_bodies(names: tuple[str, ...], body_poses: np.ndarray) -> str:
    """The mock backend's ``rigid_bodies`` option for these poses: ``name(x,y,z,qw,qx,qy,qz);...``
    (libmotioncapture's mock holds them still; its floats are 32-bit)."""
    rows = zip(names, body_poses, strict=True)
    return ";".join(f"{n}({','.join(f'{v:.9g}' for v in pose)})" for n, pose in rows)


def mock_config(preset: str, names: tuple[str, ...], arm: ArmModel, offsets: MarkerOffsets | None) -> str:
    """The hanging arm's bodies (with ``offsets``: markers placed so) for the mock backend."""
    if preset != "hanging":
        raise UmarmError(f"mock preset {preset!r}: expected one of {', '.join(MOCK_PRESETS)}")
    links = hanging_link_poses(arm)
    return mock_rigid_bodies(names, links if offsets is None else apply_offsets(links, offsets))


def hanging_link_poses(arm: ArmModel) -> np.ndarray:
    """(7, 7) link poses at q = 0 (the morphology's home frames)."""
    home = arm.chain.home_frames
    return np.hstack([home[:, :3, 3], np.array([rotation_to_quaternion_wxyz(F[:3, :3]) for F in home])])


# ---------------------------------------------------------------------------------------------- client
class MocapClient:
    """libmotioncapture behind a reader thread: :meth:`next` returns (arrival s, (7, 7) poses) or None."""

    def __init__(self, kind: str, config: dict[str, str], bodies: tuple[str, ...],
                 clock: Callable[[], float] = time.monotonic) -> None:
        try:
            import motioncapture
        except ImportError:
            raise UmarmError("umarm pose-bridge needs the motioncapture package: pip install 'umarm[mocap]' "
                             "(or pip install motioncapture)") from None
        try:
            self._mc = motioncapture.connect(kind, config)
        except RuntimeError as exc:
            raise UmarmError(f"--mocap {kind}: cannot connect ({exc}); config {config}") from None
        self.bodies = bodies
        self.clock = clock
        self.missing: dict[str, int] = {}
        self._queue: queue.Queue[tuple[float, np.ndarray]] = queue.Queue(maxsize=64)
        self._stop = threading.Event()
        self.error = ""
        self._thread = threading.Thread(target=self._read, name="mocap-reader", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        nan = np.full(7, np.nan)
        try:
            while not self._stop.is_set():
                self._mc.waitForNextFrame()
                t = self.clock()
                found = self._mc.rigidBodies
                rows = []
                for name in self.bodies:
                    rb = found.get(name)
                    if rb is None:
                        self.missing[name] = self.missing.get(name, 0) + 1
                        rows.append(nan)
                        continue
                    r = rb.rotation
                    rows.append(np.concatenate([np.asarray(rb.position, dtype=float), [r.w, r.x, r.y, r.z]]))
                try:
                    self._queue.put_nowait((t, np.array(rows)))
                except queue.Full:  # the main thread is behind: the newest sample matters, drop the oldest
                    self._queue.get_nowait()
                    self._queue.put_nowait((t, np.array(rows)))
        except Exception as exc:  # the SDK's own error, reported by the main thread
            self.error = f"mocap client stopped: {exc}"

    def next(self, timeout_s: float) -> tuple[float, np.ndarray] | None:
        if self.error:
            raise UmarmError(self.error)
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the reader after its current frame and wait for it: the SDK object must not be torn down
        under a thread still inside ``waitForNextFrame`` (the C++ runtime aborts the process)."""
        self._stop.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise UmarmError(f"mocap client: no frame for {timeout_s:g} s while stopping (the SDK is blocked "
                             "waiting for the mocap system)")


class PoseSender:
    """Datagrams to the host's ``--pose`` address (loopback or a private network, as the host accepts)."""

    def __init__(self, url: str) -> None:
        self.address = parse_pose_url(url)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, frame: MocapFrame) -> None:
        self._sock.sendto(encode(frame), self.address)

    def close(self) -> None:
        self._sock.close()


# ---------------------------------------------------------------------------------------------- calibration
def write_calibration(path: str | Path, arm: ArmModel, bodies: tuple[str, ...], offsets: MarkerOffsets,
                      samples: int, spread: dict[str, float]) -> None:
    pos, rot = offsets_as_parts(offsets)
    lines = ["# umarm pose-bridge calibration: each body's marker frame in its link's frame, recorded at",
             "# the hanging pose (q = 0). Written by umarm pose-bridge --calibrate; read by --calibration.",
             "[calibration]", f'arm = "{arm.morph.name}"', f"samples = {samples}",
             f"position_spread_m = {spread['position_m']:.6g}",
             f"rotation_spread_rad = {spread['rotation_rad']:.6g}", ""]
    for k, name in enumerate(bodies):
        lines += ["[[body]]", f'name = "{name}"', f"link = {k}",
                  "position_m = [" + ", ".join(f"{v:.17g}" for v in pos[k]) + "]",
                  "rotation_wxyz = [" + ", ".join(f"{v:.17g}" for v in rot[k]) + "]", ""]
    Path(path).write_text("\n".join(lines), encoding="utf-8")


def load_calibration(path: str | Path, arm: ArmModel, bodies: tuple[str, ...]) -> MarkerOffsets:
    p = Path(path)
    data = read_toml(p, "calibration")
    head = data.get("calibration")
    if not isinstance(head, dict) or head.get("arm") != arm.morph.name:
        got = head.get("arm") if isinstance(head, dict) else None
        raise ConfigError(f"{p}: calibration.arm = {got!r}, expected {arm.morph.name!r} (the --arm of this "
                          "bridge; record a calibration with --calibrate)")
    extra = set(data) - {"calibration", "body"}
    if extra:
        raise ConfigError(f"{p}: unknown section(s) {sorted(extra)}: expected [calibration] and [[body]]")
    rows = data.get("body")
    if not isinstance(rows, list) or len(rows) != N_LINKS:
        raise ConfigError(f"{p}: body: expected {N_LINKS} [[body]] tables (links 0..6), got "
                          f"{len(rows) if isinstance(rows, list) else 0}")
    pos, rot = np.empty((N_LINKS, 3)), np.empty((N_LINKS, 4))
    for k, row in enumerate(rows):
        where = f"{p}: body[{k}]"
        if not isinstance(row, dict) or set(row) != {"name", "link", "position_m", "rotation_wxyz"}:
            raise ConfigError(f"{where}: expected exactly name, link, position_m, rotation_wxyz")
        if row["link"] != k or row["name"] != bodies[k]:
            raise ConfigError(f"{where}: name {row['name']!r} link {row['link']!r}, expected {bodies[k]!r} "
                              f"link {k} (the --bodies of this bridge, in link order)")
        for key, n, out in (("position_m", 3, pos), ("rotation_wxyz", 4, rot)):
            v = row[key]
            if not (isinstance(v, list) and len(v) == n and all(is_finite_number(x) for x in v)):
                raise ConfigError(f"{where}.{key} = {v!r}: expected {n} finite numbers")
            out[k] = v
        if abs(np.linalg.norm(rot[k]) - 1.0) > 1e-6:
            raise ConfigError(f"{where}.rotation_wxyz = {row['rotation_wxyz']!r}: expected a unit quaternion")
    return offsets_from_parts(pos, rot)


# ---------------------------------------------------------------------------------------------- the bridge
@dataclass
class BridgeStats:
    frames: int = 0
    sent: int = 0
    refused: dict[str, int] = field(default_factory=dict)  # reason -> samples
    max_twist_rad: list[float] = field(default_factory=lambda: [0.0] * (N_LINKS - 1))
    last_q: list[float] = field(default_factory=list)
    started_s: float = 0.0
    ended_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        span = max(self.ended_s - self.started_s, 1e-9)
        return {"frames": self.frames, "sent": self.sent, "refused": dict(self.refused),
                "rate_hz": round(self.frames / span, 2) if self.frames > 1 else 0.0,
                "max_twist_deg": [round(math.degrees(x), 4) for x in self.max_twist_rad],
                "last_q_rad": [round(x, 6) for x in self.last_q]}


class Bridge:
    """Frames in, datagrams out; refusals logged on change (not one line per frame at 100 Hz)."""

    def __init__(self, client: MocapClient, reconstructor: JointReconstructor, sender: PoseSender | None,
                 max_twist_rad: float, log: Callable[[str], None] | None = None) -> None:
        self.client = client
        self.rec = reconstructor
        self.sender = sender
        self.max_twist_rad = max_twist_rad
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.stats = BridgeStats()
        self.sequence = 0
        self._last_reason = ""
        self.stop_requested = False

    def _refuse(self, reason: str, key: str) -> None:
        self.stats.refused[key] = self.stats.refused.get(key, 0) + 1
        if reason != self._last_reason:
            self.log(f"umarm pose-bridge: q not sent: {reason}")
        self._last_reason = reason

    def handle(self, t_s: float, poses: np.ndarray) -> None:
        seq = self.sequence
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF  # refused samples consume a number too
        self.stats.frames += 1
        untracked = [self.client.bodies[k] for k in range(N_LINKS) if not np.all(np.isfinite(poses[k]))]
        if untracked:
            self._refuse(f"bodies not tracked: {', '.join(untracked)}", "untracked")
            return
        r = self.rec.reconstruct(poses)
        tw = np.abs(r.twist)
        self.stats.max_twist_rad = np.maximum(self.stats.max_twist_rad, tw).tolist()
        j, worst = r.worst_twist()
        if worst > self.max_twist_rad:
            self._refuse(f"joint {j} twists {math.degrees(worst):.2f} deg about the link axis (bound "
                         f"{math.degrees(self.max_twist_rad):g} deg; a U-joint cannot twist: marker slip "
                         f"or bodies {self.client.bodies[j]}/{self.client.bodies[j + 1]} assigned wrong?)",
                         f"twist_joint_{j}")
            return
        if self._last_reason:
            self.log("umarm pose-bridge: q sent again")
            self._last_reason = ""
        self.stats.last_q = r.q.tolist()
        if self.sender is not None:
            self.sender.send(MocapFrame(sequence=seq, timestamp_us=round(t_s * 1e6), q=r.q,
                                        tip_pose=r.tip_pose, link_poses=r.link_poses,
                                        flags=FLAG_Q | FLAG_TIP | FLAG_LINKS))
            self.stats.sent += 1

    def run(self, duration_s: float = math.inf, frames: int | None = None) -> BridgeStats:
        clock = self.client.clock
        self.stats.started_s = start = clock()
        quiet_since = start
        while not self.stop_requested and clock() - start < duration_s and \
                (frames is None or self.stats.frames < frames):
            got = self.client.next(timeout_s=0.1)
            now = clock()
            if got is None:
                if now - quiet_since >= QUIET_S:
                    self.log(f"umarm pose-bridge: no mocap frame for {now - quiet_since:.1f} s")
                    quiet_since = now
                continue
            quiet_since = now
            self.handle(*got)
        self.stats.ended_s = clock()
        return self.stats


def record_calibration(client: MocapClient, arm: ArmModel, samples: int,
                       timeout_s: float = 10.0) -> tuple[MarkerOffsets, dict[str, float]]:
    """``samples`` frames of the hanging arm -> offsets, and how much the bodies moved meanwhile."""
    got: list[np.ndarray] = []
    deadline = client.clock() + timeout_s
    while len(got) < samples and client.clock() < deadline:
        frame = client.next(timeout_s=0.1)
        if frame is None:
            continue
        poses = frame[1]
        missing = [client.bodies[k] for k in range(N_LINKS) if not np.all(np.isfinite(poses[k]))]
        if missing:
            raise UmarmError(f"--calibrate: bodies not tracked: {', '.join(missing)} (every link must be "
                             "seen at the hanging pose)")
        got.append(poses)
    if len(got) < samples:
        raise UmarmError(f"--calibrate: {len(got)} of {samples} frames in {timeout_s:g} s (is the mocap "
                         "system streaming?)")
    stack = np.array(got)
    offsets = calibrate(arm, stack)
    spread = {"position_m": float(np.ptp(stack[:, :, :3], axis=0).max()),
              "rotation_rad": float(2 * np.ptp(stack[:, :, 4:], axis=0).max())}
    return offsets, spread
