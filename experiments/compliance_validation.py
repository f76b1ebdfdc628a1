"""The paper's simulated compliance validation: prescribed tip forces in, settled displacements out.

Protocol (paper, "Simulated Compliance Validation"): for each case a random feasible pressure target is
held (ideal pressure sources, or the node emulators' regulators); the arm settles; then for each of
``directions`` force directions sampled around the model's local compliance ellipse a small constant tip
force is applied, the arm settles again, and the simulated tip displacement is compared with
dx_model = C_x f of the model at the settled state (q measured in the plant, p the target, gravity
stiffness included because the plant has gravity).

Choices, and why:
- Random feasible target: a random posture q* (within ``q_spread`` of the joint limits) and random
  leading pressures; the model's trailing relation gives the 24 pressures that hold q*. The target is
  kept only if every pressure is inside its limits and K_q(q*, p) is positive definite, so the case
  has a stable rest posture the arm can reach.
- Force directions: unit directions in the plane of the two largest principal compliances (for a
  hanging arm the third, axial, one is orders of magnitude smaller), all of one magnitude chosen so
  that the largest model displacement is ``displacement_m``: small enough to stay linear, large
  against the settling tolerance.
- Settling aid: the joint damping is raised by ``damping_factor`` during the experiment. Viscous
  damping changes how the arm gets to rest, never where it rests, and the morphology's lightly damped
  sway would otherwise need ~5x longer to settle. Joint friction stays as in the morphology.
- The displacement is the mean tip position over a short window after settling minus the unloaded
  mean, so regulator pressure ripple averages out.
- The force directions are applied one after another without unloading in between: the unloaded
  rest posture is unique, so it is measured once per case.

Pure computation (no printing, no files); ``tools/cmd_validate_compliance.py`` is the CLI.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from bench.node_coupling import RegulatedPlant, build_nodes_to_tolerance
from host.model import LEADING_MUSCLES, N_AXES, ArmModel
from plant.arm_plant import ArmPlant
from plant.mismatch import PlantMismatch
from umarm_errors import UmarmError

GOAL_MEAN_RELATIVE_ERROR = 0.05
SOURCES = ("ideal", "regulators")


@dataclass(frozen=True)
class ValidationConfig:
    cases: int = 5
    directions: int = 8
    seed: int = 0
    source: str = "ideal"  # "ideal" pressure sources or the node "regulators"
    q_spread: float = 0.4  # random postures within this fraction of the joint limits
    leading_kpa: tuple[float, float] = (120.0, 280.0)  # range of the random leading pressures
    pressure_margin_kpa: float = 10.0  # keep every pressure this far inside its limits
    displacement_m: float = 0.003  # largest model displacement of a case's force set
    damping_factor: float = 5.0
    timestep_s: float = 0.002
    settle_window_s: float = 0.1  # settled when two consecutive window means of the tip ...
    tip_tol_m: float = 2e-7  # ... differ by less than this
    average_s: float = 0.1  # the tip position is the mean over this long after settling
    min_settle_s: float = 0.0  # never call the tip settled sooner than this after a force change ...
    min_initial_settle_s: float = 0.0  # ... or than this after a new pressure target (arm starts at q = 0)
    max_settle_s: float = 60.0
    # the emulated arm built to tolerance (plant.mismatch); None: the plant is exactly the model
    mismatch: PlantMismatch | None = None

    @classmethod
    def for_source(cls, source: str, **overrides: object) -> ValidationConfig:
        """Defaults that suit the pressure source, then ``overrides``.

        Regulators: the pressure ripple of the nodes (sensor noise through the PID, ~0.04 kPa rms) moves
        the tip by ~50 um rms at 1 Hz, so the forces are larger (10 mm largest displacement, still 1 % of
        the arm's length), the settling windows longer and the displacement a 3 s average.
        """
        base: dict[str, object] = {"source": source}
        if source == "regulators":
            base.update(displacement_m=0.010, settle_window_s=1.0, tip_tol_m=1e-4, average_s=3.0,
                        min_settle_s=4.0, min_initial_settle_s=10.0, max_settle_s=30.0)
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        checks = {
            "cases": self.cases >= 1, "directions": self.directions >= 1,
            "source": self.source in SOURCES, "q_spread": 0.0 <= self.q_spread < 1.0,
            "leading_kpa": 0 <= self.leading_kpa[0] < self.leading_kpa[1],
            "displacement_m": 0 < self.displacement_m <= 0.05, "damping_factor": self.damping_factor > 0,
            "settle_window_s": self.settle_window_s >= self.timestep_s, "tip_tol_m": self.tip_tol_m > 0,
            "average_s": self.average_s >= self.timestep_s, "max_settle_s": self.max_settle_s > 0,
            "min_settle_s": self.min_settle_s >= 0, "min_initial_settle_s": self.min_initial_settle_s >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise UmarmError(f"validate-compliance: {name} = {getattr(self, name)!r} is not allowed "
                                 f"(cases, directions >= 1; source one of {', '.join(SOURCES)}; "
                                 "0 <= q_spread < 1; 0 < displacement_m <= 0.05)")


@dataclass
class DirectionResult:
    force_N: list[float]  # noqa: N815 (JSON key fixed by the issue)
    dx_sim_m: list[float]
    dx_model_m: list[float]
    relative_error: float


@dataclass
class CaseResult:
    pressures_kPa: list[float]  # noqa: N815 (JSON key fixed by the issue)
    q: list[float]
    q_target: list[float]
    tip_m: list[float]
    principal_compliance_m_per_N: list[float]  # noqa: N815 (ascending)
    plane: list[list[float]]  # the two principal directions the forces span (largest first)
    settle_time_s: float
    settled: bool  # False if a settle hit max_settle_s (regulators only: ripple-limited)
    directions: list[DirectionResult] = field(default_factory=list)

    @property
    def mean_relative_error(self) -> float:
        return float(np.mean([d.relative_error for d in self.directions]))


@dataclass
class ValidationResult:
    arm: str
    source: str
    seed: int
    cases: list[CaseResult]
    goal: float = GOAL_MEAN_RELATIVE_ERROR
    plant: str | dict = "nominal"  # the mismatch the plant was built with (plant.mismatch), if any

    @property
    def mean_relative_error(self) -> float:
        return float(np.mean([d.relative_error for c in self.cases for d in c.directions]))

    @property
    def max_relative_error(self) -> float:
        return float(np.max([d.relative_error for c in self.cases for d in c.directions]))

    @property
    def passed(self) -> bool:
        return self.mean_relative_error <= self.goal

    def to_dict(self) -> dict:
        cases = []
        for c in self.cases:
            d = asdict(c)
            d["mean_relative_error"] = c.mean_relative_error
            cases.append(d)
        return {"arm": self.arm, "source": self.source, "seed": self.seed, "plant": self.plant,
                "cases": cases,
                "mean_relative_error": self.mean_relative_error,
                "max_relative_error": self.max_relative_error, "goal": self.goal, "passed": self.passed}


def random_feasible_target(arm: ArmModel, rng: np.random.Generator, cfg: ValidationConfig,
                           max_tries: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """(q*, p): random pressures within limits whose stable rest posture (with gravity) is q*."""
    margin = cfg.pressure_margin_kpa * 1e3
    lo, hi = arm.p_min + margin, arm.p_max - margin
    u_lo = np.maximum(cfg.leading_kpa[0] * 1e3, lo[LEADING_MUSCLES])
    u_hi = np.minimum(cfg.leading_kpa[1] * 1e3, hi[LEADING_MUSCLES])
    for _ in range(max_tries):
        q = rng.uniform(cfg.q_spread * arm.q_min, cfg.q_spread * arm.q_max)
        u = rng.uniform(u_lo, u_hi)
        p = arm.trailing_pressures(q, u)
        if np.all(p >= lo) and np.all(p <= hi) and np.linalg.eigvalsh(arm.stiffness(q, p))[0] > 0:
            return q, p
    raise UmarmError(f"validate-compliance: no feasible random pressure target in {max_tries} tries "
                     f"(leading {cfg.leading_kpa} kPa, q_spread {cfg.q_spread}); widen the ranges")


def force_directions(C_x: np.ndarray, n: int, displacement_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(forces (n, 3), plane (2, 3)): n equal-magnitude forces around the two largest principal axes."""
    w, V = np.linalg.eigh(C_x)
    e1, e2 = V[:, 2], V[:, 1]
    theta = 2.0 * np.pi * np.arange(n) / n
    units = np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2
    return units * (displacement_m / w[2]), np.vstack([e1, e2])


class _Bench:
    """The plant and whatever drives its chambers, behind one ``advance`` callable."""

    def __init__(self, arm: ArmModel, cfg: ValidationConfig) -> None:
        self.plant = ArmPlant(arm, timestep_s=cfg.timestep_s, mismatch=cfg.mismatch)
        self.plant.set_joint_losses(damping=self.plant.morph.joint_damping * cfg.damping_factor)
        self.nodes = RegulatedPlant(self.plant) if cfg.source == "regulators" else None
        if self.nodes is not None and self.plant.built is not None:
            build_nodes_to_tolerance(self.nodes.coupled.bank, self.plant.built)
        self.advance: Callable[[], None] = self.nodes.step if self.nodes else self.plant.step
        self.cfg = cfg

    def hold(self, p: np.ndarray) -> None:
        self.plant.reset(np.zeros(N_AXES), p)
        if self.nodes is not None:
            self.nodes.hold(p)
        else:
            self.plant.set_ideal_pressures(p)

    def _mean_tip(self, duration_s: float) -> np.ndarray:
        """Step for duration_s; the mean tip position over it (and the mean q, kept in ``mean_q``)."""
        n = max(1, round(duration_s / self.plant.dt))
        acc = np.zeros(3)
        acc_q = np.zeros(N_AXES)
        data = self.plant.data
        for _ in range(n):
            self.advance()
            acc += self.plant.tip_position()
            acc_q += data.qpos
        self.mean_q = acc_q / n
        return acc / n

    def settle(self, min_s: float) -> tuple[float, np.ndarray, bool]:
        """(settle time, mean tip position over the averaging window, whether the criterion was met).

        Window means rather than joint speeds: with regulators the pressure ripple keeps the tip moving
        by tens of micrometres forever, while the window mean converges. Hitting ``max_settle_s`` is an
        error with ideal sources (nothing should keep the arm moving) and is recorded with regulators
        (the ripple can keep two window means apart by more than the tolerance by chance).
        """
        c = self.cfg
        t0 = self.plant.time
        if min_s > 0:
            self._mean_tip(min_s)
        prev = self._mean_tip(c.settle_window_s)
        settled = True
        while True:
            mean = self._mean_tip(c.settle_window_s)
            if np.linalg.norm(mean - prev) < c.tip_tol_m:
                break
            if self.plant.time - t0 > c.max_settle_s:
                if self.nodes is None:
                    raise UmarmError(f"validate-compliance: the tip did not settle within {c.max_settle_s} s "
                                     f"(window means still move {np.linalg.norm(mean - prev):.2e} m > "
                                     f"{c.tip_tol_m:.1e} m)")
                settled = False
                break
            prev = mean
        t = self.plant.time - t0
        if c.average_s > c.settle_window_s:
            mean = self._mean_tip(c.average_s)
        return t, mean, settled


def run_validation(arm: ArmModel, cfg: ValidationConfig | None = None,
                   progress: Callable[[int, CaseResult], None] | None = None) -> ValidationResult:
    cfg = cfg or ValidationConfig()
    rng = np.random.default_rng(cfg.seed)
    bench = _Bench(arm, cfg)
    plant = bench.plant
    cases = []
    for k in range(cfg.cases):
        q_target, p = random_feasible_target(arm, rng, cfg)
        bench.hold(p)
        plant.set_tip_force(np.zeros(3))
        t_settle, x0, ok = bench.settle(cfg.min_initial_settle_s)
        q = bench.mean_q
        state = arm.evaluate(q, p, gravity=True)
        forces, plane = force_directions(state.C_x, cfg.directions, cfg.displacement_m)
        case = CaseResult(pressures_kPa=(p * 1e-3).tolist(), q=q.tolist(), q_target=q_target.tolist(),
                          tip_m=x0.tolist(), principal_compliance_m_per_N=state.principal_compliance.tolist(),
                          plane=plane.tolist(), settle_time_s=t_settle, settled=ok)
        for f in forces:
            plant.set_tip_force(f)
            _, x, ok = bench.settle(cfg.min_settle_s)
            case.settled = case.settled and ok
            dx_sim = x - x0
            dx_model = state.C_x @ f
            err = float(np.linalg.norm(dx_sim - dx_model) / np.linalg.norm(dx_model))
            case.directions.append(DirectionResult(f.tolist(), dx_sim.tolist(), dx_model.tolist(), err))
        plant.set_tip_force(np.zeros(3))
        cases.append(case)
        if progress is not None:
            progress(k, case)
    built = plant.built
    return ValidationResult(arm.morph.name, cfg.source, cfg.seed, cases,
                            plant="nominal" if built is None else built.summary())
