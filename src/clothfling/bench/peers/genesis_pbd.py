"""Genesis (``genesis-world``) PBD cloth on its CPU backend: the scene's sheet as a ``PBD.Cloth`` mesh,
its grasped corners fixed with ``fix_particles`` and moved with ``set_particles_pos``, envs batched
by ``scene.build(n_envs=E)``.

Genesis remeshes every PBD cloth (``pymeshlab`` isotropic remeshing) to edges of ``particle_size``, and
each particle is a collision sphere of half that size. So ``particle_size`` is our spacing here (the
tutorial's 1e-2 turns our 0.7 m sheet into ~5,600 particles), the particles are Genesis's own mesh,
not our grid, and the peak stretch is taken over that mesh's edges (``topology``).

Settings, from Genesis's own docs and examples (docs/benchmarks.md, "Peers"):

- the user guide's PBD cloth tutorial ("Beyond rigid bodies", ``examples/tutorials/pbd_cloth.py``):
  ``SimOptions(dt=4e-3, substeps=10)``, ``PBDOptions(particle_size=1e-2)`` (here: our spacing, above),
  ``gs.materials.PBD.Cloth()`` at its defaults (``stretch_compliance=1e-7``,
  ``bending_compliance=1e-5``, relaxations 0.3 / 0.1, ``air_resistance=1e-3``), corners held by
  ``fix_particle``; here ``dt`` is half our 1/120 s frame (4.17 ms, 10 substeps of 0.42 ms), so the
  grasp targets are written twice a frame;
- our cloth's areal density (``rho``) and friction replace the defaults; the PBD solver's stretch
  iterations are its default (``max_stretch_solver_iterations=4``); self-contact is the PBD solver's
  particle-particle collision (spatial hash); air is its ``air_resistance`` damping;
- the PBD domain is the scene's (``DOMAIN``), as ``PBDOptions``' docstring asks: it sizes the spatial
  hash.

Genesis can be initialised once a process (``gs.init``), on the CPU backend here; a second call
with another backend would raise, so the row shares the first initialisation.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from clothfling.bench.peers.scene import PeerScene

STEPS_PER_FRAME = 2
"""Genesis steps per 1/120 s frame (dt 4.17 ms, the tutorial's 4 ms)."""
SUBSTEPS = 10
DOMAIN = ((-2.0, -2.0, 0.0), (2.0, 2.0, 2.0))
"""``PBDOptions`` lower and upper bound [m]: the grasped edge swings +-0.15 m in x and z around
(0, 0, 0.9), the sheet is 0.7 m, and 2 m leaves room for the landing. The bounds size the spatial
hash of the self-contact (``PBDOptions``: "if a small bound is given, it's used for the hash grid;
otherwise, we use a default value of a 150^3 cube ... not ideal"), which the default +-100 m gets.
Measured on the smoke scene, 1 env, machine loaded (2026-12-22): 651 ms a ``scene.step`` with the
default bounds (hash grid 150^3), 15.6 ms with these (32 x 32 x 16)."""


def _init_cpu(gs) -> None:
    """``gs.init`` on the CPU backend unless this process already did."""
    if not gs._initialized:
        gs.init(backend=gs.cpu, precision="32", logging_level="warning")


def _write_obj(scene: PeerScene, path: Path) -> None:
    """The scene's rest grid and triangles as a Wavefront OBJ (z up, world metres)."""
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in scene.rest_grid()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in scene.triangles()]
    path.write_text("\n".join(lines) + "\n")


