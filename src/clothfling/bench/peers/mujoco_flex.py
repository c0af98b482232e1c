"""MuJoCo (>= 4.0) flex cloth: a ``flexcomp`` grid, grasped by two mocap bodies, stepped by
``mujoco.batch`` (MuJoCo's own many-simulations API, on a thread pool of its own).

Settings, from MuJoCo's own cloth models and docs (docs/benchmarks.md, "Peers"):

- ``model/flex/drape.xml`` (cloth dropped on a sphere, self-contact): ``integrator="discrete"``
  (MuJoCo 4 integrates flex elasticity implicitly only under it; ``implicitfast`` is refused at
  compile), ``solver="CG"``, ``tolerance="1e-6"``, ``iterations="400"`` (its comment: contact-rich
  cloth needs more than the default), ``timestep="0.002"`` (here frame / 4 = 2.08 ms), vertex radius
  4 mm, ``selfcollide="auto"``, contact ``solref="0.01 1" solimp=".95 .99 .0001"``, elasticity
  ``young="2e4" poisson=".2" thickness="1e-3" damping="1e-4"``;
- ``model/flex/flag.xml`` and the maintainers' advice (mujocolab/mjlab discussion 763: "if you use
  constraints (``flexcomp/edge equality``) it should be stable at large steps; a high young modulus
  requires a small step"): in-plane stretch is an edge equality constraint, so the cloth is as
  inextensible as the solver converges, and elasticity carries bending only (``elastic2d="bend"``);
- grasp: each grasped vertex body is tied to a mocap body by an ``equality/connect`` (as flag.xml pins
  its corner), released by clearing ``eq_active``; the mocap bodies move linearly to the frame's
  target over the frame's substeps.

No air model (MuJoCo's fluid forces act on bodies' inertia boxes, not on a flex's faces).
"""

from __future__ import annotations

import numpy as np

from clothfling.bench.peers.scene import PeerScene

SUBSTEPS = 4
"""MuJoCo steps per 1/120 s frame: 2.08 ms, drape.xml's 2 ms."""
RADIUS = 0.004
"""Flex vertex radius [m] (drape.xml's, and our ``ClothCfg.thickness``)."""
ITERATIONS = 400
CONTACT = 'selfcollide="auto" passive="true" condim="3" solref="0.01 1" solimp=".95 .99 .0001"'
ELASTICITY = 'young="2e4" poisson=".2" thickness="1e-3" damping="1e-4" elastic2d="bend"'
EDGE_SOLREF = "0.002 1"
"""The edge equality's solref. The default 0.02 s let the swung cloth stretch 96 % (0.005: 11 %, 0.002:
1.9 %; swing scene, 0.4 s). A time constant under 2 timesteps is stable here: the discrete integrator
evaluates solref spring-dampers at the end of the step (MuJoCo 3.13 changelog)."""
GRASP_SOLREF = EDGE_SOLREF
"""The grasp connects' solref."""


def model_xml(scene: PeerScene) -> str:
    """MJCF of the scene: ground plane, two mocap grippers, the flexcomp grid hanging below them.

    A ``count="R C 1"`` grid turned 90 degrees about y numbers its vertices row-major from the top
    row, our grid order (``PeerSim``); its vertex bodies are ``cloth_<i>``."""
    dt = scene.frame_dt / SUBSTEPS
    x = scene.rest_grid()
    a, b = scene.grasp_corners()
    centre = 0.5 * (x.min(0) + x.max(0))
    dz, dy = scene.length / (scene.rows - 1), scene.width / (scene.cols - 1)
    mass = scene.mass
    return f"""
<mujoco model="clothfling swing scene">
  <option timestep="{dt:.9f}" integrator="discrete" solver="CG" tolerance="1e-6"
          iterations="{ITERATIONS}" gravity="0 0 -9.81"/>
  <size memory="50M"/>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 .1" friction="{scene.friction} 0.005 0.0001"/>
    <body name="grip0" mocap="true" pos="{x[a, 0]} {x[a, 1]} {x[a, 2]}"/>
    <body name="grip1" mocap="true" pos="{x[b, 0]} {x[b, 1]} {x[b, 2]}"/>
    <flexcomp name="cloth" type="grid" dim="2" count="{scene.rows} {scene.cols} 1"
              spacing="{dz} {dy} {dz}" pos="{centre[0]} {centre[1]} {centre[2]}" axisangle="0 1 0 90"
              radius="{RADIUS}" mass="{mass}">
      <contact {CONTACT} friction="{scene.friction}"/>
      <edge equality="true" solref="{EDGE_SOLREF}"/>
      <elasticity {ELASTICITY}/>
    </flexcomp>
  </worldbody>
  <equality>
    <connect name="hold0" body1="cloth_{a}" body2="grip0" anchor="0 0 0" solref="{GRASP_SOLREF}"/>
    <connect name="hold1" body1="cloth_{b}" body2="grip1" anchor="0 0 0" solref="{GRASP_SOLREF}"/>
  </equality>
</mujoco>"""


