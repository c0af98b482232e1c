"""Typed configuration for every layer, with units, and validation that names the field.

Each dataclass checks itself in ``__post_init__`` so that a bad value fails where it is made (the CLI,
a preset, a test), with the field name and the allowed range, instead of deep inside a kernel.
Presets (``clothfling.presets``) are values of these classes, not copies of code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal


class ConfigError(ValueError):
    """A configuration value outside its allowed range; the message names the field."""


def check_range(
    name: str,
    value: float,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Raise ``ConfigError`` naming ``name`` unless ``lo (<|<=) value (<|<=) hi``."""
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        left = "(" if lo_open or lo is None else "["
        right = ")" if hi_open or hi is None else "]"
        interval = f"{left}{lo_s}, {hi_s}{right}"
        raise ConfigError(f"{name} = {value!r} is out of range; allowed {interval}")


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    """Raise ``ConfigError`` naming ``name`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f"{name} = {value!r} is not allowed; choose one of {', '.join(choices)}")


def check_device(name: str, device: str) -> None:
    """Accept ``cpu``, ``cuda`` or ``cuda:N``."""
    if device in ("cpu", "cuda") or (device.startswith("cuda:") and device[5:].isdigit()):
        return
    raise ConfigError(f"{name} = {device!r} is not a device; allowed cpu, cuda, cuda:N")


@dataclass(frozen=True)
class ClothCfg:
    """Cloth geometry and material (SI units). Defaults: light cotton (see ``sim.materials``)."""

    width: float = 0.7
    """Cloth width along the grasped edge (world y) [m]."""
    length_min: float = 0.45
    """Shortest cloth length drawn (world x once laid) [m]."""
    length_max: float = 0.70
    """Longest cloth length drawn [m]."""
    spacing: float = 0.035
    """Target particle spacing [m]; 0.7 m / 0.035 m gives 21 particles across."""
    areal_density: float = 0.2
    """Mass per area [kg/m^2]; 0.2 is a light cotton sheet."""
    stretch_compliance: float = 1e-6
    """XPBD compliance of structural (edge) constraints [m/N]; 1/k of the paper's stretch 1e6."""
    shear_compliance: float = 5e-3
    """XPBD compliance of diagonal (shear) constraints [m/N]; 1/k of the paper's shear 200."""
    bend_compliance: float = 1.0
    """XPBD compliance of skip-one (bending) constraints [m/N]; why not 1/500: ``sim.materials``."""
    damping: float = 0.2
    """Velocity damping rate [1/s]: v <- v * exp(-damping * dt)."""
    thickness: float = 0.004
    """Cloth thickness = contact distance to the ground and between layers [m]."""
    friction: float = 0.5
    """Coulomb friction coefficient against the ground (cloth-on-table is 0.3-0.6)."""
    self_friction: float = 0.5
    """Coulomb friction between cloth layers in self-contact (cotton on cotton is ~0.4-0.6)."""
    drag: float = 1.2
    """Aerodynamic drag coefficient on the normal velocity component (flat plate C_d ~ 1.2)."""
    lift: float = 0.3
    """Aerodynamic lift/tangential coefficient."""
    air_density: float = 1.2
    """Air density [kg/m^3]; 0 switches aerodynamics off."""
    self_contact: bool = True
    """Cloth-cloth repulsion within ``thickness`` so folded layers never pass through each other."""
    self_contact_margin: float = 0.015
    """Extra search distance of the once-per-frame contact pair search [m]; layers approaching faster
    than margin / frame_dt (1.8 m/s at 120 Hz) may be missed."""
    self_contact_pairs: int = 8
    """Pair capacity per particle (point-triangle pairs kept per frame); overflow is counted."""

    def __post_init__(self) -> None:
        check_range("cloth.width", self.width, 0.0, 5.0, lo_open=True)
        check_range("cloth.length_min", self.length_min, 0.0, 5.0, lo_open=True)
        check_range("cloth.length_max", self.length_max, self.length_min, 5.0)
        check_range("cloth.spacing", self.spacing, 0.005, min(self.width, self.length_min) / 2)
        check_range("cloth.areal_density", self.areal_density, 0.0, 10.0, lo_open=True)
        for name in ("stretch_compliance", "shear_compliance", "bend_compliance"):
            check_range(f"cloth.{name}", getattr(self, name), 0.0, 100.0)
        check_range("cloth.damping", self.damping, 0.0, 100.0)
        check_range("cloth.thickness", self.thickness, 0.0, 0.05, lo_open=True)
        check_range("cloth.friction", self.friction, 0.0, 2.0)
        check_range("cloth.self_friction", self.self_friction, 0.0, 2.0)
        check_range("cloth.drag", self.drag, 0.0, 5.0)
        check_range("cloth.lift", self.lift, 0.0, 5.0)
        check_range("cloth.air_density", self.air_density, 0.0, 10.0)
        check_range("cloth.self_contact_margin", self.self_contact_margin, 0.0, 0.1)
        check_range("cloth.self_contact_pairs", self.self_contact_pairs, 1, 64)


