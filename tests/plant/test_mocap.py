"""Mocap datagram layout, the seeded emulation, and the loopback UDP path."""

import contextlib
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.pose_format import HEADER_SIZE, MAGIC, MocapFormatError, MocapFrame, datagram_size, decode, encode
from host.pose_source import PoseSource
from plant.mocap_emulation import MocapConfig, MocapEmulator
from plant.mocap_udp import MocapSender
from umarm_errors import UmarmError


def _frame(seq: int = 7) -> MocapFrame:
    rng = np.random.default_rng(seq)
    return MocapFrame(sequence=seq, timestamp_us=123_456_789_012, q=rng.normal(size=12),
                      tip_pose=rng.normal(size=7), link_poses=rng.normal(size=(7, 7)))


def test_roundtrip_is_bit_exact_and_layout_is_as_documented() -> None:
    f = _frame()
    data = encode(f)
    assert len(data) == datagram_size() == 32 + 8 * (12 + 7 + 49)
    assert data[:4] == MAGIC
    assert struct.unpack_from("<HHIQHH", data, 4) == (1, 7, 7, 123_456_789_012, 12, 7)
    assert struct.unpack_from("<d", data, HEADER_SIZE)[0] == f.q[0]
    g = decode(data)
    assert (g.sequence, g.timestamp_us) == (7, 123_456_789_012)
    np.testing.assert_array_equal(g.q, f.q)
    np.testing.assert_array_equal(g.tip_pose, f.tip_pose)
    np.testing.assert_array_equal(g.link_poses, f.link_poses)


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda d: b"XXXX" + d[4:], "magic"),
    (lambda d: d[:4] + struct.pack("<H", 9) + d[6:], "version 9"),
    (lambda d: d[:-8], "bytes, expected"),
    (lambda d: d[:10], "shorter"),
])
def test_malformed_datagrams_are_named(mutate, match) -> None:
    with pytest.raises(MocapFormatError, match=match):
        decode(mutate(encode(_frame())))


def _run_emulator(cfg: MocapConfig, seconds: float = 2.0, dt: float = 1e-3):
    emu = MocapEmulator(cfg)
    delivered = []
    for k in range(round(seconds / dt) + 1):
        t = k * dt
        q = np.full(12, t)
        emu.offer(t, q, np.r_[0, 0, -1, 1, 0, 0, 0], np.tile([0.0, 0, 0, 1, 0, 0, 0], (7, 1)))
        delivered += [(t, f) for f in emu.due(t)]
    return emu, delivered


def test_emulator_rate_latency_and_noise() -> None:
    cfg = MocapConfig(rate_hz=120, latency_s=0.004, latency_jitter_s=0.0, noise_q_rad=0.0, noise_pos_m=0.0,
                      noise_rot_rad=0.0, dropout_prob=0.0)
    emu, got = _run_emulator(cfg)
    assert emu.sampled == pytest.approx(2.0 * 120, abs=1)
    stamps = np.array([f.timestamp_us for _, f in got]) * 1e-6
    assert np.allclose(np.diff(stamps), 1 / 120, atol=1e-3)  # the 1 ms step quantises the 8.33 ms period
    lags = np.array([t - f.timestamp_s for t, f in got])
    assert np.all((lags >= 0.004 - 1e-9) & (lags < 0.005 + 1e-9))
    for _, f in got:  # noiseless: q equals the true value at the sample time
        np.testing.assert_allclose(f.q, f.timestamp_s, atol=1e-9)


def test_emulator_dropouts_and_noise_are_seeded() -> None:
    cfg = MocapConfig(dropout_prob=0.2, noise_q_rad=0.01, seed=3)
    emu_a, a = _run_emulator(cfg)
    _, b = _run_emulator(cfg)
    assert [f.sequence for _, f in a] == [f.sequence for _, f in b]
    np.testing.assert_array_equal(a[5][1].q, b[5][1].q)
    assert 0.1 < emu_a.dropped / emu_a.sampled < 0.3
    seqs = [f.sequence for _, f in a]
    in_flight = emu_a.sampled - emu_a.dropped - len(seqs)  # the last sample may still be under way
    assert in_flight in (0, 1) and len(set(seqs)) == len(seqs) and seqs == sorted(seqs)
    resid = np.concatenate([f.q - f.timestamp_s for _, f in a])
    assert 0.007 < resid.std() < 0.013
    # orientation noise: unit quaternions, rotated by ~noise_rot_rad from the identity
    quats = np.array([f.tip_pose[3:] for _, f in a])
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0)
    angle = 2 * np.arccos(np.clip(np.abs(quats[:, 0]), 0, 1))
    assert 0.001 < np.sqrt(np.mean(angle**2) / 3) < 0.003


def test_bad_config_names_the_field() -> None:
    with pytest.raises(UmarmError, match="dropout_prob"):
        MocapConfig(dropout_prob=1.5)


def _poll_until(source: PoseSource, seq: int, timeout_s: float = 1.0) -> None:
    """Poll until sample ``seq`` is the newest (loopback delivery is fast but not synchronous)."""
    deadline = time.monotonic() + timeout_s
    while source.sequence != seq and time.monotonic() < deadline:
        source.poll()
        time.sleep(0.001)


def test_udp_loopback_to_the_host_pose_source_counts_gaps_and_stale_frames() -> None:
    source = PoseSource("udp://127.0.0.1:0", clock=time.monotonic)
    try:
        with MocapSender(port=source.port) as sender:
            for seq in (0, 1, 4):  # 2 and 3 lost on the way ...
                sender.send(_frame(seq))
            _poll_until(source, 4)
            sender.send(_frame(3))  # ... then 3 arrives late
            sender.send(_frame(5))
            _poll_until(source, 5)
            assert source.datagrams == 5 and source.stale_datagrams == 1 and source.missing == 2
            sent = _frame(5)
            np.testing.assert_array_equal(source.q, sent.q)
            np.testing.assert_array_equal(source.frame.link_poses, sent.link_poses)
            assert source.frame.timestamp_us == sent.timestamp_us == source.timestamp_us
            sender.send(_frame(6))
            sender.send(_frame(7))
            _poll_until(source, 7)
            assert source.sequence == 7 and source.missing == 2 and source.bad_datagrams == 0
    finally:
        source.close()


def test_sender_refuses_non_loopback_addresses() -> None:
    with pytest.raises(UmarmError, match="loopback"):
        MocapSender(host="192.168.1.10")
    with pytest.raises(UmarmError, match="numeric"):
        MocapSender(host="example.com")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=700))
def test_arbitrary_bytes_decode_or_raise_the_format_error(data: bytes) -> None:
    with contextlib.suppress(MocapFormatError):  # anything else (struct.error, ValueError) fails
        decode(data)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 575), st.integers(0, 255))
def test_any_single_byte_corruption_of_the_header_is_caught_or_harmless(pos: int, value: int) -> None:
    data = bytearray(encode(_frame()))
    data[pos] = value
    try:
        g = decode(bytes(data))
    except MocapFormatError:
        assert pos < 24  # only magic, version and the sizes can make a frame invalid
        return
    assert g.q.shape == (12,) and g.link_poses.shape == (7, 7)
