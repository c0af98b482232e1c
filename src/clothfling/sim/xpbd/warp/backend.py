"""The Warp cloth backend: batched grid-cloth XPBD, one thread per env (see ``kernels``); the reference.

Each env is a ``rows[e] x cols`` grid with its own length: ``rows = round(L / spacing) + 1`` and the
exact row spacing ``L / (rows - 1)``, so every cloth has its true size at a near-common resolution.
Particle masses are the areal density times each particle's Voronoi area (corners 1/4, edges 1/2),
so the total mass is exactly ``density * W * L``. State lives in flat Warp arrays; ``positions()`` and
``velocities()`` are zero-copy torch views of them.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import torch
import warp as wp

from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim.base import ClothState, split_ranges
from clothfling.sim.formulas import alpha_tilde, pair_search, rows_for_length
from clothfling.sim.materials import EnvMaterials, MaterialRanges, kernel_table, material_span
from clothfling.sim.xpbd import contact
from clothfling.sim.xpbd.params import FrameParams
from clothfling.sim.xpbd.shortcuts import span_shortcuts, xpbd_shortcuts
from clothfling.sim.xpbd.warp import kernels as K


def _voronoi_weights(rows: int, cols: int) -> torch.Tensor:
    """(rows, cols) fraction of a cell area each particle owns: 1 inside, 1/2 edges, 1/4 corners."""
    wr = torch.ones(rows, dtype=torch.float64)
    wc = torch.ones(cols, dtype=torch.float64)
    wr[[0, -1]] = 0.5
    wc[[0, -1]] = 0.5
    return wr[:, None] * wc[None, :]


class XpbdCloth:
    """E grid cloths of width ``cloth.width`` and per-env lengths, hanging from two grasped corners.

    Implements ``clothfling.sim.base.ClothBackend``. Frames, corner order and padded layout are the
    ones documented in ``base.py``.
    """

    def __init__(
        self,
        cloth: ClothCfg,
        sim: SimCfg,
        lengths: torch.Tensor,
        grasp_w: torch.Tensor,
        materials: EnvMaterials | None = None,
        span: EnvMaterials | None = None,
    ):
        """lengths (E,) [m] in [cloth.length_min, cloth.length_max]; grasp_w (E, 2, 3) [m] world;
        materials per env (default: ``cloth``'s material in every env); ``span`` the materials every env
        may have (``span_shortcuts``; default: ``cloth``'s alone without ``materials``, else its hull
        with every named material's, ``MaterialRanges()``)."""
        wp.init()
        self.cloth, self.sim = cloth, sim
        if span is None:
            span = material_span(cloth, None if materials is None else MaterialRanges())
        self.span = span
        self.device = sim.device
        self._wp_device = wp.get_device(sim.device)
        self.num_envs = int(lengths.shape[0])
        if self.num_envs < 1:
            raise ConfigError("lengths must hold at least one env (shape (E,) with E >= 1)")
        self.cols = rows_for_length(cloth.width, cloth.spacing)
        self.rows_max = rows_for_length(cloth.length_max, cloth.spacing)
        self.n_max = self.cols * self.rows_max
        e, n = self.num_envs, self.num_envs * self.n_max
        zeros3 = dict(dtype=wp.vec3, device=self._wp_device)
        self._x = wp.zeros(n, **zeros3)  # (E*n_max,) [m] world
        self._v = wp.zeros(n, **zeros3)  # (E*n_max,) [m/s] world
        self._x_prev = wp.zeros(n, **zeros3)  # substep scratch
        self._f = wp.zeros(n, **zeros3)  # (E*n_max,) [N] aerodynamic force scratch
        self._w = wp.zeros(n, dtype=float, device=self._wp_device)  # (E*n_max,) [1/kg], held = 0
        self._lam = wp.zeros(n * K.LAM_SLOTS, dtype=float, device=self._wp_device)  # XPBD multipliers
        self._rows = wp.zeros(e, dtype=int, device=self._wp_device)  # (E,)
        self._rest = wp.zeros(e, dtype=wp.vec2, device=self._wp_device)  # (E,) [m] (col, row) spacing
        self._g_from = wp.zeros(2 * e, **zeros3)  # (E*2,) [m] grasp at frame start
        self._g_to = wp.zeros(2 * e, **zeros3)  # (E*2,) [m] grasp target of the frame
        self._held = wp.zeros(2 * e, dtype=int, device=self._wp_device)  # (E*2,)
        self._flags = wp.zeros(e, dtype=int, device=self._wp_device)  # (E,)
        self._mat = wp.zeros(e, dtype=wp.vec4, device=self._wp_device)  # (E,) materials.KERNEL_FIELDS
        self.materials = EnvMaterials.fixed(cloth, e)  # (E,) per field, float64 CPU
        self._inv_mass = torch.zeros(e, self.n_max, device=self.device)  # (E, n_max) [1/kg], free
        self._frozen = torch.zeros(e, dtype=torch.bool, device=self.device)  # (E,) by freeze()
        self._frozen_div = torch.zeros_like(self._frozen)  # (E,) diverged() when frozen
        self._alloc_contact()
        self._t = {
            name: wp.to_torch(getattr(self, f"_{name}"))
            for name in ("x", "v", "w", "rows", "rest", "g_from", "g_to", "held", "flags", "mat")
        }
        self._t["x3"] = self._t["x"].view(e, self.n_max, 3)
        self._t["v3"] = self._t["v"].view(e, self.n_max, 3)
        self._t["g_to3"] = self._t["g_to"].view(e, 2, 3)
        self._t["g_from3"] = self._t["g_from"].view(e, 2, 3)
        self._t["held2"] = self._t["held"].view(e, 2)
        self._ranges, self._pool = self._thread_ranges(sim.cpu_threads)
        all_envs = torch.ones(e, dtype=torch.bool, device=self.device)
        self.reshape(all_envs, lengths, grasp_w, materials)

    # ---- construction -------------------------------------------------------------------------

    def _alloc_contact(self) -> None:
        """Self-contact pair lists (E * cap,) and the grouped hash grid; empty when switched off."""
        e, d = self.num_envs, self._wp_device
        on = self.cloth.self_contact
        self._pair_cap = self.cloth.self_contact_pairs * self.n_max if on else 1
        n_pairs = e * self._pair_cap
        self._pair_p = wp.zeros(n_pairs, dtype=int, device=d)
        self._pair_tri = wp.zeros(n_pairs, dtype=wp.vec3i, device=d)
        self._pair_side = wp.zeros(n_pairs, dtype=float, device=d)
        self._pair_count = wp.zeros(e, dtype=int, device=d)  # (E,) pairs this frame
        self._pair_overflow = wp.zeros(e, dtype=int, device=d)  # (E,) pairs dropped this frame
        self._groups = wp.zeros(e * self.n_max, dtype=int, device=d)  # env id, -1 = no cell
        self._centres = wp.zeros(e * self.n_max, dtype=wp.vec3, device=d)  # (E*n_max,) [m] quad centres
        # 32^3 cells: a build clears every cell, so 128^3 cost 100 us per env-frame (measured); wrapped
        # collisions only add candidates that the distance test rejects
        self._grid = wp.HashGrid(32, 32, 32, device=d) if on else None

    def _find_pairs(self) -> None:
        """Rebuild the grouped hash grid and every env's (particle, triangle) pair list."""
        reach, cell = pair_search(self.cloth, self.cols, self.rows_max)
        d = self._wp_device
        wp.launch(
            contact.centres_kernel,
            self.num_envs,
            [self._x, self._rows, self.cols, self.n_max, self._centres],
            device=d,
        )
        self._grid.build(self._centres, cell, groups=self._groups)
        args = [self._grid.id, self._x, self._rows, self._rest, self._flags, self.cols, self.n_max]
        args += [self._pair_cap, reach, self._pair_p, self._pair_tri, self._pair_side]
        args += [self._pair_count, self._pair_overflow]
        self._launch_ranges(contact.candidates_kernel, args, [])

    def contact_pairs(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(E,) int pairs found in the last frame and (E,) int pairs dropped for lack of capacity."""
        return wp.to_torch(self._pair_count), wp.to_torch(self._pair_overflow)

    def _kernel_params(self) -> FrameParams:
        """Scalar kernel arguments; compliances become alpha-tilde (``formulas.alpha_tilde``). Also writes
        the per-env kernel materials (``materials.kernel_table``) and checks every env against the
        shortcuts."""
        c, s = self.cloth, self.sim
        dt = s.frame_dt / s.substeps
        table, a_bend = kernel_table(self.materials, dt)  # (E, 4) float32, (E,) float64
        self._t["mat"].copy_(table.to(self.device))
        a_stretch = alpha_tilde(c.stretch_compliance, dt)
        self.shortcuts = span_shortcuts(c, s, self.span) if s.xpbd_shortcuts else (0, 0)
        inv = self._inv_mass.cpu()  # (E, n_max) [1/kg]
        w_min = torch.where(inv > 0, inv, torch.inf).amin(1)  # (E,) free inverse masses per env
        own = xpbd_shortcuts(a_stretch, a_bend, w_min, inv.amax(1))
        if any(f > o for f, o in zip(self.shortcuts, own, strict=True)):
            raise ConfigError(
                "materials lie outside the span (lo, hi) the XPBD shortcuts were chosen for: pass it "
                f"as span (areal_density {self.span.areal_density.tolist()} kg/m^2 now) or set "
                "sim.xpbd_shortcuts = False"
            )
        bend_once, stretch_rigid = self.shortcuts
        k_drag, k_lift = c.air_coefficients()
        return FrameParams(
            cols=self.cols,
            n_max=self.n_max,
            substeps=s.substeps,
            iterations=s.iterations,
            stretch_passes=s.stretch_passes,
            bend_once=bend_once,
            stretch_rigid=stretch_rigid,
            aero_every=s.aero_every,
            dt=dt,
            gravity=s.gravity,
            a_stretch=a_stretch,
            k_drag=k_drag,
            k_lift=k_lift,
            thickness=c.thickness,
            mu_self=c.self_friction,
            max_speed=s.max_speed,
            max_stretch=s.max_stretch,
        )

    def _thread_ranges(self, threads: int) -> tuple[list[tuple[int, int]], ThreadPoolExecutor | None]:
        """Split envs into contiguous (first, count) ranges, one per CPU thread (CPU only).

        Warp runs a CPU kernel on the calling thread and ctypes drops the GIL during the call, so
        launches on disjoint env ranges from two Python threads use two cores.
        """
        return split_ranges(self.num_envs, threads if self._wp_device.is_cpu else 1)

    def _check_lengths(self, lengths: torch.Tensor) -> None:
        lo, hi = self.cloth.length_min, self.cloth.length_max
        if lengths.ndim != 1 or lengths.shape[0] != self.num_envs:
            raise ConfigError(f"lengths must have shape ({self.num_envs},), got {tuple(lengths.shape)}")
        if not bool(((lengths >= lo - 1e-9) & (lengths <= hi + 1e-9)).all()):
            raise ConfigError(f"lengths = {lengths.tolist()} out of range; allowed [{lo:g}, {hi:g}] m")

    def reshape(
        self,
        env_mask: torch.Tensor,
        lengths: torch.Tensor,
        grasp_w: torch.Tensor,
        materials: EnvMaterials | None = None,
    ) -> None:
        """Rebuild envs in ``env_mask`` (E,) as cloths of ``lengths`` (E,) [m] hanging from grasp_w,
        of ``materials`` (default: their current ones).

        The cloth hangs straight down from the grasped edge (row 0 between the two grasp points),
        at rest length and zero velocity; both corners are held. Off-mask envs are untouched.
        """
        self._check_lengths(lengths)
        if materials is not None:
            materials.check(self.cloth, self.num_envs)
            self.materials = self.materials.where(env_mask, materials)
        if grasp_w.shape != (self.num_envs, 2, 3):
            raise ConfigError(f"grasp_w must have shape ({self.num_envs}, 2, 3), got {tuple(grasp_w.shape)}")
        dev = self.device
        env_mask = env_mask.to(dev)
        idx = torch.nonzero(env_mask).flatten().tolist()
        x = self._t["x3"].clone()
        inv = self._inv_mass.clone()
        rows_t = self._t["rows"].clone()
        rest_t = self._t["rest"].clone()
        c = self.cols
        dx = self.cloth.width / (c - 1)
        for e in idx:
            L = float(lengths[e])
            r = rows_for_length(L, self.cloth.spacing)
            dy = L / (r - 1)
            g = grasp_w[e].to(dev, torch.float32)
            s = torch.linspace(0, 1, c, device=dev)[:, None]
            edge = g[0] * (1 - s) + g[1] * s  # (cols, 3) row 0
            drop = torch.arange(r, device=dev, dtype=torch.float32)[:, None] * dy
            pos = edge[None].repeat(r, 1, 1)  # (r, cols, 3)
            pos[..., 2] -= drop
            x[e].zero_()
            x[e, : r * c] = pos.reshape(-1, 3)
            m = float(self.materials.areal_density[e]) * dx * dy * _voronoi_weights(r, c)
            inv[e].zero_()
            inv[e, : r * c] = (1.0 / m).reshape(-1).to(dev, torch.float32)
            rows_t[e] = r
            rest_t[e] = torch.tensor([dx, dy], device=dev)
        m3 = env_mask[:, None, None]
        self._t["x3"].copy_(torch.where(m3, x, self._t["x3"]))
        self._t["v3"].copy_(torch.where(m3, torch.zeros_like(x), self._t["v3"]))
        self._inv_mass.copy_(torch.where(env_mask[:, None], inv, self._inv_mass))
        self._t["rows"].copy_(rows_t)
        self._t["rest"].copy_(rest_t)
        g = grasp_w.to(dev, torch.float32)
        self._t["g_to3"].copy_(torch.where(m3, g, self._t["g_to3"]))
        self._t["g_from3"].copy_(torch.where(m3, g, self._t["g_from3"]))
        held = torch.where(env_mask[:, None], torch.ones_like(self._t["held2"]), self._t["held2"])
        self._t["held2"].copy_(held)
        self._clear_flags(env_mask)
        self._sync_inverse_mass()
        self.rows = self._t["rows"].to(torch.int64)
        self._params = self._kernel_params()  # the shortcuts depend on the particle masses
        self._params_wp = self._params.warp()  # the frame kernels' struct argument
        env_id = torch.arange(self.num_envs, device=dev, dtype=torch.int32)[:, None]
        local = torch.arange(self.n_max, device=dev)
        has_cell = (local[None] < ((self.rows - 1) * self.cols)[:, None]) & (
            local % self.cols < self.cols - 1
        )
        groups = torch.where(has_cell, env_id, -1)  # (E, n_max): slot i00 of a real cell
        wp.to_torch(self._groups).copy_(groups.reshape(-1))

    def _sync_inverse_mass(self) -> None:
        """w = free inverse mass, with held corners 0 so that constraints treat them as kinematic."""
        w = self._inv_mass.clone()  # (E, n_max)
        held = self._t["held2"].bool()  # (E, 2)
        w[:, 0] = torch.where(held[:, 0], torch.zeros_like(w[:, 0]), w[:, 0])
        w[:, self.cols - 1] = torch.where(held[:, 1], torch.zeros_like(w[:, 0]), w[:, self.cols - 1])
        self._t["w"].copy_(w.reshape(-1))

    # ---- ClothBackend -------------------------------------------------------------------------

    def positions(self) -> torch.Tensor:
        """(E, n_max, 3) [m] world; zero-copy view (padding rows are zero)."""
        return self._t["x3"]

    def velocities(self) -> torch.Tensor:
        """(E, n_max, 3) [m/s] world; zero-copy view."""
        return self._t["v3"]

    def active_mask(self) -> torch.Tensor:
        """(E, n_max) bool: real (non-padding) particles."""
        local = torch.arange(self.n_max, device=self.device)[None, :]
        return local < (self.rows.to(self.device) * self.cols)[:, None]

    def corner_indices(self) -> torch.Tensor:
        """(E, 4) int64 local indices of corners 0..3 (see base.py)."""
        last = (self.rows.to(self.device) - 1) * self.cols  # (E,)
        zero = torch.zeros_like(last)
        return torch.stack([zero, zero + self.cols - 1, last, last + self.cols - 1], dim=1)

    def masses(self) -> torch.Tensor:
        """(E, n_max) [kg] particle masses (0 on padding)."""
        inv = self._inv_mass
        return torch.where(inv > 0, 1.0 / inv.clamp_min(1e-30), torch.zeros_like(inv))

    def step(self, grasp_w: torch.Tensor) -> None:
        """Advance one control frame; held corners move linearly to ``grasp_w`` (E, 2, 3) [m]."""
        self._t["g_to3"].copy_(grasp_w)
        K_args = [self._x, self._v, self._x_prev, self._f, self._w, self._lam, self._rows, self._rest]
        K_args += [self._g_from, self._g_to, self._held, self._flags, self._mat]
        K_args += [self._pair_p, self._pair_tri, self._pair_side, self._pair_count, self._pair_cap]
        self.guard()  # the incoming state: written from outside (a view, a restore) since the last frame
        if self._grid is not None:
            self._find_pairs()
        self._launch_ranges(K.frame_kernel, K_args, [self._params_wp])
        self.guard()

    def guard(self) -> None:
        """Flag (and freeze) every env whose state is non-finite, too fast or overstretched right now.

        ``step`` runs it after the frame and also before: a corrupted state written between frames
        (through the zero-copy views) would otherwise be integrated first, and a frame's drag and ground
        contact can absorb a velocity spike into a plausible state that no check ever sees.
        """
        args = [self._x, self._v, self._rows, self._rest, self._flags, self.cols, self.n_max]
        args += [self._params.max_speed, self._params.max_stretch]
        wp.launch(K.guard_kernel, dim=self.num_envs, inputs=args, device=self._wp_device)

    def _launch_ranges(self, kernel, head: list, tail: list) -> None:
        """Launch a per-env kernel ``kernel(*head, env0, *tail)`` over the env ranges, one per thread."""
        d = self._wp_device
        if self._pool is None:
            wp.launch(kernel, dim=self.num_envs, inputs=[*head, 0, *tail], device=d)
            return
        jobs = [
            self._pool.submit(wp.launch, kernel, dim=n, inputs=[*head, e0, *tail], device=d)
            for e0, n in self._ranges
        ]
        for j in jobs:
            j.result()

    def set_grasped(self, grasped: torch.Tensor) -> None:
        """(E, 2) bool: hold (True) or release (False) each grasped corner from the next frame on."""
        if grasped.shape != (self.num_envs, 2):
            raise ConfigError(f"grasped must have shape ({self.num_envs}, 2), got {tuple(grasped.shape)}")
        self._t["held2"].copy_(grasped.to(self.device).to(torch.int32))
        self._sync_inverse_mass()

    def grasped(self) -> torch.Tensor:
        """(E, 2) bool: which grasped corners are held."""
        return self._t["held2"].bool()

    def diverged(self) -> torch.Tensor:
        """(E,) bool: flagged since the env was last restored or reshaped (frozen: before the freeze)."""
        return torch.where(self._frozen, self._frozen_div, self._t["flags"].bool())

    def freeze(self, env_mask: torch.Tensor) -> None:
        """Stop advancing the envs in ``env_mask`` (E,) until restored or reshaped, so that an env whose
        episode is over costs no more frames: every kernel skips a flagged env, as it does a diverged
        one. Their positions stay; diverged() keeps its value for them."""
        m = env_mask.to(self.device)
        self._frozen_div = torch.where(m & ~self._frozen, self.diverged(), self._frozen_div)
        self._frozen |= m
        self._t["flags"].masked_fill_(m, 1)

    def _clear_flags(self, env_mask: torch.Tensor) -> None:
        """Clear the divergence flags and the freeze of the envs in ``env_mask`` (E,)."""
        self._t["flags"].masked_fill_(env_mask, 0)
        self._frozen &= ~env_mask

    def snapshot(self) -> ClothState:
        """A deep copy of positions, velocities, grasp flags and grasp positions."""
        return ClothState(
            positions=self._t["x3"].clone(),
            velocities=self._t["v3"].clone(),
            grasped=self.grasped().clone(),
            grasp_w=self._t["g_to3"].clone(),
        )

    def restore(self, state: ClothState, env_mask: torch.Tensor) -> None:
        """Copy ``state`` into envs where ``env_mask`` (E,) is True and clear their divergence flags.

        The snapshot must come from cloths of the same lengths (reshape first if lengths changed).
        """
        m = env_mask.to(self.device)
        m3 = m[:, None, None]
        self._t["x3"].copy_(torch.where(m3, state.positions, self._t["x3"]))
        self._t["v3"].copy_(torch.where(m3, state.velocities, self._t["v3"]))
        g = state.grasp_w.to(self.device)
        self._t["g_to3"].copy_(torch.where(m3, g, self._t["g_to3"]))
        self._t["g_from3"].copy_(torch.where(m3, g, self._t["g_from3"]))
        held = torch.where(m[:, None], state.grasped.to(self.device).int(), self._t["held2"])
        self._t["held2"].copy_(held)
        self._clear_flags(m)
        self._sync_inverse_mass()
