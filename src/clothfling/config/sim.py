"""Cloth material and geometry, and how the cloth is integrated (configures ``clothfling.sim``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from clothfling.config.checks import check_choice, check_device, check_range

AirModel = Literal["off", "drag-lift"]
AIR_MODELS: tuple[str, ...] = ("off", "drag-lift")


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
    air: AirModel = "drag-lift"
    """Air model (docs/physics.md, "the paper's physics"). drag-lift: per-triangle drag and lift from
    ``drag``, ``lift`` and ``air_density`` (the cloth's own default, and what every result before
    2026-12-22 used). off: no aerodynamic force, as the paper's Isaac Sim cloth most likely flew
    (PhysX's PBD particle material has drag = lift = 0 unless authored, and the paper sets neither);
    the presets of the paper's task use it (``presets.PAPER_AIR``)."""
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

    def air_coefficients(self) -> tuple[float, float]:
        """(1/2 rho C_d, 1/2 rho C_l) [kg/m^3] the kernels multiply by area and velocity; 0 with air off."""
        if self.air == "off":
            return 0.0, 0.0
        return 0.5 * self.air_density * self.drag, 0.5 * self.air_density * self.lift

    def __post_init__(self) -> None:
        check_choice("cloth.air", self.air, AIR_MODELS)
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
    xpbd_kernel: Literal["env-thread", "block"] = "env-thread"
    """Warp kernel shape of the xpbd backend: one thread per env (the reference), or one block per env
    with lanes over particles and constraint colours (``sim.xpbd.block``, shaped for thousands of envs
    on a GPU; statistically equal to the reference, tests/sim/test_block_kernel.py). Stays "env-thread" on
    CUDA too until scripts/device-check.sh has run the block kernel on a GPU."""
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
    cpu_impl: Literal["numba", "warp"] = "numba"
    """Code that steps the xpbd backend on ``cpu``: numba, with 16 envs per vector instruction and the
    same float32 operations as Warp's kernels (``sim.xpbd.numba``; bitwise equal: tests/sim/test_cpu_parity),
    or Warp's scalar CPU kernels, the reference. Why numba by default: ~6x Warp's speed per core on
    AVX-512 (``clothfling bench --sections env`` runs both). CUDA always runs Warp."""
    xpbd_shortcuts: bool = True
    """Skip the sweeps that cannot matter (``sim.xpbd.shortcuts.xpbd_shortcuts``): bending only in a substep's
    first sweep when it is very soft, no multiplier on near-rigid structural edges. False runs every
    constraint with its multiplier in every sweep, the reference the shortcuts are tested against."""
    aero_every: int = 4
    """Recompute the aerodynamic forces every this many substeps and hold them in between.

    Drag relaxes a particle's normal velocity at rate rho C_d |v| / (2 density), ~3.6 |v| 1/s for
    cotton, so holding it for 4 substeps (2 ms) changes it by < 1 % per hold at 1 m/s and stays
    stable up to sim.max_speed; it cuts the aero cost 4x (measured in ``sim.xpbd.warp``)."""

    def __post_init__(self) -> None:
        check_choice("sim.backend", self.backend, ("xpbd", "vbd"))
        check_choice("sim.xpbd_kernel", self.xpbd_kernel, ("env-thread", "block"))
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
        check_choice("sim.cpu_impl", self.cpu_impl, ("numba", "warp"))
        check_range("sim.stretch_passes", self.stretch_passes, 1, 16)
