"""Newton ``SolverVBD`` behind the ``ClothBackend`` interface: the high-fidelity reference backend.

Layout: one Newton world per env, each holding exactly ``n_max`` particles, so the flat particle
array reshapes to the padded ``(E, n_max, 3)`` layout of ``sim.base`` without copies. Env ``e``'s
first ``rows[e] * cols`` particles are its cloth grid (local index ``row * cols + col``); the rest are
*padding particles*: inactive, massless, part of no triangle, parked 5 m above the grasp so that they
touch nothing. Self-contact in Newton is grouped per world, so cloths of different envs never collide.

Grasp: held corners are pinned particles (``ACTIVE`` flag cleared, mass 0) whose position is written
into both Newton states each substep, moving linearly to the frame's target with a consistent
velocity; releasing restores flag and mass.

Parameters from ``ClothCfg`` (metres, Newton defaults never used): the constitutive models and the
grid build are in ``sim.vbd.model``; further:

- lumped particle masses from ``areal_density``; velocity damping ``v *= exp(-damping dt)`` applied
  by our own kernel (the same semantics as the XPBD backend), so Newton's elastic damping is 0;
- ground plane z = 0 and cloth-cloth contact at ``thickness``; Coulomb friction ``friction`` on the
  ground shape and ``self_friction`` as the model's particle friction, which VBD uses between layers
  (and, combined with the shape's, against the ground: equal at the defaults). Both contacts are
  penalties of stiffness ``sim.vbd_contact_ke``; friction is mu times the penalty force, so the
  penalty must be stiff enough to resolve it (measured in ``SimCfg.vbd_contact_ke``).

Materials per env (``sim.materials.EnvMaterials``): each world's masses, springs (or membrane and
bending) and velocity damping are its own env's. Ground friction cannot differ between worlds: the
ground plane is one shape shared by all worlds, so every env uses ``cloth.friction`` whatever its
``materials.friction`` says (the XPBD backends do take it per env).

Aerodynamics: Newton has per-triangle drag/lift (``tri_drag``/``tri_lift``) only in
``SolverSemiImplicit``; ``SolverVBD`` ignores them. We therefore apply the XPBD backend's drag/lift
model (same formula and coefficients from ``ClothCfg``) as an explicit external force through
``particle_f``, which VBD's forward step reads, from the start-of-substep velocities.
"""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from clothfling.config import ClothCfg, ConfigError, SimCfg, check_range
from clothfling.sim.base import ClothState, grid_triangles
from clothfling.sim.formulas import velocity_decay
from clothfling.sim.materials import EnvMaterials
from clothfling.sim.vbd.kernels import aero, damp, pin_corners
from clothfling.sim.vbd.model import (
    add_springs,
    cloth_rotation,
    grid_colouring,
    grid_shape,
    lumped_masses,
    membrane_params,
    structural_edges,
)

CONTACT_KD = 1.0e-2
"""Contact damping [N s/m]."""
PAD_LIFT = 5.0
"""Padding particles are parked this far above the grasp [m]."""