@dataclass(frozen=True)
class SimCfg:
    """How the cloth is integrated and where."""

    backend: Literal["xpbd", "vbd"] = "xpbd"
    """Cloth backend: our batched grid XPBD (fast) or Newton's SolverVBD (reference)."""
    vbd_material: Literal["springs", "neo-hookean"] = "springs"
    """VBD constitutive model: the XPBD backend's springs (woven cloth, the default) or Newton's
    isotropic Neo-Hookean membrane with dihedral bending (shear-stiff like paper; ``sim.vbd``)."""
    vbd_iterations: int = 5
    """VBD iterations per substep; 5 is the measured stable setting."""
    vbd_substeps: int = 8
    """VBD substeps per control frame (implicit Euler steps of 1/960 s at 8)."""
    vbd_contact_ke: float = 1.0e4
    """VBD's penalty stiffness of ground and self contact [N/m]. Its friction force is mu times the
    penalty's normal force, so a soft penalty under-resolves Coulomb friction: measured on a flat sheet
    sliding from 1 and 2 m/s (VBD 8 x 15), 1e3 slid 2.5x and 2.0x the distance v0^2 / (2 mu g) and was
    still moving, 1e4 slid 0.94x and 0.91x (xpbd 0.97x, 0.95x)."""
    device: str = "cpu"
    """Warp/torch device: cpu, cuda or cuda:N."""
    frame_dt: float = 1.0 / 120.0
    """Control frame [s]; the paper steps at 120 Hz."""
    substeps: int = 16
    """Physics substeps per control frame (small-steps XPBD)."""
    iterations: int = 4
    """Constraint iterations per substep (XPBD proper: multipliers accumulate, so iterations converge
    the same material). 4 by measurement on the swung 0.7 m cloth (the swing scene of ``clothfling
    bench --sections cloth`` at each setting): peak pinned stretch 4.95 / 2.5 / 1.2 / 0.5 % at
    1 / 2 / 4 / 8 iterations, and only from 4 on does the released cloth land flat (flat fraction 1.00
    against 0.80). In ``--sections convergence`` every setting from 16 x 1 to 64 x 1 lies within
    -11..+8 points of the 32 x 8 solve per motion, the size of a 5-member fling ensemble's noise."""
    gravity: float = -9.81
    """Gravity along world z [m/s^2]."""
    max_speed: float = 30.0
    """Divergence guard: any particle faster than this [m/s] flags its env."""
    max_stretch: float = 1.5
    """Divergence guard: any structural edge longer than this ratio of rest length flags its env."""
    stretch_passes: int = 1
    """Structural-constraint sweeps per iteration (row-major, after bending and shear); 1 holds the
    peak stretch of a smoothly swung 0.7 m cloth at ~3.9 %."""
    cpu_threads: int = 2
    """CPU threads that step disjoint env ranges in parallel (Warp CPU kernels are single-threaded;
    ctypes drops the GIL). Bitwise equal to 1 thread; 1.46x wall speed-up at 64 envs on 2 cores."""
    xpbd_shortcuts: bool = True
    """Skip the sweeps that cannot matter (``sim.cloth.xpbd_shortcuts``): bending only in a substep's
    first sweep when it is very soft, no multiplier on near-rigid structural edges. False runs every
    constraint with its multiplier in every sweep, the reference the shortcuts are tested against."""
    aero_every: int = 4
    """Recompute the aerodynamic forces every this many substeps and hold them in between.

    Drag relaxes a particle's normal velocity at rate rho C_d |v| / (2 density), ~3.6 |v| 1/s for
    cotton, so holding it for 4 substeps (2 ms) changes it by < 1 % per hold at 1 m/s and stays
    stable up to sim.max_speed; it cuts the aero cost 4x (measured in ``sim.cloth``)."""

    def __post_init__(self) -> None:
        check_choice("sim.backend", self.backend, ("xpbd", "vbd"))
        check_choice("sim.vbd_material", self.vbd_material, ("springs", "neo-hookean"))
        check_range("sim.vbd_iterations", self.vbd_iterations, 1, 1000)
        check_range("sim.vbd_substeps", self.vbd_substeps, 1, 1000)
        check_range("sim.vbd_contact_ke", self.vbd_contact_ke, 0.0, 1e9, lo_open=True)
        check_device("sim.device", self.device)
        check_range("sim.frame_dt", self.frame_dt, 0.0, 0.1, lo_open=True)
        check_range("sim.substeps", self.substeps, 1, 1000)
        check_range("sim.iterations", self.iterations, 1, 100)
        check_range("sim.gravity", self.gravity, -100.0, 0.0)
        check_range("sim.max_speed", self.max_speed, 0.0, 1e4, lo_open=True)
        check_range("sim.max_stretch", self.max_stretch, 1.0, 100.0, lo_open=True)
        check_range("sim.aero_every", self.aero_every, 1, self.substeps)
        check_range("sim.cpu_threads", self.cpu_threads, 1, 256)
        check_range("sim.stretch_passes", self.stretch_passes, 1, 16)


