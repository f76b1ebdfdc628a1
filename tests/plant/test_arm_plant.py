"""The MuJoCo plant against the arm model it is generated from: geometry, forces, statics, chambers."""

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from experiments.compliance_validation import ValidationConfig, random_feasible_target
from host.model import N_AXES, N_MUSCLES, ArmModel, builtin_arms, load_arm
from plant.arm_plant import ArmPlant
from umarm_errors import UmarmError


@pytest.fixture
def plant(arm: ArmModel) -> ArmPlant:
    return ArmPlant(arm)


def test_mjcf_is_generated_from_the_morphology(arm: ArmModel, plant: ArmPlant) -> None:
    m = plant.model
    assert (m.nbody, m.njnt, m.nq) == (8, 12, 12)  # world + 7 links, 12 hinges
    np.testing.assert_allclose(m.body_mass[1:], [lk.mass_kg for lk in arm.morph.links])
    np.testing.assert_allclose(m.jnt_range[:, 0], arm.q_min)
    np.testing.assert_allclose(m.jnt_range[:, 1], arm.q_max)
    np.testing.assert_allclose(m.dof_damping, arm.morph.joint_damping)
    np.testing.assert_allclose(m.dof_frictionloss, arm.morph.joint_friction)
    np.testing.assert_allclose(m.opt.gravity, arm.morph.gravity_m_s2)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    for k, link in enumerate(arm.morph.links):  # principal inertia: same eigenvalues as the file's tensor
        np.testing.assert_allclose(np.sort(m.body_inertia[k + 1]), np.linalg.eigvalsh(link.inertia_kg_m2),
                                   rtol=1e-9)


@pytest.mark.parametrize("name", builtin_arms())
def test_forward_kinematics_matches_the_model(name: str) -> None:
    arm = load_arm(name)
    plant = ArmPlant(arm)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(arm.q_min, arm.q_max)
        plant.reset(q)
        pose = arm.pose(q)
        np.testing.assert_allclose(plant.tip_position(), pose.tip, atol=1e-12)
        np.testing.assert_allclose(plant.link_poses()[:, :3], pose.link_frames[:, :3, 3], atol=1e-12)
        np.testing.assert_allclose(plant.data.xipos[1:], pose.com, atol=1e-12)
        R = Rotation.from_quat(plant.link_poses()[:, 3:], scalar_first=True).as_matrix()
        np.testing.assert_allclose(R, pose.link_frames[:, :3, :3], atol=1e-12)


def test_gravity_and_muscle_torques_match_the_model(arm: ArmModel, plant: ArmPlant) -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(0.5 * arm.q_min, 0.5 * arm.q_max)
    p = rng.uniform(arm.p_min, arm.p_max)
    plant.reset(q)
    # MuJoCo's bias force at rest is minus the gravity torque.
    np.testing.assert_allclose(-plant.data.qfrc_bias, arm.gravity_torque(q), atol=1e-10)
    tau, tension = plant.muscles.torques(q, p)
    np.testing.assert_allclose(tau, arm.actuator_torque(q, p), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tension, arm.muscle_tensions(q, p), rtol=1e-12)


def test_muscles_of_one_ujoint_never_act_on_another(plant: ArmPlant) -> None:
    q = np.full(N_AXES, 0.3)
    for j in range(6):
        p = np.zeros(N_MUSCLES)
        p[4 * j:4 * j + 4] = [300e3, 50e3, 250e3, 100e3]
        tau, _ = plant.muscles.torques(q, p)
        others = np.delete(np.arange(N_AXES), [2 * j, 2 * j + 1])
        assert np.all(tau[others] == 0.0)
        assert np.all(np.abs(tau[[2 * j, 2 * j + 1]]) > 0.1)