class VbdCloth:
    """E cloths on Newton's ``SolverVBD``, one world each, behind the ``ClothBackend`` interface.

    ``substeps`` and ``iterations`` default to ``sim.vbd_substeps`` x ``sim.vbd_iterations`` (8 x 5:
    VBD's measured stable setting for this scene);
    ``sim.substeps``/``sim.iterations`` are tuned for XPBD and are not used here; ``sim.vbd_material``
    picks the constitutive model (module docstring).
    ``reshape`` rebuilds the Newton model (kernels stay compiled) and keeps the other envs' state.
    """

    def __init__(
        self,
        cloth: ClothCfg,
        sim: SimCfg,
        lengths: torch.Tensor,  # (E,) [m]
        grasp_w: torch.Tensor,  # (E, 2, 3) [m] world
        materials: EnvMaterials | None = None,  # (E,) per field; default: cloth's in every env
        *,
        substeps: int | None = None,
        iterations: int | None = None,
    ) -> None:
        iterations = sim.vbd_iterations if iterations is None else iterations
        substeps = sim.vbd_substeps if substeps is None else substeps
        self.material = sim.vbd_material
        check_range("vbd.substeps", substeps, 1, 1000)
        check_range("vbd.iterations", iterations, 1, 1000)
        self.contact_ke = sim.vbd_contact_ke
        if grasp_w.shape != (lengths.shape[0], 2, 3):
            raise ConfigError(
                f"grasp_w must have shape ({lengths.shape[0]}, 2, 3); got {tuple(grasp_w.shape)}"
            )
        self.cloth, self.sim = cloth, sim
        self.substeps, self.iterations = substeps, iterations
        self.device = sim.device
        self.num_envs = int(lengths.shape[0])
        self.cols, rows, self.rows_max = grid_shape(cloth, lengths)
        self.rows = rows.to(self.device)  # (E,) int64
        self.n_max = self.cols * self.rows_max
        self.lengths = lengths.detach().double().cpu().clone()  # (E,) [m]
        self.materials = EnvMaterials.fixed(cloth, self.num_envs)
        if materials is not None:
            materials.check(cloth, self.num_envs)
            self.materials = materials
        pairs, edge_row = structural_edges(self.rows_max, self.cols)
        self._edge_pairs = pairs.to(self.device)  # (K, 2)
        self._edge_row = edge_row.to(self.device)  # (K,)
        self._build(grasp_w.detach().double().cpu())
        self._grasped = torch.ones(self.num_envs, 2, dtype=torch.bool)  # (E, 2)
        self._apply_grasped()
        self._diverged = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)  # (E,)
        self._frozen = torch.zeros_like(self._diverged)  # (E,) by freeze()

    # ----------------------------------------------------------------------------------- build
    def _build(self, grasp_w: torch.Tensor) -> None:
        """(Re)build model, solver, states and contacts with every env hanging from ``grasp_w``."""
        import newton

        cloth, e_count = self.cloth, self.num_envs
        wp_device = "cuda:0" if self.device == "cuda" else self.device
        builder = newton.ModelBuilder(gravity=(0.0, 0.0, self.sim.gravity))
        ground = newton.ModelBuilder.ShapeConfig(mu=cloth.friction, ke=self.contact_ke, kd=CONTACT_KD)
        builder.add_ground_plane(cfg=ground)
        cell_x = cloth.width / (self.cols - 1)
        g = grasp_w.numpy()  # (E, 2, 3)
        for e in range(e_count):
            rows = int(self.rows[e])
            mat_e = self.materials.of(cloth, e)  # env e's material
            tri_ke, tri_ka, edge_ke = membrane_params(mat_e, self.material)
            cell_y = float(self.lengths[e]) / (rows - 1)
            builder.begin_world()
            start = len(builder.particle_q)
            builder.add_cloth_grid(
                pos=wp.vec3(*g[e, 0].tolist()),
                rot=cloth_rotation(g[e, 0], g[e, 1]),
                vel=wp.vec3(0.0, 0.0, 0.0),
                dim_x=self.cols - 1,
                dim_y=rows - 1,
                cell_x=cell_x,
                cell_y=cell_y,
                mass=1.0,
                tri_ke=tri_ke,
                tri_ka=tri_ka,
                tri_kd=0.0,
                tri_drag=0.0,
                tri_lift=0.0,
                edge_ke=edge_ke,
                edge_kd=0.0,
                particle_radius=cloth.thickness,
            )
            masses = lumped_masses(rows, self.cols, cell_x, cell_y, mat_e.areal_density)
            builder.particle_mass[start : start + masses.size] = masses.tolist()
            if self.material == "springs":
                add_springs(builder, start, rows, self.cols, mat_e)
            pad = (g[e, 0] + np.array([0.0, 0.0, PAD_LIFT])).tolist()
            for _ in range(self.n_max - rows * self.cols):
                builder.add_particle(wp.vec3(*pad), wp.vec3(0.0, 0.0, 0.0), 0.0, cloth.thickness, flags=0)
            builder.end_world()
        if self.material == "springs":
            builder.set_coloring(grid_colouring(e_count, self.rows_max, self.cols))
        else:
            builder.color(include_bending=True)
        model = builder.finalize(device=wp_device)
        model.soft_contact_ke = self.contact_ke
        model.soft_contact_kd = CONTACT_KD
        model.soft_contact_mu = cloth.self_friction  # VBD's self-contact friction
        self._model = model
        self._mass0 = model.particle_mass.numpy().copy()  # (E*n_max,) [kg], padding 0
        self._flags0 = model.particle_flags.numpy().copy()
        margin = cloth.thickness
        self._pipeline = newton.CollisionPipeline(model, soft_contact_gap=max(2 * margin, 0.01))
        self._contacts = self._pipeline.contacts()
        self._solver = newton.solvers.SolverVBD(
            model,
            iterations=self.iterations,
            particle_enable_self_contact=cloth.self_contact,
            particle_self_contact_margin=margin,
            particle_self_contact_gap=max(0.6 * cloth.spacing, 2 * margin),
        )
        self._s0, self._s1 = model.state(), model.state()
        self._control = model.control()
        self._tris = model.tri_indices
        self._grasp = grasp_w.float().to(self.device).clone()  # (E, 2, 3) [m] world
        base = torch.arange(e_count, dtype=torch.int32).unsqueeze(1) * self.n_max
        pin = base + torch.tensor([0, self.cols - 1], dtype=torch.int32)  # (E, 2) global
        dt = self.sim.frame_dt / self.substeps
        decay = [velocity_decay(d, dt) for d in self.materials.damping.tolist()]  # (E,) per substep
        self._decay = wp.array(np.repeat(np.array(decay, np.float32), self.n_max), device=wp_device)
        self._pin_idx = wp.array(pin.reshape(-1).numpy(), dtype=wp.int32, device=wp_device)
        self._pin_held = wp.zeros(2 * e_count, dtype=wp.int32, device=wp_device)
        self._p_from = wp.zeros(2 * e_count, dtype=wp.vec3, device=wp_device)
        self._p_to = wp.zeros(2 * e_count, dtype=wp.vec3, device=wp_device)

    def _apply_grasped(self) -> None:
        """Write the held/free state of the corners into Newton's flags and masses."""
        held = self._grasped.reshape(-1).numpy()  # (2E,)
        pins = self._pin_idx.numpy()
        flags, mass = self._flags0.copy(), self._mass0.copy()
        flags[pins[held]] &= ~1
        mass[pins[held]] = 0.0
        inv = np.where(mass > 0.0, 1.0 / np.where(mass > 0.0, mass, 1.0), 0.0)
        self._model.particle_flags.assign(flags)
        self._model.particle_mass.assign(mass.astype(np.float32))
        self._model.particle_inv_mass.assign(inv.astype(np.float32))
        self._pin_held.assign(held.astype(np.int32))

    # ------------------------------------------------------------------------------- accessors
    def positions(self) -> torch.Tensor:
        """(E, n_max, 3) [m] world, a zero-copy view that stays valid across steps."""
        return wp.to_torch(self._s0.particle_q).view(self.num_envs, self.n_max, 3)

    def velocities(self) -> torch.Tensor:
        """(E, n_max, 3) [m/s] world, a zero-copy view."""
        return wp.to_torch(self._s0.particle_qd).view(self.num_envs, self.n_max, 3)

    def active_mask(self) -> torch.Tensor:
        """(E, n_max) bool: real (non-padding) particles."""
        local = torch.arange(self.n_max, device=self.device).unsqueeze(0)  # (1, n_max)
        return local < (self.rows * self.cols).unsqueeze(1)

    def corner_indices(self) -> torch.Tensor:
        """(E, 4) int64 local indices of corners 0..3 (grasped 0, 1; free 2, 3)."""
        last = (self.rows - 1) * self.cols  # (E,)
        zero = torch.zeros_like(last)
        return torch.stack([zero, zero + self.cols - 1, last, last + self.cols - 1], 1)

    def triangles(self) -> torch.Tensor:
        """(F, 3) int64 local triangles of the padded grid (use with ``collapse_padding``)."""
        return grid_triangles(self.rows_max, self.cols, self.device)

    # ------------------------------------------------------------------------------- stepping
    def step(self, grasp_w: torch.Tensor) -> None:
        """Advance one control frame; held corners move linearly to ``grasp_w`` (E, 2, 3) [m]."""
        if grasp_w.shape != (self.num_envs, 2, 3):
            raise ConfigError(f"grasp_w must have shape ({self.num_envs}, 2, 3); got {tuple(grasp_w.shape)}")
        target = grasp_w.detach().to(self.device, torch.float32)  # (E, 2, 3)
        self._p_from.assign(wp.from_torch(self._grasp.reshape(-1, 3).contiguous(), dtype=wp.vec3))
        self._p_to.assign(wp.from_torch(target.reshape(-1, 3).contiguous(), dtype=wp.vec3))
        dt = self.sim.frame_dt / self.substeps
        cloth = self.cloth
        k_drag, k_lift = cloth.air_coefficients()
        s_in, s_out = self._s0, self._s1
        for s in range(self.substeps):
            self._pin(s_in, s / self.substeps)
            s_in.clear_forces()
            if cloth.air_density > 0.0 and (k_drag > 0.0 or k_lift > 0.0):
                wp.launch(
                    aero,
                    dim=self._model.tri_count,
                    inputs=[s_in.particle_q, s_in.particle_qd, self._tris, k_drag, k_lift],
                    outputs=[s_in.particle_f],
                )
            self._pipeline.collide(s_in, self._contacts)
            self._solver.step(s_in, s_out, self._control, self._contacts, dt)
            wp.launch(
                damp,
                dim=self._model.particle_count,
                inputs=[s_out.particle_qd, self._model.particle_flags, self._decay],
            )
            self._pin(s_out, (s + 1) / self.substeps)
            s_in, s_out = s_out, s_in
        if s_in is not self._s0:  # odd substeps: keep the torch views on state 0 valid
            wp.copy(self._s0.particle_q, s_in.particle_q)
            wp.copy(self._s0.particle_qd, s_in.particle_qd)
        self._grasp = target.clone()
        self._diverged |= self._check_divergence() & ~self._frozen

    def _pin(self, state, alpha: float) -> None:
        """Held corners at fraction ``alpha`` of the way from the frame's start to its target."""
        inputs = [
            state.particle_q,
            state.particle_qd,
            self._pin_idx,
            self._pin_held,
            self._p_from,
            self._p_to,
        ]
        wp.launch(pin_corners, dim=2 * self.num_envs, inputs=[*inputs, alpha, 1.0 / self.sim.frame_dt])

    def set_grasped(self, grasped: torch.Tensor) -> None:
        """(E, 2) bool: release (False) or hold (True) each grasped corner from the next frame on.

        A corner grasped again is snapped to its grasp target (the gripper closes on it).
        """
        if grasped.shape != (self.num_envs, 2):
            raise ConfigError(f"grasped must have shape ({self.num_envs}, 2); got {tuple(grasped.shape)}")
        self._grasped = grasped.detach().bool().cpu().clone()
        self._apply_grasped()

    def max_stretch(self) -> torch.Tensor:
        """(E,) max structural edge length / rest length over each env's real edges."""
        x = self.positions()  # (E, n_max, 3)
        a, b = self._edge_pairs[:, 0], self._edge_pairs[:, 1]
        length = torch.linalg.norm(x[:, a] - x[:, b], dim=-1)  # (E, K) [m]
        horiz = (b - a) == 1  # (K,)
        cell_y = (self.lengths.to(self.device).float() / (self.rows - 1).float()).unsqueeze(1)  # (E, 1)
        rest = torch.where(horiz.unsqueeze(0), self.cloth.width / (self.cols - 1), cell_y)  # (E, K)
        valid = self._edge_row.unsqueeze(0) < self.rows.unsqueeze(1)  # (E, K)
        ratio = torch.where(valid, length / rest, torch.zeros_like(length))
        return torch.nan_to_num(ratio, nan=float("inf")).amax(1)

    def _check_divergence(self) -> torch.Tensor:
        """(E,) bool: NaN/Inf, a particle faster than sim.max_speed, or an edge beyond sim.max_stretch."""
        mask = self.active_mask().unsqueeze(-1)  # (E, n_max, 1)
        x, v = self.positions(), self.velocities()
        bad = ~torch.isfinite(torch.where(mask, x, 0.0)).all(-1).all(-1)
        bad |= ~torch.isfinite(torch.where(mask, v, 0.0)).all(-1).all(-1)
        speed = torch.linalg.norm(torch.where(mask, v, 0.0), dim=-1).amax(1)  # (E,)
        bad |= torch.nan_to_num(speed, nan=float("inf")) > self.sim.max_speed
        return bad | (self.max_stretch() > self.sim.max_stretch)

    def diverged(self) -> torch.Tensor:
        """(E,) bool: NaN/Inf, runaway speed or stretch seen since the env was last restored."""
        return self._diverged.clone()

    def freeze(self, env_mask: torch.Tensor) -> None:
        """``ClothBackend.freeze``: Newton steps every env as one model, so a frozen env still moves;
        only its divergence stays as it was."""
        self._frozen |= env_mask.to(self.device).bool()

    # ------------------------------------------------------------------------ snapshot / reset
    def snapshot(self) -> ClothState:
        """A deep copy of the current state."""
        return ClothState(
            positions=self.positions().clone(),
            velocities=self.velocities().clone(),
            grasped=self._grasped.clone().to(self.device),
            grasp_w=self._grasp.clone(),
        )

    def restore(self, state: ClothState, env_mask: torch.Tensor) -> None:
        """Copy ``state`` back into the envs where ``env_mask`` (E,) is True; clears their flags."""
        m = env_mask.to(self.device).bool()  # (E,)
        if m.shape != (self.num_envs,):
            raise ConfigError(f"env_mask must have shape ({self.num_envs},); got {tuple(m.shape)}")
        for view, src in ((self.positions(), state.positions), (self.velocities(), state.velocities)):
            view[m] = src.to(self.device)[m]
        self._grasp[m] = state.grasp_w.to(self.device)[m]
        grasped = self._grasped.clone()
        grasped[m.cpu()] = state.grasped.cpu()[m.cpu()]
        self._grasped = grasped
        self._apply_grasped()
        self._diverged &= ~m
        self._frozen &= ~m
        world_mask = wp.from_torch(torch.cat([m, m.new_zeros(1)]).contiguous(), dtype=wp.bool)  # + global
        self._solver.reset(self._s0, world_mask=world_mask, flags=0)

    def reshape(
        self,
        env_mask: torch.Tensor,
        lengths: torch.Tensor,
        grasp_w: torch.Tensor,
        materials: EnvMaterials | None = None,
    ) -> None:
        """Give the envs in ``env_mask`` (E,) new lengths (E,) [m] and ``materials`` (default: their
        current ones), hanging at rest-free from ``grasp_w``.

        Newton cannot resize a world in place, so the model is rebuilt; the other envs keep their state.
        """
        m = env_mask.detach().bool().cpu()  # (E,)
        if materials is not None:
            materials.check(self.cloth, self.num_envs)
            self.materials = self.materials.where(m, materials)
        keep = self.snapshot()
        new_lengths = torch.where(m, lengths.detach().double().cpu(), self.lengths)  # (E,)
        _, rows, _ = grid_shape(self.cloth, new_lengths)
        hang = torch.where(m.view(-1, 1, 1), grasp_w.detach().cpu().float(), self._grasp.cpu())  # (E, 2, 3)
        self.lengths, self.rows = new_lengths, rows.to(self.device)
        self._build(hang.double())
        self._grasped = torch.where(m.view(-1, 1), torch.ones_like(self._grasped), self._grasped)
        keep.grasped = self._grasped.to(self.device)
        self.restore(keep, ~m)
        self._diverged &= ~m.to(self.device)
        self._frozen &= ~m.to(self.device)
