"""Newton's other cloth solvers on the swing scene: ``SolverStyle3D`` and ``SolverXPBD``.

Each at the settings of Newton's own example for it, at the example's sub-step length
(docs/benchmarks.md, "Peers"):

- ``xpbd``: ``newton/examples/cloth/example_cloth_hanging.py --solver xpbd`` (a hanging grid cloth):
  ``add_cloth_grid(add_springs=True, spring_ke=1e3, spring_kd=1, edge_ke=1e1)``,
  ``SolverXPBD(iterations=10)``,
  10 substeps per 1/60 s frame (1.67 ms: here 5 per 1/120 s frame), ``soft_contact_ke=1e2``,
  ``soft_contact_kd=1``, ``soft_contact_mu=1``, collision every substep, particle radius half a cell;
  self-contact is XPBD's particle-particle contact of those spheres. The stiffnesses are the example's
  per unit particle mass (``SOLVERS`` says why);
- ``style3d``: ``newton/examples/cloth/example_cloth_style3d.py`` (a garment of 0.3 kg/m^2, near our
  0.2): ``tri_aniso_ke=(1e2, 1e2, 1e1)``, ``tri_ka=1e2``, ``tri_kd=2e-6``, ``edge_aniso_ke=(2e-5, 1e-5,
  5e-6)``, ``SolverStyle3D(Config(iterations=4))``, 10 substeps per 1/60 s frame (5 per 1/120 s),
  ``soft_contact_ke=1e1``, ``soft_contact_kd=1e-5``, ``soft_contact_mu=0.2``, collision once a frame,
  particle radius 5 mm; self-contact is the solver's own point-triangle / edge-edge collision.
  (example_cloth_hanging's Style3D branch, tuned for 0.1 kg particles, left our light sheet standing
  on its edge after landing: too stiff in bending for its weight.)

Our scene's mass (lumped, ``PeerScene.lumped_masses``), size and ground friction replace the examples'.
Grasp: held corners are pinned (``ParticleFlags.ACTIVE`` cleared, mass 0, as the examples fix
particles) and written into both states each substep, moving linearly to the frame's target with a
consistent velocity, as our VBD backend does. Envs are Newton worlds 2 m apart (XPBD's particle
contacts are not filtered by world). Newton's XPBD and Style3D have no air model.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from clothfling.bench.peers.scene import PeerScene

WORLD_GAP = 2.0
"""Distance between neighbouring envs' cloths along world x [m]."""
EXAMPLES = {"xpbd": "example_cloth_hanging.py", "style3d": "example_cloth_style3d.py"}
EXAMPLE_MASS = 0.1
"""example_cloth_hanging's particle mass [kg]."""
SOLVERS = {
    "xpbd": {
        "substeps": 5,
        "iterations": 10,
        "grid": {"add_springs": True, "spring_ke": 1.0e3, "spring_kd": 1.0, "edge_ke": 1.0e1, "edge_kd": 0.0},
        "per_mass": ("spring_ke", "spring_kd", "edge_ke"),
        "contact": {"soft_contact_ke": 1.0e2, "soft_contact_kd": 1.0, "soft_contact_mu": 1.0},
        "collide_every_substep": True,
        "radius_per_spacing": 0.5,
    },
    "style3d": {
        "substeps": 5,
        "iterations": 4,
        "grid": {
            "tri_aniso_ke": (1.0e2, 1.0e2, 1.0e1),
            "tri_ka": 1.0e2,
            "tri_kd": 2.0e-6,
            "edge_aniso_ke": (2.0e-5, 1.0e-5, 5.0e-6),
        },
        "per_mass": (),
        "contact": {"soft_contact_ke": 1.0e1, "soft_contact_kd": 1.0e-5, "soft_contact_mu": 0.2},
        "collide_every_substep": False,
        "radius": 5.0e-3,
    },
}
"""Each solver's example settings (``EXAMPLES``), substeps per 1/120 s frame at the example's step length.
``per_mass`` stiffnesses are the example's per unit particle mass (scaled by our particle mass /
``EXAMPLE_MASS``): XPBD's Jacobi sweep diverges once a constraint is stiffer than about m / dt^2
(measured: the example's own script with our 0.22 g particles blows up within 100 substeps at
spring_ke 1e3 or edge_ke 10, and is stable at spring_ke 10 without bending)."""


