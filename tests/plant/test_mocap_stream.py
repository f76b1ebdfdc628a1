"""The plant publishing mocap datagrams on loopback and the host's PoseSource receiving them."""

import time

import numpy as np

from host.model import ArmModel
from host.pose_source import PoseSource
from plant.arm_plant import ArmPlant
from plant.mocap_emulation import MocapConfig
from plant.mocap_stream import MocapStream
from plant.mocap_udp import MocapSender


def test_plant_state_arrives_over_udp_with_the_configured_rate_and_latency(arm: ArmModel) -> None:
    plant = ArmPlant(arm)
    plant.set_ideal_pressures(np.random.default_rng(0).uniform(100e3, 300e3, 24))
    cfg = MocapConfig(rate_hz=100.0, latency_s=0.01, latency_jitter_s=0.0, noise_q_rad=0.0, noise_pos_m=0.0,
                      noise_rot_rad=0.0, dropout_prob=0.0)
    truth = {}
    source = PoseSource("udp://127.0.0.1:0", clock=time.monotonic)
    frames = []
    try:
        with MocapSender(port=source.port) as sender:
            stream = MocapStream(plant, sender, cfg)
            for _ in range(250):  # 0.5 s
                plant.step()
                truth[round(plant.time * 1e6)] = (plant.q, plant.tip_position(), plant.link_poses())
                stream.after_step()
                if source.poll():  # loopback: a datagram sent is queued at once
                    frames.append(source.frame)
            deadline = time.monotonic() + 0.5
            while source.datagrams < sender.sent and time.monotonic() < deadline:
                if source.poll():
                    frames.append(source.frame)
    finally:
        source.close()
    assert 48 <= source.datagrams <= 50  # 100 Hz over 0.5 s, minus the last 10 ms still in flight
    assert source.missing == 0 and source.bad_datagrams == 0 and source.stale_datagrams == 0
    assert len(frames) >= 45  # nearly every sample seen on its own; the last one always
    for f in frames:
        q, tip, links = truth[f.timestamp_us]
        np.testing.assert_array_equal(f.q, q)
        np.testing.assert_array_equal(f.tip_pose[:3], tip)
        np.testing.assert_array_equal(f.link_poses, links)
    assert frames[-1].timestamp_s <= plant.time - 0.01 + 1e-9


def test_noise_and_dropouts_reach_the_reader_as_configured(arm: ArmModel) -> None:
    plant = ArmPlant(arm)
    cfg = MocapConfig(rate_hz=200.0, noise_q_rad=0.01, dropout_prob=0.3, seed=5)
    stream = MocapStream(plant, None, cfg)  # in-process delivery
    for _ in range(1000):
        plant.step()
        stream.after_step()
    got = stream.delivered
    emu = stream.emulator
    assert 0.2 < emu.dropped / emu.sampled < 0.4
    q_err = np.concatenate([f.q for f in got])  # the arm is at rest at q = 0 (no pressure, hanging)
    assert abs(q_err.std() - 0.01) < 0.001