def test_tip_force_is_applied_at_the_tip_point(arm: ArmModel, plant: ArmPlant) -> None:
    q = np.full(N_AXES, 0.2)
    plant.reset(q)
    f = np.array([0.3, -0.2, 0.5])
    plant.set_tip_force(f)
    # What MuJoCo makes of xfrc_applied (a wrench at the tip link's CoM) in joint space.
    applied = np.zeros(plant.model.nv)
    body = plant._tip_body
    xf = plant.data.xfrc_applied[body]
    d = plant.data
    mujoco.mj_applyFT(plant.model, d, xf[:3].copy(), xf[3:].copy(), d.xipos[body], body, applied)
    np.testing.assert_allclose(applied, arm.external_torque(q, f), atol=1e-12)


def _settle_at(arm: ArmModel, p: np.ndarray, f: np.ndarray | None = None) -> tuple[ArmPlant, np.ndarray]:
    plant = ArmPlant(arm)
    plant.set_joint_losses(damping=5 * arm.morph.joint_damping)
    plant.set_ideal_pressures(p)
    if f is not None:
        plant.set_tip_force(f)
    plant.settle(max_time_s=40.0, qvel_tol=1e-6)
    return plant, plant.q


def test_settled_posture_matches_the_model_equilibrium(arm: ArmModel) -> None:
    """Given pressures, the plant comes to rest where the model's equilibrium solver says (1e-3 rad)."""
    rng = np.random.default_rng(7)
    for _ in range(2):
        _, p = random_feasible_target(arm, rng, ValidationConfig(q_spread=0.5))
        q_model = arm.equilibrium_q(p)
        _, q_sim = _settle_at(arm, p)
        assert np.max(np.abs(q_sim - q_model)) < 1e-3
        assert np.max(np.abs(q_model)) > 0.05  # a real posture, not the trivial q = 0


def test_settled_posture_with_tip_force_matches_the_model(arm: ArmModel) -> None:
    _, p0 = arm.default_state()
    f = np.array([1.5, -1.0, 0.0])
    q_model = arm.equilibrium_q(p0, tip_force=f)
    _, q_sim = _settle_at(arm, p0, f)
    assert np.max(np.abs(q_sim - q_model)) < 1e-3
    assert np.max(np.abs(q_model)) > 0.03


def test_sealed_chambers_compress_as_muscles_contract(arm: ArmModel, plant: ArmPlant) -> None:
    """Valves shut (zero flow): p V = const per chamber (isothermal), so the shortening muscle's pressure
    rises and the lengthening one's falls, which is the pneumatic stiffness of a sealed muscle."""
    q0, p0 = arm.default_state()
    plant.reset(q0, p0)
    plant.use_valves()
    plant.set_tip_force(np.array([2.0, 0.0, 0.0]))
    pv0 = plant.chambers.absolute_pa * plant.chamber_volume_m3
    for _ in range(200):
        plant.step()  # mdot None = valves closed
    np.testing.assert_allclose(plant.chambers.absolute_pa * plant.chamber_volume_m3, pv0, rtol=1e-12)
    dv = plant.chamber_volume_m3 - arm.muscle_volumes(q0)
    dp = plant.chamber_gauge_pa - p0
    moved = np.abs(dv) > 1e-9
    assert moved.sum() >= 2
    assert np.all(np.sign(dp[moved]) == -np.sign(dv[moved]))


def test_ideal_source_holds_pressure_while_the_arm_moves(arm: ArmModel, plant: ArmPlant) -> None:
    _, p0 = arm.default_state()
    plant.set_ideal_pressures(p0)
    plant.set_tip_force(np.array([1.0, 1.0, 0.0]))
    for _ in range(200):
        plant.step()
    assert np.max(np.abs(plant.q)) > 0.01
    np.testing.assert_allclose(plant.chamber_gauge_pa, p0, atol=1e-6)