@wp.kernel
def _pin(
    q: wp.array[wp.vec3],
    qd: wp.array[wp.vec3],
    idx: wp.array[wp.int32],
    p_from: wp.array[wp.vec3],
    p_to: wp.array[wp.vec3],
    alpha: float,
    inv_frame_dt: float,
):
    """Held corner i at fraction ``alpha`` of its frame's path, with the path's velocity."""
    i = wp.tid()
    a, b = p_from[i], p_to[i]
    q[idx[i]] = a + alpha * (b - a)
    qd[idx[i]] = (b - a) * inv_frame_dt


def _scaled(cfg: dict, scene: PeerScene) -> dict:
    """``cfg`` with its ``per_mass`` grid stiffnesses scaled to the scene's interior particle mass."""
    ratio = scene.spacing**2 * scene.areal_density / EXAMPLE_MASS
    grid = {k: v * ratio if k in cfg["per_mass"] else v for k, v in cfg["grid"].items()}
    return {**cfg, "grid": grid}


def _rotation() -> wp.quat:
    """Grid local x -> world +y (the grasped edge), local y -> world -z (hanging down)."""
    ex, ey = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0])
    m = np.stack([ex, ey, np.cross(ex, ey)], axis=1)
    return wp.quat_from_matrix(wp.mat33(*m.reshape(-1).tolist()))