@dataclass(frozen=True)
class RobotCfg:
    """Two Pandas facing each other across the cloth, and the dual-arm IK (``clothfling.robot``).

    Layout (world z = 0 is the table; the fling goes toward +x; the frame diagram is in
    ``clothfling.robot.dual_arm``): arm 1's base sits at (0, -base_y, base_z) with its x axis along
    world +y, arm 2's at (0, +base_y, base_z) rotated 180 deg about z from arm 1. Both base origins
    have world x = 0, the ``x_origin`` of the rewards.
    """

    base_y: float = 0.75
    """|y| of each base origin [m] (world); the grippers hold the cloth at y = -+grip_separation/2."""
    base_z: float = 0.35
    """Height of each base origin (pedestal top) above the table [m] (world)."""
    grip_separation: float = 0.7
    """Distance between the TCPs along world y [m]: the relative channel, equal to the cloth width."""
    home_xz: tuple[float, float] = (0.0, 0.85)
    """Absolute-frame (TCP midpoint) position of the start posture [m] (world x, z)."""
    ik_damping: float = 0.01
    """DLS damping lambda [m or rad]; J^T (J J^T + lambda^2 I)^-1."""
    ik_step_clip: float = 0.05
    """Largest task error one DLS iteration acts on [m, rad per 3-vector]; keeps cold starts stable."""
    ik_iterations: int = 1
    """DLS iterations per 120 Hz step while tracking (warm-started from a constant-velocity prediction)."""
    start_iterations: int = 60
    """DLS iterations for ``start_posture`` (cold start from the rest posture)."""
    null_gain: float = 0.1
    """Null-space pull toward the start posture per iteration [1]."""
    joint_margin: float = 0.01
    """IK clamps joints this far inside the Panda's position limits [rad]."""
    max_pos_residual: float = 0.005
    """Feasibility: largest allowed TCP position tracking error [m]."""
    max_rot_residual: float = 0.05
    """Feasibility: largest allowed orientation tracking error [rad]."""
    dtype: Literal["float32", "float64"] = "float32"
    """Precision of the IK. float32 tracks to the same ~1e-4 m and is ~2-3x faster on CPU."""

    def __post_init__(self) -> None:
        check_range("robot.base_y", self.base_y, self.grip_separation / 2, 2.0, lo_open=True)
        check_range("robot.base_z", self.base_z, 0.0, 1.5)
        check_range("robot.grip_separation", self.grip_separation, 0.1, 1.2)
        check_range("robot.home_xz[0]", self.home_xz[0], -1.0, 1.0)
        check_range("robot.home_xz[1]", self.home_xz[1], 0.0, 2.0, lo_open=True)
        check_range("robot.ik_damping", self.ik_damping, 0.0, 1.0)
        check_range("robot.ik_step_clip", self.ik_step_clip, 0.0, 1.0, lo_open=True)
        check_range("robot.ik_iterations", self.ik_iterations, 1, 50)
        check_range("robot.start_iterations", self.start_iterations, 1, 10000)
        check_range("robot.null_gain", self.null_gain, 0.0, 1.0)
        check_range("robot.joint_margin", self.joint_margin, 0.0, 0.2)
        check_range("robot.max_pos_residual", self.max_pos_residual, 0.0, 1.0, lo_open=True)
        check_range("robot.max_rot_residual", self.max_rot_residual, 0.0, math.pi, lo_open=True)
        check_choice("robot.dtype", self.dtype, ("float32", "float64"))


