"""Plant + the 24 node emulators: firmware reached over DBC frames, valves filling the plant's chambers."""

import numpy as np

from bench.node_coupling import NodeDrivenPlant, RegulatedPlant
from dbc.names import NmtCommand, NodeState
from host.model import ArmModel
from plant.arm_plant import ArmPlant


def test_regulators_hold_the_target_pressures_in_the_moving_chambers(arm: ArmModel) -> None:
    plant = ArmPlant(arm)
    _, p0 = arm.default_state()
    target = p0 + np.linspace(-60e3, 60e3, 24)  # unbalanced on purpose: the arm moves while filling
    rp = RegulatedPlant(plant)
    rp.hold(target)
    for _ in range(1000):  # 2 s
        rp.step()
    assert set(rp.coupled.bank.states) == {NodeState.OPERATIONAL}
    assert np.max(np.abs(plant.q)) > 0.02
    # within the target quantisation (0.5 kPa/bit) plus sensor offset and ripple
    assert np.max(np.abs(plant.chamber_gauge_pa - target)) < 2.0e3
    assert rp.frames_from_nodes > 24 * 250  # NODE_STATUS per SYNC at 150 Hz, plus heartbeats


def test_without_a_host_the_nodes_keep_their_valves_shut(arm: ArmModel) -> None:
    plant = ArmPlant(arm)
    _, p0 = arm.default_state()
    plant.reset(None, p0)
    coupled = NodeDrivenPlant(plant)
    plant.set_tip_force(np.array([1.0, 0.0, 0.0]))
    pv0 = plant.chambers.absolute_pa * plant.chamber_volume_m3
    for _ in range(250):
        coupled.step()
    assert NodeState.OPERATIONAL not in coupled.bank.states
    np.testing.assert_allclose(plant.chambers.absolute_pa * plant.chamber_volume_m3, pv0, rtol=1e-9)
    assert any(m.arbitration_id >= 0x700 for m in coupled.drain())  # heartbeats still go out


def test_plant_with_nodes_is_deterministic_in_lockstep(arm: ArmModel) -> None:
    """Sensor noise, clock drift and phase offsets are seeded: two runs are bitwise identical."""
    _, p0 = arm.default_state()
    runs = []
    for _ in range(2):
        plant = ArmPlant(arm)
        rp = RegulatedPlant(plant)
        rp.hold(p0 + 20e3)
        for _ in range(300):
            rp.step()
        runs.append((plant.q, plant.chamber_gauge_pa))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_cyclic_targets_options_and_no_burst_after_a_pause() -> None:
    """auto_start off sends no NMT; pressures None sends SYNC only; missed cycles are skipped, not bursted."""
    from bench.node_coupling import CyclicTargets
    from dbc.names import NMT, SYNC
    from dbc.protocol import load_protocol

    proto = load_protocol()
    ids = {name: proto.message(name).frame_id for name in (NMT, SYNC)}
    pre_op = [NodeState.PRE_OPERATIONAL] * 24
    auto = CyclicTargets(proto, rate_hz=100.0)
    assert [m.arbitration_id for m in auto.due(0.0, pre_op)][:2] == [ids[NMT], ids[SYNC]]
    quiet = CyclicTargets(proto, rate_hz=100.0, auto_start=False)
    quiet.set_pressures(None)
    assert [m.arbitration_id for m in quiet.due(0.0, pre_op)] == [ids[SYNC]]
    quiet.set_pressures(np.full(24, 100e3))
    assert len(quiet.due(0.001, pre_op)) == 0  # between cycles
    # Nobody asked for 55 ms: one cycle at 0.055 s, then the 10 ms grid again (0.06 s), not a catch-up.
    sent = [t for t in np.arange(0.055, 0.0805, 0.001) if quiet.due(float(t), pre_op)]
    np.testing.assert_allclose(sent, [0.055, 0.06, 0.07, 0.08])
    start = quiet.nmt(NmtCommand.START, 0.1)
    assert start.arbitration_id == ids[NMT]
