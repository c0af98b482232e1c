"""The robot, the DMP and the probing motion (configures ``clothfling.robot`` and ``clothfling.motion``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from clothfling.config.checks import check_choice, check_range


@dataclass(frozen=True)
class RobotCfg:
    """Two Pandas (or FR3s) facing each other across the cloth, and the dual-arm IK (``clothfling.robot``).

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
    """IK clamps joints this far inside the ``model``'s position limits [rad]."""
    max_pos_residual: float = 0.005
    """Feasibility: largest allowed TCP position tracking error [m]."""
    max_rot_residual: float = 0.05
    """Feasibility: largest allowed orientation tracking error [rad]."""
    dtype: Literal["float32", "float64"] = "float32"
    """Precision of the IK. float32 tracks to the same ~1e-4 m and is ~2-3x faster on CPU."""
    model: Literal["panda", "fr3"] = "panda"
    """Whose limit tables the env keeps to (``robot.panda.limits``): the IK's joint clamp, the time-scaling
    and the feasibility check. Same kinematics; the FR3 allows less joint acceleration (10 rad/s^2 on
    every joint), so a policy meant for an FR3 (franka-sim serves one) must be trained with "fr3"."""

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
        check_choice("robot.model", self.model, ("panda", "fr3"))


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
    pause_s: float = 0.0
    """Hold still for the last pause_s [s] of the probe (0: the paper's probe, no pause). The motion ends
    at duration - pause_s and the last samples see the cloth swing freely: its ring-down, which carries
    damping and the swing's own frequency that a driven swing hides (issue 38 item 3)."""

    def __post_init__(self) -> None:
        check_range("probe.duration", self.duration, 0.0, 30.0, lo_open=True)
        check_range("probe.n_samples", self.n_samples, 1, 1000)
        check_range("probe.sample_hz", self.sample_hz, 0.0, 1000.0, lo_open=True)
        check_range("probe.n_samples", self.n_samples, 1, 1 + self.duration * self.sample_hz + 1e-9)
        check_range("probe.dip_amplitude", self.dip_amplitude, 0.0, 0.3)
        check_range("probe.shake_amplitude", self.shake_amplitude, 0.0, 0.3)
        check_range("probe.shake_hz", self.shake_hz, 0.0, 5.0)
        check_range("probe.pause_s", self.pause_s, 0.0, self.duration, hi_open=True)
        check_range("probe.ramp_s", self.ramp_s, 0.0, (self.duration - self.pause_s) / 2, lo_open=True)