@dataclass(frozen=True)
class DmpCfg:
    """Planar DMP (paper Eq. 5-8) and the map from the policy's raw output to physical ranges.

    The raw action a (55,) is mapped as ``y0, g = lo + (hi - lo) * sigmoid(raw)`` inside the workspace box,
    ``w = weight_scale * tanh(raw)`` and ``tau = tau_lo + (tau_hi - tau_lo) * sigmoid(raw)``, so every finite
    vector is a defined motion. The sigmoids are shifted so that the zero vector is a sensible motion:
    from ``y0_zero`` (raised, forward) straight down-and-back to ``g_zero`` (near the table) with zero
    weights and mid tau, a slow lay-down the policy has to improve on (measured ~0.5-0.75 coverage).
    """

    n_weights: int = 25
    """RBF kernels per axis (M)."""
    alpha_z: float = 25.0
    """Spring gain alpha_z; beta_z = alpha_z / 4 (critical damping)."""
    alpha_x: float = math.log(100.0)
    """Phase decay: x(tau) = exp(-alpha_x) = 0.01, the movement_primitives convention."""
    basis_overlap: float = 0.8
    """Value of each RBF at its neighbour's centre (movement_primitives uses 0.8); sets the widths."""
    x_range: tuple[float, float] = (-0.20, 0.35)
    """Workspace of the absolute frame's x for start and goal [m] (world)."""
    z_range: tuple[float, float] = (0.03, 0.95)
    """Workspace of the absolute frame's z for start and goal [m] (world); z_range[0] is also the floor."""
    y0_zero: tuple[float, float] = (0.1, 0.75)
    """DMP start (x, z) of the zero action [m] (world); inside the box."""
    g_zero: tuple[float, float] = (-0.1, 0.06)
    """DMP goal (x, z) of the zero action [m] (world); inside the box."""
    weight_scale: float = 100.0
    """Weights are ``weight_scale * tanh(raw)``: bounded forcing terms (paper scaling, times g - y0)."""
    tau_range: tuple[float, float] = (0.6, 2.5)
    """DMP duration tau [s]; approach_s + tau_range[1] must fit in the episode."""
    approach_s: float = 0.5
    """Minimum-jerk move from the current absolute position to y0 [s]. Peak speed is 1.875 d / approach_s
    and peak acceleration 5.77 d / approach_s^2 for a distance d: 0.5 s keeps the zero action's move
    (0.37 m) inside the Panda's 1.7 m/s and 13 m/s^2; far corners of the box exceed them."""
    z_floor_softness: float = 0.02
    """Width of the C1 soft floor that keeps z above z_range[0] when the DMP overshoots [m]."""
    integration_substeps: int = 2
    """RK4 substeps per control frame (h = 1/240 s at 120 Hz; 7.5e-7 of the range from a 16-substep run)."""

    def __post_init__(self) -> None:
        check_range("dmp.n_weights", self.n_weights, 2, 200)
        check_range("dmp.alpha_z", self.alpha_z, 0.0, 1000.0, lo_open=True)
        check_range("dmp.alpha_x", self.alpha_x, 0.0, 100.0, lo_open=True)
        check_range("dmp.basis_overlap", self.basis_overlap, 0.0, 1.0, lo_open=True, hi_open=True)
        for name in ("x_range", "z_range", "tau_range"):
            lo, hi = getattr(self, name)
            check_range(f"dmp.{name}[0]", lo, None, None)
            check_range(f"dmp.{name}[1]", hi, lo, None, lo_open=True)
        check_range("dmp.z_range[0]", self.z_range[0], 0.0, None)
        for name in ("y0_zero", "g_zero"):
            x, z = getattr(self, name)
            check_range(f"dmp.{name}[0]", x, *self.x_range, lo_open=True, hi_open=True)
            check_range(f"dmp.{name}[1]", z, *self.z_range, lo_open=True, hi_open=True)
        check_range("dmp.tau_range[0]", self.tau_range[0], 0.0, None, lo_open=True)
        check_range("dmp.weight_scale", self.weight_scale, 0.0, 1e5)
        check_range("dmp.approach_s", self.approach_s, 0.0, 3.0, lo_open=True)
        check_range("dmp.z_floor_softness", self.z_floor_softness, 0.0, 0.2, lo_open=True)
        check_range("dmp.integration_substeps", self.integration_substeps, 1, 100)


