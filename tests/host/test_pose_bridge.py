"""``umarm pose-bridge`` on libmotioncapture's mock backend: the real client library, its real frames.

The mock backend holds the rigid bodies its ``rigid_bodies`` option names still, at 100 Hz and in
float32, so the tests give it the poses to hold: the hanging arm (``mock:hanging``), an arm at a
non-zero q with markers offset at random, an arm with a slipped marker. What the bridge sends is read
by the host's own ``PoseSource``.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from host.geometry import quaternion_wxyz_to_rotation, rotation_to_quaternion_wxyz
from host.joint_reconstruction import MarkerOffsets, apply_offsets
from host.model import ArmModel, load_arm
from host.pose_bridge import DEFAULT_BODIES, load_calibration, mock_rigid_bodies
from host.pose_source import PoseSource
from tools.cli import main
from umarm_errors import ConfigError

pytest.importorskip("motioncapture")  # the test extra installs it; the import contract runs without

ARM = load_arm("baseline")
F32 = 2e-6  # the mock's float32 poses: ~1e-7 relative, a few 1e-6 rad after the differences


def _link_poses(arm: ArmModel, q: np.ndarray) -> np.ndarray:
    frames = arm.pose(q).link_frames
    return np.hstack([frames[:, :3, 3], np.array([rotation_to_quaternion_wxyz(F[:3, :3]) for F in frames])])


def _offsets(seed: int) -> MarkerOffsets:
    rng = np.random.default_rng(seed)
    return MarkerOffsets(rotation=quaternion_wxyz_to_rotation(rng.normal(size=(7, 4))),
                         position_m=rng.uniform(-0.05, 0.05, (7, 3)))


def _bridge(*extra: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["pose-bridge", "--arm", "baseline", *extra])
    out, err = capsys.readouterr()
    return code, out, err


def test_mock_hanging_sends_q_zero_datagrams_with_sequence_and_timestamps(
        capsys: pytest.CaptureFixture[str]) -> None:
    rx = PoseSource("udp://127.0.0.1:0", clock=lambda: 0.0)
    try:
        code, out, _ = _bridge("--mocap", "mock:hanging", "--pose", f"udp://127.0.0.1:{rx.port}",
                               "--duration", "0.3", "--json", capsys=capsys)
        assert rx.poll()
        f, stats = rx.frame, rx.stats()
    finally:
        rx.close()
    assert code == 0
    summary = json.loads(out)
    assert summary["sent"] == summary["frames"] >= 15 and summary["refused"] == {}
    assert stats["datagrams"] == summary["sent"] and stats["bad_datagrams"] == 0 and stats["missing"] == 0
    assert stats["last_sequence"] == summary["sent"] - 1
    assert np.abs(f.q).max() < F32
    assert f.timestamp_us > 0 and np.all(np.isfinite(f.link_poses))
    assert np.abs(f.tip_pose[:3] - ARM.tip_position(np.zeros(12))).max() < 1e-5


def test_calibrate_records_random_marker_offsets_and_calibration_applies_them(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    true = _offsets(21)
    hanging = mock_rigid_bodies(DEFAULT_BODIES, apply_offsets(_link_poses(ARM, np.zeros(12)), true))
    cal = tmp_path / "cal.toml"
    code, out, _ = _bridge("--mocap", "mock:hanging", "--mocap-option", f"rigid_bodies={hanging}",
                           "--calibrate", str(cal), "--samples", "5", capsys=capsys)
    assert code == 0 and str(cal) in out
    assert tomllib.loads(cal.read_text())["calibration"]["samples"] == 5
    found = load_calibration(cal, ARM, DEFAULT_BODIES)
    assert np.abs(found.rotation - true.rotation).max() < 1e-5
    assert np.abs(found.position_m - true.position_m).max() < 1e-5
    # the same markers on an arm bent at q: uncalibrated it twists (refused), calibrated it is q
    q = np.random.default_rng(22).uniform(-0.5, 0.5, 12)
    bent = mock_rigid_bodies(DEFAULT_BODIES, apply_offsets(_link_poses(ARM, q), true))
    for calibration, expect_q in ((None, False), (cal, True)):
        rx = PoseSource("udp://127.0.0.1:0", clock=lambda: 0.0)
        try:
            args = ["--mocap", "mock:hanging", "--mocap-option", f"rigid_bodies={bent}", "--pose",
                    f"udp://127.0.0.1:{rx.port}", "--duration", "0.2", "--json"]
            code, out, err = _bridge(*args, *(["--calibration", str(calibration)] if calibration else []),
                                     capsys=capsys)
            rx.poll()
        finally:
            rx.close()
        assert code == 0
        summary = json.loads(out)
        if expect_q:
            assert summary["sent"] == summary["frames"] > 5
            assert np.abs(rx.q - q).max() < 1e-4
        else:
            assert summary["sent"] == 0 and rx.q is None
            assert "twists" in err and "bound 3 deg" in err


def test_a_slipped_marker_is_refused_naming_the_joint_and_its_bodies(
        capsys: pytest.CaptureFixture[str]) -> None:
    links = _link_poses(ARM, np.zeros(12))
    c, s = np.cos(np.radians(2.5)), np.sin(np.radians(2.5))  # half of 5 deg: w, z of a z-rotation
    links[6, 3:] = [c, 0.0, 0.0, s]  # link 6 turned 5 deg about its own axis (home frame is identity)
    bodies = mock_rigid_bodies(DEFAULT_BODIES, links)
    code, out, err = _bridge("--mocap", "mock:hanging", "--mocap-option", f"rigid_bodies={bodies}",
                             "--pose", "udp://127.0.0.1:9", "--duration", "0.2", "--json", capsys=capsys)
    assert code == 0
    summary = json.loads(out)
    assert summary["sent"] == 0 and summary["refused"] == {"twist_joint_5": summary["frames"]}
    assert summary["max_twist_deg"][5] == pytest.approx(5.0, abs=1e-3)
    assert "joint 5 twists 5.00 deg" in err and "link5/link6" in err
    assert err.count("q not sent") == 1  # logged once, not once per frame


def test_an_untracked_body_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    bodies = mock_rigid_bodies(DEFAULT_BODIES[:6], _link_poses(ARM, np.zeros(12))[:6])
    code, out, err = _bridge("--mocap", "mock:hanging", "--mocap-option", f"rigid_bodies={bodies}",
                             "--pose", "udp://127.0.0.1:9", "--duration", "0.2", "--json", capsys=capsys)
    assert code == 0 and json.loads(out)["sent"] == 0 and "bodies not tracked: link6" in err


@pytest.mark.parametrize(("argv", "message"), [
    (["--mocap", "kinect:1.2.3.4", "--pose", "udp://127.0.0.1:9"], "KIND one of vicon"),
    (["--mocap", "mock:walking", "--pose", "udp://127.0.0.1:9"], "pose preset: hanging"),
    (["--mocap", "mock:hanging", "--bodies", "a,b,c", "--pose", "udp://127.0.0.1:9"], "7 distinct"),
    (["--mocap", "mock:hanging", "--pose", "udp://8.8.8.8:9"], "loopback or a private network"),
    (["--mocap", "mock:hanging"], "--pose udp://ADDRESS:PORT is required"),
    (["--mocap", "mock:hanging", "--pose", "udp://127.0.0.1:9", "--max-twist-deg", "0"],
     "expected a number > 0"),
])
def test_bad_arguments_are_one_line_errors(argv: list[str], message: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = _bridge(*argv, capsys=capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_a_bad_calibration_file_names_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "cal.toml"
    bad.write_text('[calibration]\narm = "s_curve"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"cal\.toml: calibration\.arm = 's_curve', expected 'baseline'"):
        load_calibration(bad, ARM, DEFAULT_BODIES)
    rows = "".join(f'[[body]]\nname = "link{k}"\nlink = {k}\nposition_m = [0, 0, 0]\n'
                   f'rotation_wxyz = [{2 if k == 3 else 1}, 0, 0, 0]\n' for k in range(7))
    bad.write_text('[calibration]\narm = "baseline"\n' + rows, encoding="utf-8")
    with pytest.raises(ConfigError, match=r"body\[3\]\.rotation_wxyz = \[2, 0, 0, 0\]: expected a unit"):
        load_calibration(bad, ARM, DEFAULT_BODIES)
