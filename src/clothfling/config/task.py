"""Rewards, coverage and the FlingEnv itself (configures ``clothfling.task``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

from clothfling.config.checks import check_choice, check_range
from clothfling.config.material import MaterialCfg
from clothfling.config.motion import DmpCfg, ProbeCfg, RobotCfg
from clothfling.config.registry import Entry, pick
from clothfling.config.sim import ClothCfg, SimCfg


@dataclass(frozen=True)
class RewardCfg:
    """Terminal reward weights (paper Eq. 16: 1, 1, 10, 15) and the safety penalty (``task.rewards``)."""

    w_area: float = 1.0
    """gamma_a: weight of r_area, the sum of the 6 corner-to-corner distances (Eq. 12)."""
    w_height: float = 1.0
    """gamma_h: weight of r_height = 1 / (1 + mean particle height [m]) (Eq. 13)."""
    w_corner_x: float = 10.0
    """gamma_x: weight of r_corner-x, the free corners' mean x beyond x_origin [m] (Eq. 14)."""
    w_direction: float = 15.0
    """gamma_d: weight of r_direction, free minus grasped corners' mean x [m] (Eq. 15)."""
    safety_penalty: float = 5.0
    """Subtracted once if any control step breaks the gripper-distance band or min height."""
    gripper_distance_band: tuple[float, float] = (0.65, 0.75)
    """Allowed distance between the two TCPs [m] (inclusive); the cloth is 0.7 m wide."""
    gripper_min_height: float = 0.02
    """Lowest allowed TCP height above the ground [m]; a Panda's fingertips reach ~1-2 cm."""
    divergence_penalty: float = 10.0
    """Reward given instead of r_T to an env whose simulation diverged (then it is reset): -this."""
    x_origin: float = 0.0
    """x of the robot base frame used by corner-x and direction rewards [m] (world)."""

    def __post_init__(self) -> None:
        for name in (
            "w_area",
            "w_height",
            "w_corner_x",
            "w_direction",
            "safety_penalty",
            "divergence_penalty",
        ):
            check_range(f"reward.{name}", getattr(self, name), 0.0, 1e4)
        lo, hi = self.gripper_distance_band
        check_range("reward.gripper_distance_band[0]", lo, 0.0, 5.0)
        check_range("reward.gripper_distance_band[1]", hi, lo, 5.0, lo_open=True)
        check_range("reward.gripper_min_height", self.gripper_min_height, 0.0, 0.5)
        check_range("reward.x_origin", self.x_origin, -10.0, 10.0)


@dataclass(frozen=True)
class CoverageCfg:
    """Top-down coverage raster (``clothfling.task.coverage``)."""

    cell: float = 0.0025
    """Raster cell size [m] (<= 5 mm); outline error <= perimeter * cell / 2: ~0.7 % at 0.7 x 0.45 m."""
    ground_band: float = 0.015
    """A triangle counts as on the ground if all its vertices are at z <= this [m]. ~4 cloth thicknesses
    (4 mm): a resting sheet sits at ~1 thickness, a fold's upper layer at ~2-3, wrinkles add a few mm.
    Keep it below ``RewardCfg.gripper_min_height`` (20 mm) so a still-held edge is not counted."""
    max_extent: float = 8.0
    """Largest raster extent per env and axis [m]; only a diverged cloth spans more (then it is clipped)."""

    def __post_init__(self) -> None:
        check_range("coverage.cell", self.cell, 0.0005, 0.005)
        check_range("coverage.ground_band", self.ground_band, 0.0, 0.2, lo_open=True)
        check_range("coverage.max_extent", self.max_extent, 0.1, 100.0)
        check_range("coverage.max_extent", self.max_extent, None, 16384 * self.cell)  # <= 2^14 cells/axis


Method = Literal["full", "static-start", "single-length"]
METHODS: tuple[str, ...] = ("full", "static-start", "single-length")
LimitsMode = Literal["time-scale", "velocity", "off"]
LIMITS_MODES: tuple[str, ...] = ("time-scale", "velocity", "off")
Observation = Literal["probe", "oracle"]


