"""Tasks: tip trajectories and compliance schedules the host controller follows (TOML files)."""

from host.tasks.compliance import BUILTIN_PROFILES, ComplianceSchedule, Profile, unvec, vec
from host.tasks.spec import Task, load_task, parse_task, shipped_tasks

__all__ = [
    "BUILTIN_PROFILES",
    "ComplianceSchedule",
    "Profile",
    "Task",
    "load_task",
    "parse_task",
    "shipped_tasks",
    "unvec",
    "vec",
]