def test_lockstep_is_deterministic(arm: ArmModel) -> None:
    runs = []
    for _ in range(2):
        plant = ArmPlant(arm)
        plant.set_ideal_pressures(np.random.default_rng(3).uniform(50e3, 350e3, N_MUSCLES))
        for _ in range(300):
            plant.step()
        runs.append(plant.q)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_bad_inputs_raise_clear_errors(arm: ArmModel, plant: ArmPlant) -> None:
    with pytest.raises(UmarmError, match="pressures: expected 24"):
        plant.set_ideal_pressures(np.zeros(23))
    with pytest.raises(UmarmError, match="tip force"):
        plant.set_tip_force(np.array([np.nan, 0, 0]))
    with pytest.raises(UmarmError, match="timestep_s"):
        ArmPlant(arm, timestep_s=0.1)
    with pytest.raises(UmarmError, match="integrator"):
        ArmPlant(arm, integrator="leapfrog")
    plant.use_valves()
    with pytest.raises(UmarmError, match="mdot_kg_s must be 24"):
        plant.step(np.zeros(12))
    with pytest.raises(UmarmError, match="no such morphology"):
        ArmPlant("/nonexistent/arm.toml")


def test_joint_limit_is_a_stiff_stop(arm: ArmModel, plant: ArmPlant) -> None:
    """The unreachable-node fault: one muscle of a pair regulated at full pressure, every other chamber
    vented. The joint swings into its limit and stays within 0.02 rad of it (MuJoCo's default soft limit
    let it through by 0.07 rad, stretching the antagonist towards zero volume)."""
    q0, p0 = arm.default_state()
    plant.reset(q0, p0)
    plant.use_valves()
    target = np.zeros(N_MUSCLES)
    target[0] = 400e3  # pair 0 "+": drives q[0] positive
    q_peak = 0.0
    for _ in range(1500):  # 3 s
        plant.step(np.clip(2e-8 * (target - plant.chamber_gauge_pa), -2e-3, 1e-3))  # a crude regulator
        q_peak = max(q_peak, plant.q[0])
    assert q_peak > arm.q_max[0] - 0.01  # it did reach the limit
    assert q_peak < arm.q_max[0] + 0.02
    assert plant.chamber_volume_m3[1] > 0.15 * arm.muscle_volumes(np.zeros(N_AXES))[1]


def test_chamber_volume_never_goes_flat(arm: ArmModel, plant: ArmPlant) -> None:
    """Beyond the joint limits the ideal McKibben volume goes to zero and negative (L -> B); the chamber
    keeps a floor of 10 % of its q = 0 volume, so a sealed chamber's pressure stays bounded."""
    from host.model.mckibben import volume
    from plant.muscle_drive import VOLUME_FLOOR_FRACTION

    drive = plant.muscles
    v_home = drive.volumes(np.zeros(N_AXES))
    q = np.full(N_AXES, 1.2)  # far past the 0.7 rad limits
    ideal = volume(drive.lengths(q), drive.B, drive.N)
    assert ideal.min() < 0.0
    np.testing.assert_allclose(drive.volumes(q).min(), VOLUME_FLOOR_FRACTION * v_home.min())
    # inside the limits the floor changes nothing
    q_lim = np.tile(arm.q_max[:2], 6)
    np.testing.assert_array_equal(drive.volumes(q_lim), volume(drive.lengths(q_lim), drive.B, drive.N))
    # a sealed chamber forced there: p V = const, so at most 1 / VOLUME_FLOOR_FRACTION times its pressure
    plant.reset(np.zeros(N_AXES), 200e3)
    plant.use_valves()
    p_abs0 = plant.chambers.absolute_pa
    plant.data.qpos[:] = q
    plant.step()
    assert np.all(np.isfinite(plant.chamber_gauge_pa))
    assert np.all(plant.chambers.absolute_pa <= p_abs0 * v_home / drive.volume_floor_m3 * (1 + 1e-9))


def test_divergence_raises_instead_of_continuing(arm: ArmModel) -> None:
    """MuJoCo resets the state on a huge acceleration and carries on; the plant raises, naming it."""
    from plant.arm_plant import PlantDivergedError

    plant = ArmPlant(arm)
    plant.set_ideal_pressures(np.r_[1e14, np.zeros(N_MUSCLES - 1)])  # finite, absurd
    with pytest.raises(PlantDivergedError, match="huge joint acceleration"):
        for _ in range(10):
            plant.step()
    plant = ArmPlant(arm)
    plant.use_valves()
    with pytest.raises(PlantDivergedError, match="non-finite chamber pressure"):
        plant.step(np.full(N_MUSCLES, np.nan))