@dataclass(frozen=True)
class ProbeCfg:
    """The scripted probing motion (Section IV-D): a vertical dip plus a horizontal shake.

    Offset from the start (``motion.probing``): x = shake_amplitude sin(2 pi shake_hz t) e(t),
    z = -dip_amplitude sin^2(pi t / duration) e(t), with e(t) a quintic-smoothstep envelope that ramps
    up over ramp_s and down over the last ramp_s, so the motion starts and ends at rest (zero velocity
    and acceleration) at the start position.
    """

    duration: float = 3.0
    """Probing length [s]."""
    n_samples: int = 8
    """Samples of the absolute pose and free corners (2.5 Hz over 3 s gives 8)."""
    sample_hz: float = 2.5
    """Sampling rate of the observation [Hz]; samples are end-aligned: the last is at ``duration``."""
    dip_amplitude: float = 0.10
    """Vertical dip depth [m]."""
    shake_amplitude: float = 0.10
    """Horizontal (x) shake amplitude [m]."""
    shake_hz: float = 1.0
    """Shake frequency [Hz]."""
    ramp_s: float = 0.5
    """Envelope ramp-up and ramp-down time [s]."""

    def __post_init__(self) -> None:
        check_range("probe.duration", self.duration, 0.0, 30.0, lo_open=True)
        check_range("probe.n_samples", self.n_samples, 1, 1000)
        check_range("probe.sample_hz", self.sample_hz, 0.0, 1000.0, lo_open=True)
        check_range("probe.n_samples", self.n_samples, 1, 1 + self.duration * self.sample_hz + 1e-9)
        check_range("probe.dip_amplitude", self.dip_amplitude, 0.0, 0.3)
        check_range("probe.shake_amplitude", self.shake_amplitude, 0.0, 0.3)
        check_range("probe.shake_hz", self.shake_hz, 0.0, 5.0)
        check_range("probe.ramp_s", self.ramp_s, 0.0, self.duration / 2, lo_open=True)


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
    seed: int = 0
    """Seed for cloth lengths and everything random in the env."""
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
        check_range("env.seed", self.seed, 0, 2**31 - 1)
