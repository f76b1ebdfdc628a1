"""Task files: the shipped examples load, the references are what the paper's tasks need, and bad files
fail with a message naming the file, the field and the value."""

from __future__ import annotations

import numpy as np
import pytest

from host.tasks import BUILTIN_PROFILES, load_task, parse_task, shipped_tasks, unvec, vec
from umarm_errors import ConfigError

ORIGIN = np.array([0.0, 0.0, -1.0])


def test_shipped_tasks_load() -> None:
    names = set(shipped_tasks())
    assert {"figure8", "whiteboard", "key_insertion"} <= names
    for name in names:
        task = load_task(name)
        assert task.duration_s > 0
        x = task.x_d(np.linspace(0.0, task.duration_s, 500), ORIGIN)
        assert np.all(np.isfinite(x))
        np.testing.assert_allclose(x[0], ORIGIN, atol=1e-12)  # every task starts where the arm is


def test_figure8_is_the_papers_benchmark() -> None:
    task = load_task("figure8")
    traj = task.trajectory
    # three loops, a profile switch every half loop, alternating x-soft/y-stiff and x-stiff/y-soft
    assert traj.cycles == 3
    switches = np.diff(task.compliance.times_s[1:])
    np.testing.assert_allclose(switches, traj.period_s / 2)
    names = [p.name for p in task.compliance.profiles]
    assert names[1:5] == ["x-stiff/y-soft", "x-soft/y-stiff", "x-stiff/y-soft", "x-soft/y-stiff"]
    # the path is periodic and stays in its plane around the start tip
    t0 = traj.settle_s + traj.lead_in_s
    a = task.x_d(np.array([t0 + 1.0]), ORIGIN)
    b = task.x_d(np.array([t0 + 1.0 + traj.period_s]), ORIGIN)
    np.testing.assert_allclose(a, b, atol=1e-12)
    x = task.x_d(np.linspace(traj.settle_s, task.duration_s, 4000), ORIGIN)
    np.testing.assert_allclose(x[:, 2], ORIGIN[2] + traj.center_offset[2])  # lifted off full stretch
    assert np.ptp(x[:, 0]) == pytest.approx(2 * traj.amplitude_m[0], rel=1e-3)
    assert np.ptp(x[:, 1]) == pytest.approx(2 * traj.amplitude_m[1], rel=1e-3)


def test_scalar_and_vector_sampling_agree() -> None:
    task = load_task("figure8")
    ts = np.linspace(0.0, task.duration_s, 97)
    vec_x = task.x_d(ts, ORIGIN)
    scal_x = np.array([task.x_d(float(t), ORIGIN) for t in ts])
    np.testing.assert_allclose(vec_x, scal_x, atol=1e-14)


def test_point_to_point_reaches_waypoints_with_zero_velocity() -> None:
    task = load_task("key_insertion")
    traj = task.trajectory
    for t, p in zip(traj.times_s, traj.points, strict=True):
        np.testing.assert_allclose(task.x_d(np.array([t]), ORIGIN)[0], ORIGIN + np.array(p), atol=1e-12)
        v = (task.x_d(np.array([t + 1e-4]), ORIGIN) - task.x_d(np.array([t - 1e-4]), ORIGIN)) / 2e-4
        assert np.linalg.norm(v) < 1e-3


def test_profiles_and_blending() -> None:
    task = load_task("key_insertion")
    C, w, name = task.c_d(0.0)
    assert name == "key-seat"
    np.testing.assert_allclose(np.diag(C)[:2], [1 / 8.5, 1 / 6.5])
    np.testing.assert_array_equal(w, [1, 1, 0, 1, 0, 0])  # z left free
    C_mid, _, _ = task.c_d(8.0 + task.compliance.blend_s / 2)
    C_end, _, name_end = task.c_d(8.0 + task.compliance.blend_s)
    assert name_end == "x-stiff/y-soft"
    assert C_end[0, 0] < C_mid[0, 0] < C[0, 0]  # x stiffens continuously through the blend
    np.testing.assert_allclose(unvec(vec(C_end)), C_end)
    assert set(BUILTIN_PROFILES) >= {"all-stiff", "all-soft", "x-soft/y-stiff", "x-stiff/y-soft"}