@dataclass(frozen=True)
class EnvCfg:
    """FlingEnv: one step is one whole placement episode."""

    num_envs: int = 64
    method: Method = "full"
    """full (varying lengths + probing), static-start (zero probing obs), single-length (0.7 x 0.7)."""
    probe_mode: Literal["once", "resample"] = "once"
    """once: lengths and probing obs fixed at the start (the paper); resample: redraw every K episodes."""
    resample_every: int = 50
    """K for probe_mode=resample [episodes]."""
    episode_s: float = 3.0
    """Placement episode length [s]."""
    release: bool = True
    """Open the grippers at the end of the trajectory and let the cloth settle."""
    settle_s: float = 0.5
    """Settling time after release [s]."""
    limits: LimitsMode = "time-scale"
    """Panda joint limits in the loop (``robot.retime``). time-scale: every placement is checked with
    ``robot.feasibility`` (joint position, velocity, acceleration at the control rate) and an
    infeasible one is slowed down where it is too fast until it passes; the path is kept, each env's
    episode grows by its added time (3.0 s commanded: median 4.4-4.6 s, longest 5.8-7.7 s on 512 random
    actions; a batch runs as long as its longest env, ~1.6x the frames for 8 envs). velocity: the same
    with joint position and velocity only (acceleration unbounded), what a PhysX articulation enforces
    (a maximum joint velocity, no acceleration limit: docs/physics.md); its placements may break the
    real Panda's acceleration limit, which eval and export report. off: the DMP runs as commanded
    whatever the arms could do. Chosen by measurement: the zero
    action and 512 of 512 random actions (std 0.5 and 1) break the limits (zero action: velocity 2.9x,
    acceleration 7.6x), so a rejection penalty would give every early action the same reward."""
    limits_speedup: float = 1.0
    """With limits = time-scale or velocity: let placements run this many times as fast as the robot's
    limits (joint velocity limits x it, acceleration x its square). 1: the robot's own limits, which
    evaluation and export always check. > 1 only as a training curriculum's relaxation
    (``TrainCfg.limits_curriculum_start``), which ends at 1."""
    max_time_scale: float = 0.0
    """With limits = time-scale: reject every placement that would run more than this many times as
    long as commanded (0: never). A rejected placement is not run: the arms stand still for the
    commanded time, then release, and the episode gets the safety penalty (``EpisodeResult.rejected``).
    Why: a batch runs as long as its slowest env, and rare actions need huge slow-downs (one of 432
    CEM samples at std 1.5 on the fling box needed 84x: a 251 s placement, which held the other 431)."""
    seed: int = 0
    """Seed for cloth lengths, materials and everything random in the env."""
    observation: Observation = "probe"
    """probe: the paper's 92-dim observation; oracle: the same plus the true length and material of
    each env (6 more dims, ``task.observations.oracle_features``), the bound on what probing could
    give (issue 19's ablation)."""
    material: MaterialCfg = field(default_factory=MaterialCfg)
    """Per-env materials: fixed (``cloth``'s, the paper) or randomised (``config.material``)."""
    cloth: ClothCfg = field(default_factory=ClothCfg)
    sim: SimCfg = field(default_factory=SimCfg)
    robot: RobotCfg = field(default_factory=RobotCfg)
    dmp: DmpCfg = field(default_factory=DmpCfg)
    probe: ProbeCfg = field(default_factory=ProbeCfg)
    reward: RewardCfg = field(default_factory=RewardCfg)
    coverage: CoverageCfg = field(default_factory=CoverageCfg)

    def __post_init__(self) -> None:
        check_range("env.num_envs", self.num_envs, 1, 1 << 20)
        check_choice("env.method", self.method, METHODS)
        check_choice("env.probe_mode", self.probe_mode, ("once", "resample"))
        check_range("env.resample_every", self.resample_every, 1, 1 << 30)
        check_range("env.episode_s", self.episode_s, 0.0, 30.0, lo_open=True)
        check_range("env.settle_s", self.settle_s, 0.0, 10.0)
        check_choice("env.limits", self.limits, LIMITS_MODES)
        check_range("env.limits_speedup", self.limits_speedup, 1.0, 100.0)
        if self.max_time_scale != 0.0:
            check_range("env.max_time_scale", self.max_time_scale, 1.0, 100.0)
        check_range("env.seed", self.seed, 0, 2**31 - 1)
        check_choice("env.observation", self.observation, ("probe", "oracle"))


def _single_material(env: EnvCfg) -> EnvCfg:
    return replace(env, method="full", material=replace(env.material, mode="single"))


def _oracle(env: EnvCfg) -> EnvCfg:
    return replace(env, method="full", observation="oracle")


def _paper_method(name: str) -> Callable[[EnvCfg], EnvCfg]:
    """The builder of the paper's method ``name``: ``env.method = name``."""
    return lambda env: replace(env, method=name)


METHOD_REGISTRY: dict[str, Entry] = {
    "full": Entry(
        _paper_method("full"), "the paper's method: probing observation, cloth lengths in [0.45, 0.70] m"
    ),
    "static-start": Entry(
        _paper_method("static-start"), "baseline: no probing, the probing observation zeroed"
    ),
    "single-length": Entry(_paper_method("single-length"), "baseline: trained on the 0.7 x 0.7 m cloth only"),
    "single-material": Entry(
        _single_material, "materials: trained on one material, evaluated on random ones"
    ),
    "oracle": Entry(_oracle, "materials: observes the true length and material"),
}
"""The one list of methods: the paper's three (``METHODS``) first, then issue 19's two on randomised
materials; each builder maps an ``EnvCfg`` to that method's. The CLI, ``clothfling config --list`` and
the docs read it (through ``clothfling.presets.REGISTRIES``)."""
ABLATIONS: tuple[str, ...] = tuple(METHOD_REGISTRY)
"""What ``--method`` may name."""
ABLATION_NOTES: dict[str, str] = {name: entry.description for name, entry in METHOD_REGISTRY.items()}
"""Each method's one line."""


def with_ablation(env: EnvCfg, name: str) -> EnvCfg:
    """``env`` set up as method ``name`` (``METHOD_REGISTRY``): a paper method sets ``env.method``;
    single-material trains on ``env.cloth``'s material and is evaluated on random ones; oracle observes
    the true length and material."""
    return pick("method", name, METHOD_REGISTRY).build(env)


def ablation_of(env: EnvCfg) -> str:
    """The ablation name of ``env`` (``with_ablation``'s inverse); stacked ones joined by '+'."""
    parts = [] if env.method == "full" else [env.method]
    parts += ["single-material"] if env.material.mode == "single" else []
    parts += ["oracle"] if env.observation == "oracle" else []
    return "+".join(parts) or "full"