class MujocoFlex:
    """E flex cloths, one simulation each of a ``mujoco.batch.Batch`` on all cores."""

    def __init__(self, scene: PeerScene, envs: int) -> None:
        import mujoco
        import mujoco.batch

        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_string(model_xml(scene))
        self._check_order(scene)
        self.envs = envs
        threads = min(envs, _cores())
        self.batch = mujoco.batch.Batch(self.model, nsim=envs, nthread=threads, persistent=True)
        self.batch.reset()
        self._spec = mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_EQ_ACTIVE
        self._n_eq = self.model.neq
        self._hold = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_EQUALITY, f"hold{i}") for i in (0, 1)]
        self._eq = np.ones(self._n_eq)  # (neq,) the flex's edge equality and the two holds
        x = scene.rest_grid()
        self._grasp = np.broadcast_to(x[list(scene.grasp_corners())], (envs, 2, 3)).copy()  # (E, 2, 3)
        self._x = np.broadcast_to(x, (envs, *x.shape)).copy()  # (E, N, 3) [m]
        self.ground_offset = RADIUS
        self.settings = {
            "engine": f"mujoco {mujoco.__version__}",
            "timestep": self.model.opt.timestep,
            "substeps_per_frame": SUBSTEPS,
            "integrator": "discrete",
            "solver": "CG",
            "iterations": ITERATIONS,
            "tolerance": 1e-6,
            "stretch": f"flexcomp edge equality, solref {EDGE_SOLREF}",
            "elasticity": ELASTICITY,
            "contact": f'{CONTACT} friction="{scene.friction}"',
            "radius": RADIUS,
            "grasp": f"equality/connect to mocap bodies, solref {GRASP_SOLREF}",
            "threads": threads,
            "air": "none",
        }

    def _check_order(self, scene: PeerScene) -> None:
        """The compiled vertices must be our grid's (the ``count``/``axisangle`` convention held)."""
        data = self._mj.MjData(self.model)
        self._mj.mj_forward(self.model, data)
        if not np.allclose(data.flexvert_xpos, scene.rest_grid(), atol=1e-6):
            raise RuntimeError("flexcomp grid vertices are not in the scene's row-major order")

    def step(self, grasp_w: np.ndarray) -> None:
        alpha = (np.arange(SUBSTEPS) + 1.0) / SUBSTEPS  # (S,)
        step = (grasp_w - self._grasp)[:, None]  # (E, 1, 2, 3) [m]
        path = self._grasp[:, None] + alpha[None, :, None, None] * step  # (E, S, 2, 3)
        eq = np.broadcast_to(self._eq, (self.envs, SUBSTEPS, self._n_eq))
        ctrl = np.concatenate([eq, path.reshape(self.envs, SUBSTEPS, 6)], axis=2)  # (E, S, neq + 6)
        # mjtState's order: eq_active (bit 9) before mocap_pos (bit 10)
        rec = self.batch.rollout(SUBSTEPS, control=ctrl, control_spec=self._spec, record=("flexvert_xpos",))
        self._x = rec["flexvert_xpos"][:, -1]  # (E, N, 3)
        self._grasp = grasp_w.copy()

    def release(self) -> None:
        self._eq[self._hold] = 0.0

    def positions(self) -> np.ndarray:
        return self._x


def _cores() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def maker(variant: str):
    """The ``drive`` builder (one variant: ``flex``)."""
    if variant != "flex":
        raise ValueError(f"mujoco variant {variant!r}: only 'flex'")
    return MujocoFlex