class GenesisPbd:
    """E PBD cloths of one Genesis scene, batched as its envs."""

    def __init__(self, scene: PeerScene, envs: int) -> None:
        import genesis as gs

        _init_cpu(gs)
        self.scene, self.envs = scene, envs
        dt = scene.frame_dt / STEPS_PER_FRAME
        pbd = gs.options.PBDOptions(particle_size=scene.spacing, lower_bound=DOMAIN[0], upper_bound=DOMAIN[1])
        self._gs_scene = gs.Scene(
            sim_options=gs.options.SimOptions(dt=dt, substeps=SUBSTEPS, gravity=(0.0, 0.0, -9.81)),
            pbd_options=pbd,
            show_viewer=False,
        )
        self._gs_scene.add_entity(morph=gs.morphs.Plane())
        material = gs.materials.PBD.Cloth(
            rho=scene.areal_density, static_friction=scene.friction, kinetic_friction=scene.friction
        )
        with tempfile.TemporaryDirectory() as tmp:
            obj = Path(tmp) / "cloth.obj"
            _write_obj(scene, obj)
            morph = gs.morphs.Mesh(file=str(obj), scale=1.0, pos=(0.0, 0.0, 0.0), file_meshes_are_zup=True)
            self.cloth = self._gs_scene.add_entity(material=material, morph=morph)
            self._gs_scene.build(n_envs=envs)
        self._x0 = _numpy(self.cloth.get_particles_pos()).reshape(envs, -1, 3)[0].astype(np.float64)  # (N, 3)
        self._tris = np.asarray(self.cloth.mesh.faces, dtype=np.int64)  # (F, 3)
        self._edges = np.asarray(self.cloth.edges, dtype=np.int64)  # (K, 2)
        self._rest = np.linalg.norm(self._x0[self._edges[:, 0]] - self._x0[self._edges[:, 1]], axis=-1)
        self._held = self._corners(scene)  # (2,) Genesis particle indices
        self.cloth.fix_particles(self._held)
        self._grasp = np.broadcast_to(self._x0[self._held], (envs, 2, 3)).copy()  # (E, 2, 3) [m]
        self._released = False
        self.ground_offset = scene.spacing / 2  # the particle radius
        self.settings = {
            "engine": f"genesis-world {gs.__version__} (backend cpu)",
            "dt": dt,
            "substeps": SUBSTEPS,
            "steps_per_frame": STEPS_PER_FRAME,
            "particle_size": scene.spacing,
            "domain": [list(DOMAIN[0]), list(DOMAIN[1])],
            "particles": int(self._x0.shape[0]),
            "material": {
                k: getattr(material, k)
                for k in (
                    "rho",
                    "static_friction",
                    "kinetic_friction",
                    "stretch_compliance",
                    "bending_compliance",
                    "stretch_relaxation",
                    "bending_relaxation",
                    "air_resistance",
                )
            },
            "max_stretch_solver_iterations": pbd.max_stretch_solver_iterations,
            "max_bending_solver_iterations": pbd.max_bending_solver_iterations,
            "grasp": "fix_particles + set_particles_pos each step",
            "self_contact": "PBD particle-particle (spatial hash)",
        }

    def topology(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Genesis's own remeshed cloth: triangles (F, 3), edges (K, 2), rest lengths (K,) [m]."""
        return self._tris, self._edges, self._rest

    def _corners(self, scene: PeerScene) -> np.ndarray:
        """(2,) the particles nearest the grasped corners (the remesh keeps the sheet's corners)."""
        x = scene.rest_grid()[list(scene.grasp_corners())]  # (2, 3)
        return np.linalg.norm(self._x0[None] - x[:, None], axis=-1).argmin(1)

    def step(self, grasp_w: np.ndarray) -> None:
        import torch

        for s in range(STEPS_PER_FRAME):
            if not self._released:
                alpha = (s + 1) / STEPS_PER_FRAME
                target = self._grasp + alpha * (grasp_w - self._grasp)  # (E, 2, 3)
                self.cloth.set_particles_pos(torch.as_tensor(target, dtype=torch.float32), self._held)
            self._gs_scene.step(update_visualizer=False)
        self._grasp = grasp_w.copy()

    def release(self) -> None:
        self.cloth.release_particle(self._held)
        self._released = True

    def positions(self) -> np.ndarray:
        x = _numpy(self.cloth.get_particles_pos()).reshape(self.envs, -1, 3)  # (E, N, 3) [m]
        return x.astype(np.float64)


def _numpy(t) -> np.ndarray:
    return t.detach().cpu().numpy() if hasattr(t, "detach") else np.asarray(t)


def maker(variant: str):
    """The ``drive`` builder (one variant: ``pbd``)."""
    if variant != "pbd":
        raise ValueError(f"genesis variant {variant!r}: only 'pbd'")
    return GenesisPbd