class NewtonCloth:
    """E cloths of the scene on ``SolverXPBD`` or ``SolverStyle3D``, one Newton world each."""

    def __init__(self, solver: str, scene: PeerScene, envs: int) -> None:
        import newton

        self._newton = newton
        cfg = _scaled(SOLVERS[solver], scene)
        self.solver_name, self.envs, self.scene = solver, envs, scene
        self.substeps, self.iterations = cfg["substeps"], cfg["iterations"]
        self.n = scene.rows * scene.cols
        self._offset = np.zeros((envs, 1, 3))  # (E, 1, 3) [m] each world's shift
        self._offset[:, 0, 0] = WORLD_GAP * np.arange(envs)
        self.radius = cfg.get("radius") or cfg["radius_per_spacing"] * scene.spacing
        self._collide_every = cfg["collide_every_substep"]
        self.model = self._build(newton, cfg)
        for k, v in cfg["contact"].items():
            setattr(self.model, k, v)
        self._s0, self._s1 = self.model.state(), self.model.state()
        self._control = self.model.control()
        self._pipeline = newton.CollisionPipeline(self.model)
        self._contacts = self._pipeline.contacts()
        if solver == "xpbd":
            self._solver = newton.solvers.SolverXPBD(self.model, iterations=self.iterations)
        else:
            conf = newton.solvers.SolverStyle3D.Config(iterations=self.iterations)
            self._solver = newton.solvers.SolverStyle3D(self.model, config=conf)
        a, b = scene.grasp_corners()
        pins = (np.arange(envs)[:, None] * self.n + np.array([a, b])[None]).reshape(-1)  # (2E,)
        self._pins = wp.array(pins.astype(np.int32), dtype=wp.int32)
        self._mass0 = self.model.particle_mass.numpy().copy()
        self._flags0 = self.model.particle_flags.numpy().copy()
        self._hold(pins)
        x0 = scene.rest_grid()[[a, b]]  # (2, 3)
        self._grasp = (x0[None] + self._offset).astype(np.float32)  # (E, 2, 3) world of the engine
        self._p_from = wp.array(self._grasp.reshape(-1, 3), dtype=wp.vec3)
        self._p_to = wp.array(self._grasp.reshape(-1, 3), dtype=wp.vec3)
        self.ground_offset = self.radius
        self.settings = {
            "engine": f"newton {newton.__version__}",
            "solver": {"xpbd": "SolverXPBD", "style3d": "SolverStyle3D"}[solver],
            "substeps_per_frame": self.substeps,
            "dt": scene.frame_dt / self.substeps,
            "iterations": self.iterations,
            "grid": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg["grid"].items()},
            "contact": cfg["contact"],
            "particle_radius": self.radius,
            "self_contact": "particle-particle spheres" if solver == "xpbd" else "Style3D BVH (3 mm)",
            "collide_every_substep": self._collide_every,
            "air": "none",
            "source": f"newton/examples/cloth/{EXAMPLES[solver]}",
        }

    def _build(self, newton, cfg: dict):
        """Ground plane, then one world per env with the scene's grid and masses."""
        scene = self.scene
        builder = newton.ModelBuilder(gravity=(0.0, 0.0, -9.81))
        if self.solver_name == "style3d":
            newton.solvers.SolverStyle3D.register_custom_attributes(builder)
        builder.add_ground_plane(cfg=newton.ModelBuilder.ShapeConfig(mu=scene.friction))
        g0 = scene.rest_grid()[0]
        masses = scene.lumped_masses().tolist()
        for e in range(self.envs):
            builder.begin_world()
            start = len(builder.particle_q)
            kw = {
                "pos": wp.vec3(*(g0 + self._offset[e, 0]).tolist()),
                "rot": _rotation(),
                "vel": wp.vec3(0.0, 0.0, 0.0),
                "dim_x": scene.cols - 1,
                "dim_y": scene.rows - 1,
                "cell_x": scene.width / (scene.cols - 1),
                "cell_y": scene.length / (scene.rows - 1),
                "mass": masses[1],
                "particle_radius": self.radius,
            }
            if self.solver_name == "style3d":
                grid = {k: wp.vec3(*v) if isinstance(v, tuple) else v for k, v in cfg["grid"].items()}
                newton.solvers.style3d.add_cloth_grid(builder, **kw, **grid)
            else:
                builder.add_cloth_grid(**kw, **cfg["grid"])
            builder.particle_mass[start : start + self.n] = masses
            builder.end_world()
        model = builder.finalize(device="cpu")
        x = model.particle_q.numpy().reshape(self.envs, self.n, 3) - self._offset
        if not np.allclose(x[0], scene.rest_grid(), atol=1e-5):
            raise RuntimeError("Newton's cloth grid is not in the scene's row-major order")
        return model

    def _hold(self, pins: np.ndarray) -> None:
        """Pin (flags, mass) the particles ``pins`` (global indices); every other one as built."""
        flags, mass = self._flags0.copy(), self._mass0.copy()
        flags[pins] &= ~int(self._newton.ParticleFlags.ACTIVE)
        mass[pins] = 0.0
        inv = np.where(mass > 0.0, 1.0 / np.where(mass > 0.0, mass, 1.0), 0.0)
        self.model.particle_flags.assign(flags)
        self.model.particle_mass.assign(mass.astype(np.float32))
        self.model.particle_inv_mass.assign(inv.astype(np.float32))
        self._held = len(pins) > 0

    def _pin(self, state, alpha: float) -> None:
        if self._held:
            inputs = [state.particle_q, state.particle_qd, self._pins, self._p_from, self._p_to]
            wp.launch(_pin, dim=2 * self.envs, inputs=[*inputs, alpha, 1.0 / self.scene.frame_dt])

    def step(self, grasp_w: np.ndarray) -> None:
        target = (grasp_w + self._offset).astype(np.float32)  # (E, 2, 3)
        self._p_from.assign(self._grasp.reshape(-1, 3))
        self._p_to.assign(target.reshape(-1, 3))
        dt = self.scene.frame_dt / self.substeps
        s_in, s_out = self._s0, self._s1
        for s in range(self.substeps):
            self._pin(s_in, s / self.substeps)
            s_in.clear_forces()
            if s == 0 or self._collide_every:
                self._pipeline.collide(s_in, self._contacts)
            self._solver.step(s_in, s_out, self._control, self._contacts, dt)
            self._pin(s_out, (s + 1) / self.substeps)
            s_in, s_out = s_out, s_in
        self._s0, self._s1 = s_in, s_out
        self._grasp = target

    def release(self) -> None:
        self._hold(np.zeros(0, dtype=np.int64))

    def positions(self) -> np.ndarray:
        return self._s0.particle_q.numpy().reshape(self.envs, self.n, 3) - self._offset  # (E, N, 3)


def maker(variant: str):
    """The ``drive`` builder of ``xpbd`` or ``style3d``."""
    if variant not in SOLVERS:
        raise ValueError(f"newton variant {variant!r}: one of {tuple(SOLVERS)}")
    return lambda scene, envs: NewtonCloth(variant, scene, envs)
