"""Task files (TOML): a tip trajectory plus a compliance schedule, validated up front.

Why validate everything at load time: a task is read before any node is started, so a typo or an
inconsistent schedule must stop the program with a message naming the field (exit 2), never surface
as a NaN pressure target in the middle of a run.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from host.fields import Fields, read_toml
from host.tasks.compliance import BUILTIN_PROFILES, ComplianceSchedule, Profile
from host.tasks.trajectory import PLANES, Figure8, Hold, PointToPoint, Trajectory
from umarm_errors import ConfigError

MAX_TIP_SPEED_M_S = 0.5  # far above the arm's pneumatic bandwidth; beyond it a task is a typo


@dataclass(frozen=True)
class Task:
    name: str
    description: str
    trajectory: Trajectory
    compliance: ComplianceSchedule
    duration_s: float
    source: str

    @property
    def scored_from_s(self) -> float:
        """Start of the window the run's figures cover: after the settle and the lead-in (the figure-8
        with its profile switching, as the paper scores it); 0 for a task without them."""
        traj = self.trajectory
        return float(getattr(traj, "settle_s", 0.0) + getattr(traj, "lead_in_s", 0.0))

    def x_d(self, t: np.ndarray | float, origin: np.ndarray) -> np.ndarray:
        return self.trajectory.sample(t, np.asarray(origin, float))

    def c_d(self, t: float) -> tuple[np.ndarray, np.ndarray, str]:
        return self.compliance.target(t)


def shipped_tasks() -> dict[str, Path]:
    """Example tasks shipped with the package (name -> path), so ``--task figure8`` works anywhere."""
    folder = resources.files("host.tasks")
    return {Path(str(p)).stem: Path(str(p)) for p in folder.iterdir() if str(p).endswith(".toml")}


def resolve_task_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    shipped = shipped_tasks()
    if name_or_path in shipped:
        return shipped[name_or_path]
    raise ConfigError(
        f"task {name_or_path!r}: no such file, expected a .toml path or one of the shipped tasks "
        f"({', '.join(sorted(shipped))})"
    )


def load_task(name_or_path: str | Path) -> Task:
    path = resolve_task_path(str(name_or_path))
    return parse_task(read_toml(path, "task"), str(path))


def parse_task(table: dict, source: str) -> Task:
    top = Fields(table, source)
    top.reject_unknown(["task", "trajectory", "compliance"])
    meta = top.sub("task")
    meta.reject_unknown(["name", "description", "duration_s"])
    traj = _trajectory(top.sub("trajectory", required=True))
    duration = meta.number("duration_s", default=traj.duration_s, lo=0.0, lo_open=True)
    schedule = _schedule(top.sub("compliance"), duration)
    task = Task(
        name=meta.string("name", default=Path(source).stem),
        description=meta.string("description", default=""),
        trajectory=traj,
        compliance=schedule,
        duration_s=duration,
        source=source,
    )
    _check_speed(task, source)
    return task


def _xyz(f: Fields, key: str) -> tuple[float, float, float] | None:
    if not f.has(key):
        return None
    v = f.vector(key, 3)
    return (v[0], v[1], v[2])


def _trajectory(f: Fields) -> Trajectory:
    kind = f.string("kind", choices=["hold", "point_to_point", "figure8"])
    if kind == "hold":
        f.reject_unknown(["kind", "duration_s", "position_m", "offset_m"])
        return Hold(
            duration_s=f.number("duration_s", lo=0.0, lo_open=True),
            position=_xyz(f, "position_m"),
            offset=_xyz(f, "offset_m") or (0.0, 0.0, 0.0),
        )
    if kind == "point_to_point":
        f.reject_unknown(["kind", "waypoints", "relative", "hold_s"])
        wps = f.subs("waypoints")
        if not wps:
            raise f.fail("waypoints", [], "at least one [[trajectory.waypoints]] with at_s and position_m")
        times, pts = [], []
        for w in wps:
            w.reject_unknown(["at_s", "position_m"])
            t = w.number("at_s", lo=0.0, lo_open=True)
            if times and t <= times[-1]:
                raise w.fail("at_s", t, f"a time after the previous waypoint's {times[-1]:g} s")
            times.append(t)
            pts.append(_xyz(w, "position_m") or w.vector("position_m", 3))
        return PointToPoint(
            times_s=tuple(times),
            points=tuple(pts),
            relative=f.boolean("relative", True),
            hold_s=f.number("hold_s", default=0.0, lo=0.0),
        )
    f.reject_unknown(
        [
            "kind",
            "amplitude_m",
            "period_s",
            "cycles",
            "plane",
            "center_m",
            "center_offset_m",
            "lead_in_s",
            "settle_s",
        ]
    )
    amp = f.vector("amplitude_m", 2, lo=0.0)
    if f.has("center_m") and f.has("center_offset_m"):
        raise ConfigError(
            f"{f.source}: trajectory has both center_m and center_offset_m; give one (absolute centre, or "
            "offset from the start tip)"
        )
    return Figure8(
        amplitude_m=(amp[0], amp[1]),
        period_s=f.number("period_s", lo=0.0, lo_open=True),
        cycles=f.number("cycles", lo=0.0, lo_open=True),
        plane=f.string("plane", default="xy", choices=list(PLANES)),
        center=_xyz(f, "center_m"),
        center_offset=_xyz(f, "center_offset_m") or (0.0, 0.0, 0.0),
        lead_in_s=f.number("lead_in_s", default=0.0, lo=0.0),
        settle_s=f.number("settle_s", default=0.0, lo=0.0),
    )


def _profile(name: str, f: Fields) -> Profile:
    f.reject_unknown(["stiffness_n_per_m"])
    k = f.vector("stiffness_n_per_m", None, lo=0.0, lo_open=True)
    if len(k) not in (2, 3):
        raise f.fail("stiffness_n_per_m", k, "2 (x, y; z free) or 3 (x, y, z) positive stiffnesses in N/m")
    return Profile(name, (k[0], k[1], k[2] if len(k) == 3 else None))


def _schedule(f: Fields, duration: float) -> ComplianceSchedule:
    f.reject_unknown(["profiles", "schedule", "sequence", "switch_every_s", "start_s", "blend_s"])
    profiles = dict(BUILTIN_PROFILES)
    pf = f.sub("profiles")
    for name in list(pf.keys()):
        profiles[name] = _profile(name, pf.sub(name))

    def lookup(owner: Fields, key: str, name: str) -> Profile:
        if name not in profiles:
            raise owner.fail(key, name, f"a profile name, one of {', '.join(sorted(profiles))}")
        return profiles[name]

    blend = f.number("blend_s", default=0.0, lo=0.0)
    has_list, has_seq = f.has("schedule"), f.has("sequence")
    if has_list and has_seq:
        raise ConfigError(
            f"{f.source}: compliance has both schedule and sequence; give one ([[compliance.schedule]] "
            "entries, or sequence + switch_every_s)"
        )
    if has_seq:
        names = f.table["sequence"]
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise f.fail("sequence", names, "a non-empty array of profile names")
        period = f.number("switch_every_s", lo=0.0, lo_open=True)
        start = f.number("start_s", default=0.0, lo=0.0)
        times = [0.0]
        seq = [lookup(f, "sequence", names[0])]
        k, t = 1, start + period  # names[0] holds until the first half-loop after start_s ends
        while t < duration:
            seq.append(lookup(f, "sequence", names[k % len(names)]))
            times.append(t)
            t += period
            k += 1
        return ComplianceSchedule(tuple(times), tuple(seq), blend)
    entries = f.subs("schedule")
    if not entries:
        return ComplianceSchedule((0.0,), (BUILTIN_PROFILES["isotropic"],), blend)
    times, seq = [], []
    for e in entries:
        e.reject_unknown(["at_s", "profile"])
        t = e.number("at_s", lo=0.0)
        if not times and t != 0.0:
            raise e.fail(
                "at_s", t, "0 for the first schedule entry (the target must be defined from the start)"
            )
        if times and t <= times[-1]:
            raise e.fail("at_s", t, f"a time after the previous entry's {times[-1]:g} s")
        times.append(t)
        seq.append(lookup(e, "profile", e.string("profile")))
    return ComplianceSchedule(tuple(times), tuple(seq), blend)


def _check_speed(task: Task, source: str) -> None:
    """Reject trajectories that would demand an absurd tip speed (usually a unit mistake: mm as m)."""
    t = np.linspace(0.0, task.duration_s, 2001)
    x = task.x_d(t, np.zeros(3))
    v = np.linalg.norm(np.diff(x, axis=0), axis=1) / np.diff(t)
    vmax = float(v.max()) if v.size else 0.0
    if vmax > MAX_TIP_SPEED_M_S:
        raise ConfigError(
            f"{source}: trajectory asks for a tip speed of {vmax:.2f} m/s, expected at most "
            f"{MAX_TIP_SPEED_M_S} m/s (amplitudes are in metres, periods in seconds)"
        )