BAD = [
    ({"trajectory": {"kind": "spiral"}}, "trajectory.kind = 'spiral'"),
    ({"trajectory": {"kind": "hold"}}, "missing field 'trajectory.duration_s'"),
    ({"trajectory": {"kind": "hold", "duration_s": -1}}, "trajectory.duration_s = -1"),
    ({"trajectory": {"kind": "hold", "duration_s": 1, "speed": 2}}, "unknown field 'trajectory.speed'"),
    ({"trajectory": {"kind": "figure8", "amplitude_m": [0.1], "period_s": 5, "cycles": 1}}, "amplitude_m"),
    (
        {"trajectory": {"kind": "figure8", "amplitude_m": [100.0, 50.0], "period_s": 5, "cycles": 1}},
        "tip speed",
    ),
    (
        {
            "trajectory": {
                "kind": "point_to_point",
                "waypoints": [{"at_s": 2.0, "position_m": [0, 0, 0]}, {"at_s": 1.0, "position_m": [0, 0, 0]}],
            }
        },
        "waypoints[1].at_s",
    ),
    (
        {
            "trajectory": {"kind": "hold", "duration_s": 1},
            "compliance": {"schedule": [{"at_s": 0.0, "profile": "wobbly"}]},
        },
        "compliance.schedule[0].profile = 'wobbly'",
    ),
    (
        {
            "trajectory": {"kind": "hold", "duration_s": 1},
            "compliance": {"schedule": [{"at_s": 0.5, "profile": "all-soft"}]},
        },
        "compliance.schedule[0].at_s = 0.5",
    ),
    (
        {
            "trajectory": {"kind": "hold", "duration_s": 1},
            "compliance": {"profiles": {"mine": {"stiffness_n_per_m": [0.0, 5.0]}}},
        },
        "stiffness_n_per_m",
    ),
    (
        {"trajectory": {"kind": "hold", "duration_s": 1}, "compliance": {"sequence": ["all-soft"]}},
        "switch_every_s",
    ),
]


@pytest.mark.parametrize(("table", "needle"), BAD)
def test_bad_tasks_name_file_and_field(table: dict, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_task(table, "my_task.toml")
    msg = str(info.value)
    assert "my_task.toml" in msg
    assert needle in msg


def test_missing_and_malformed_files(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"no such file|does not exist"):
        load_task(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[trajectory\nkind = 'hold'\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_task(bad)


def test_unreachable_task_is_rejected() -> None:
    from host.model.arm import load_arm
    from host.tasks.reach import check_reachable

    arm = load_arm("baseline")
    start = arm.tip_position(np.zeros(12))
    for name in shipped_tasks():
        check_reachable(load_task(name), arm, start)  # the shipped tasks fit the baseline arm
    far = parse_task(
        {
            "trajectory": {
                "kind": "point_to_point",
                "relative": False,
                "waypoints": [{"at_s": 6.0, "position_m": [0.3, 0.0, -1.2]}],
            }
        },
        "far.toml",
    )
    with pytest.raises(
        ConfigError, match=r"far.toml: the tip target at t = 6.00 s.*expected at most its reach"
    ):
        check_reachable(far, arm, start)
    # a sideways move at the full-stretch height is outside the reach too (it needs a longer arm)
    flat = parse_task(
        {"trajectory": {"kind": "figure8", "amplitude_m": [0.1, 0.05], "period_s": 8, "cycles": 1}},
        "flat.toml",
    )
    with pytest.raises(ConfigError, match=r"flat\.toml"):
        check_reachable(flat, arm, start)
