"""``sim.xpbd_kernel = "block"``: the grid-cloth XPBD of ``XpbdCloth`` run as one block per env.

Why: the env-thread kernel gives a GPU only E threads; here each env is a block of ``block_dim``
lanes (``frame``, ``kernels``), so thousands of envs fill a GPU. Same construction,
layout, configs, snapshot/restore and public API as ``XpbdCloth`` (it is a subclass); only the
frame step and the pair search differ. The constraint order differs (colours instead of row-major
structural edges), so results agree with the env-thread path statistically, not bitwise
(tests/sim/test_block_kernel.py).

``run_frames`` steps a whole placement episode from a (E, F, 2, 3) target array. On CUDA it captures
the episode's frame loop once (pair search, frame kernel, the release) in a CUDA graph
(``wp.ScopedCapture``) and replays it with the targets copied in place; on the CPU Warp captures the
same launches into a CPU graph when asked (``graph=True``, the tests do). ``run_episode`` is
FlingEnv's episode in the same form: per-env release and end frames and the corner path are kernels
too (``episode``), so one graph per episode length serves every episode. The CUDA capture
and the CUDA launches at block_dim > 1 have not been run on a GPU yet: no GPU was at hand when this
was written; scripts/device-check.sh runs them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import warp as wp

from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim.formulas import pair_search
from clothfling.sim.materials import EnvMaterials
from clothfling.sim.xpbd.block import episode as EK
from clothfling.sim.xpbd.block import frame as BF
from clothfling.sim.xpbd.block import kernels as BK
from clothfling.sim.xpbd.warp.backend import XpbdCloth

CUDA_BLOCK_DIM = 64
"""Lanes per env block on CUDA: about one lane per constraint of the busiest colours at 21 x 21
(~200), 3 passes; structural rows keep 21 lanes busy. The device check sweeps 32 / 64 / 128."""


class BlockXpbdCloth(XpbdCloth):
    """``XpbdCloth`` stepped by the block-per-env kernels (``sim.xpbd_kernel = "block"``)."""

    def __init__(
        self,
        cloth: ClothCfg,
        sim: SimCfg,
        lengths: torch.Tensor,
        grasp_w: torch.Tensor,
        materials: EnvMaterials | None = None,
        span: EnvMaterials | None = None,
        block_dim: int | None = None,
    ):
        """As ``XpbdCloth``; ``block_dim`` lanes per env (CUDA; default CUDA_BLOCK_DIM, 1 on the CPU)."""
        super().__init__(cloth, sim, lengths, grasp_w, materials, span)
        cpu = self._wp_device.is_cpu
        self.block_dim = block_dim or (1 if cpu else CUDA_BLOCK_DIM)
        top = 1 if cpu and not wp.config.enable_cpu_blocks else 1024  # Warp runs one CPU lane by default
        if not 1 <= self.block_dim <= top:
            raise ConfigError(
                f"block_dim = {self.block_dim} out of range on {self.device}; allowed [1, {top}]"
            )
        d = self._wp_device
        e, cap, nc = self.num_envs, self._pair_cap, int(BK.NCOL) + 1
        self._f_tri = wp.zeros(2 * e * self.n_max, dtype=wp.vec3, device=d)  # (E*2*n_max,) scratch
        self._pmask = wp.zeros(e * self.n_max, dtype=int, device=d)  # (E*n_max,) colouring scratch
        self._pair_col = wp.zeros(e * cap, dtype=int, device=d)  # (E*cap,) scratch
        self._pair_order = wp.zeros(e * cap, dtype=int, device=d)  # (E*cap,) slots by colour
        self._pair_cstart = wp.zeros(e * nc, dtype=int, device=d)  # (E*(NCOL+1),)
        self._pair_cursor = wp.zeros(e * nc, dtype=int, device=d)  # (E*(NCOL+1),) scratch
        self._pair_ncol = wp.zeros(e, dtype=int, device=d)  # (E,) colours used this frame
        self._w_free = wp.from_torch(self._inv_mass.reshape(-1))  # (E*n_max,) view, updated in place
        copies = range(len(self._ranges) if self._pool is not None else 1)  # one module per CPU thread
        self._frame = [BF.frame_kernel(self.block_dim, k) for k in copies]
        self._pairs = [BF.pairs_kernel(self.block_dim, k) for k in copies]
        self._graph = None  # (key, graph, targets buffer) of the last captured episode
        self._episode: _Episode | None = None  # run_episode's buffers (and graph) of the last length
        self.use_graph = not cpu
        """Default of run_frames' and run_episode's ``graph``: capture and replay (CUDA), or launch
        frame by frame (CPU: the frames then run on ``sim.cpu_threads`` threads, a CPU graph on one)."""

    # ---- one frame ------------------------------------------------------------------------------

    def _find_pairs(self, threads: bool = True) -> None:
        """Cell centres, the grouped hash grid and every env's pair list (block kernel)."""
        reach, cell = pair_search(self.cloth, self.cols, self.rows_max)
        d = self._wp_device
        args = [self._x, self._rows, self.cols, self.n_max, self._centres]
        wp.launch(BF.centres_kernel, self.num_envs * self.n_max, args, device=d)
        self._grid.build(self._centres, cell, groups=self._groups)
        head = [self._grid.id, self._x, self._rows, self._rest, self._flags, self.cols, self.n_max]
        head += [self._pair_cap, reach, self._pair_p, self._pair_tri, self._pair_side]
        head += [self._pair_count, self._pair_overflow, self._pmask, self._pair_col, self._pair_order]
        head += [self._pair_cstart, self._pair_cursor, self._pair_ncol]
        self._launch_blocks(self._pairs, head, [], threads)

    def _frame_args(self, targets: wp.array, n_frames: int, frame: int) -> tuple[list, list]:
        """Head (before env0) and tail (after) arguments of the frame kernel."""
        head = [self._x, self._v, self._x_prev, self._w, self._lam, self._f, self._f_tri, self._rows]
        head += [self._rest, targets, n_frames, frame, self._g_from, self._g_to, self._held, self._flags]
        head += [self._mat]
        head += [self._pair_p, self._pair_tri, self._pair_side, self._pair_order, self._pair_cstart]
        head += [self._pair_ncol, self._pair_cap]
        return head, [self._params_wp]

    def _frame_launches(self, targets: wp.array, n_frames: int, frame: int, threads: bool) -> None:
        if self._grid is not None:
            self._find_pairs(threads)
        head, tail = self._frame_args(targets, n_frames, frame)
        self._launch_blocks(self._frame, head, tail, threads)

    def step(self, grasp_w: torch.Tensor) -> None:
        """Advance one control frame; held corners move linearly to ``grasp_w`` (E, 2, 3) [m]."""
        self._t["g_to3"].copy_(grasp_w)
        self.guard()  # the incoming state (``XpbdCloth.guard``); the frame kernel guards its own result
        self._frame_launches(self._g_to, 1, 0, threads=True)

    def _launch_blocks(self, kernels: list, head: list, tail: list, threads: bool) -> None:
        """One block of ``block_dim`` lanes per env, over all envs or over the CPU threads' env ranges
        in parallel, each thread with its own copy of the kernel (``frame``)."""
        d, bd = self._wp_device, self.block_dim
        if self._pool is None or not threads:
            wp.launch(kernels[0], dim=self.num_envs * bd, inputs=[*head, 0, *tail], block_dim=bd, device=d)
            return
        jobs = [
            self._pool.submit(wp.launch, kern, dim=n * bd, inputs=[*head, e0, *tail], block_dim=bd, device=d)
            for kern, (e0, n) in zip(kernels, self._ranges, strict=True)
        ]
        for j in jobs:
            j.result()

    # ---- a whole episode --------------------------------------------------------------------------

    def run_frames(
        self, targets_w: torch.Tensor, release_at: int | None = None, graph: bool | None = None
    ) -> None:
        """Step frames 1 .. F-1 of ``targets_w`` (E, F, 2, 3) [m], opening both grippers before frame
        ``release_at`` (FlingEnv._run's order); the result equals calling ``step`` per frame.

        ``graph`` (default ``use_graph``: on CUDA) captures the loop once per (F, release_at) and
        replays it, the targets copied into the captured buffer in place; a CPU graph runs the envs on
        one thread.
        """
        e, n_frames = self.num_envs, int(targets_w.shape[1])
        if targets_w.shape != (e, n_frames, 2, 3):
            raise ConfigError(f"targets_w must have shape ({e}, F, 2, 3), got {tuple(targets_w.shape)}")
        if release_at is not None and not 0 <= release_at < n_frames:
            raise ConfigError(f"release_at = {release_at} out of range; allowed [0, {n_frames - 1}] or None")
        use_graph = self.use_graph if graph is None else graph
        if not use_graph:
            for f in range(n_frames):
                if f == release_at:
                    self.set_grasped(torch.zeros(e, 2, dtype=torch.bool, device=self.device))
                if f > 0:
                    self.step(targets_w[:, f])
            return
        key = (n_frames, release_at, self._params)
        if self._graph is None or self._graph[0] != key:
            self._graph = (key, *self._capture(n_frames, release_at))
        _, g, buf = self._graph
        wp.to_torch(buf).view(e, n_frames, 2, 3).copy_(targets_w)
        wp.capture_launch(g)
        self._t["g_to3"].copy_(targets_w[:, -1])

    def _capture(self, n_frames: int, release_at: int | None):
        """Capture frames 1 .. F-1 (and the release) as one graph; returns (graph, targets buffer)."""
        d = self._wp_device
        buf = wp.zeros(self.num_envs * n_frames * 2, dtype=wp.vec3, device=d)  # (E*F*2,) [m]
        if self._grid is not None:
            self._grid.reserve(self.num_envs * self.n_max, with_groups=True)
        snap = self.snapshot()  # a warm-up frame loads every module before the capture
        self._frame_launches(buf, n_frames, 0, threads=False)
        everyone = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self.restore(snap, everyone)
        with wp.ScopedCapture(device=d, force_module_load=False) as cap:
            for f in range(n_frames):
                if f == release_at:
                    args = [self._held, self._w, self._w_free, self.cols, self.n_max]
                    wp.launch(BF.release_kernel, self.num_envs, args, device=d)
                if f > 0:
                    self._frame_launches(buf, n_frames, f, threads=False)
        self.restore(snap, everyone)  # a CPU capture may also run what it records
        return cap.graph, buf

    # ---- FlingEnv's episode -----------------------------------------------------------------------

    def run_episode(
        self,
        targets_w: torch.Tensor,
        release_at: torch.Tensor,
        end_at: torch.Tensor,
        graph: bool | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """FlingEnv's placement episode: step frames 1 .. F-1 of ``targets_w`` (E, F, 2, 3) [m]; env e
        opens both grippers before frame ``release_at[e]`` (E,) (never if it is not in [0, F)) and its
        terminal state is the one after frame ``end_at[e]`` (E,), in [0, F).

        Returns the terminal positions (E, n_max, 3) [m] (padding not collapsed), divergence at each
        env's end frame (E,) bool and the four corners (``corner_indices``) at every frame
        (E, F, 4, 3) [m] world; all copies. Equals FlingEnv's per-frame loop bitwise (tests). ``graph``
        (default ``use_graph``) captures the loop once per (F, kernel params) and replays it with the
        inputs copied in place. The release only opens grippers, where the loop's ``set_grasped`` also
        re-holds envs not yet released: the same for an episode that starts held, as FlingEnv's do.
        Each env freezes after its end frame, as in the loop (``freeze``), and stays so until restored.
        """
        e, n_frames = self.num_envs, int(targets_w.shape[1])
        if targets_w.shape != (e, n_frames, 2, 3):
            raise ConfigError(f"targets_w must have shape ({e}, F, 2, 3), got {tuple(targets_w.shape)}")
        for name, t in (("release_at", release_at), ("end_at", end_at)):
            if t.shape != (e,):
                raise ConfigError(f"{name} must have shape ({e},), got {tuple(t.shape)}")
        if not 0 <= int(end_at.min()) <= int(end_at.max()) < n_frames:
            raise ConfigError(f"end_at = {end_at.tolist()} out of range; allowed [0, {n_frames - 1}]")
        ep = self._episode_buffers(n_frames)
        ep.t["targets"].view(e, n_frames, 2, 3).copy_(targets_w)
        ep.t["release_at"].copy_(release_at)
        ep.t["end_at"].copy_(end_at)
        ep.t["corner_idx"].copy_(self.corner_indices().reshape(-1))
        if self.use_graph if graph is None else graph:
            key = (n_frames, self._params)
            if ep.key != key:
                ep.graph, ep.key = self._capture_episode(ep), key
            wp.capture_launch(ep.graph)
        else:
            for f in range(n_frames):
                self._episode_frame(ep, f, threads=True)
        if n_frames > 1:
            self._t["g_to3"].copy_(targets_w[:, -1])  # as ``step`` leaves it, flagged envs too
        self._t["flags"].copy_(ep.t["final_flag"])  # each env as at its end frame, where it froze
        self.freeze(torch.ones(e, dtype=torch.bool, device=self.device))
        final = ep.t["final_x"].view(e, self.n_max, 3).clone()
        corners = ep.t["corners"].view(n_frames, e, 4, 3).transpose(0, 1)  # (E, F, 4, 3) view
        return final, ep.t["final_flag"].bool(), corners.clone(memory_format=torch.contiguous_format)

    def _episode_buffers(self, n_frames: int) -> _Episode:
        """run_episode's device buffers for F = ``n_frames`` (kept while F stays the same)."""
        if self._episode is not None and self._episode.n_frames == n_frames:
            return self._episode
        d, e = self._wp_device, self.num_envs
        arrays = {
            "targets": wp.zeros(e * n_frames * 2, dtype=wp.vec3, device=d),  # (E*F*2,) [m]
            "release_at": wp.zeros(e, dtype=int, device=d),  # (E,)
            "end_at": wp.zeros(e, dtype=int, device=d),  # (E,)
            "corner_idx": wp.zeros(e * 4, dtype=int, device=d),  # (E*4,) local indices
            "corners": wp.zeros(n_frames * e * 4, dtype=wp.vec3, device=d),  # (F*E*4,) [m]
            "final_x": wp.zeros(e * self.n_max, dtype=wp.vec3, device=d),  # (E*n_max,) [m]
            "final_flag": wp.zeros(e, dtype=int, device=d),  # (E,)
        }
        self._episode = _Episode(n_frames, arrays, {k: wp.to_torch(a) for k, a in arrays.items()})
        return self._episode

    def _episode_frame(self, ep: _Episode, f: int, threads: bool) -> None:
        """Frame ``f`` of run_episode as launches only: release, step (f > 0), corners, terminal copy.

        The guard runs on the incoming state before frame 1 only, where ``step`` runs it before every
        frame: the frame kernel's fused guard has checked every later incoming state already, and
        nothing in the episode writes positions or velocities between frames.
        """
        d, a, e, n = self._wp_device, ep.a, self.num_envs, self.n_max
        args = [a["release_at"], f, self._held, self._w, self._w_free, self.cols, n]
        wp.launch(EK.release_at_kernel, e, args, device=d)
        if f == 1:
            self.guard()
        if f > 0:
            self._frame_launches(a["targets"], ep.n_frames, f, threads)
        wp.launch(EK.corners_kernel, e * 4, [self._x, a["corner_idx"], f, n, a["corners"]], device=d)
        args = [self._x, self._flags, a["end_at"], f, n, a["final_x"], a["final_flag"]]
        wp.launch(EK.final_kernel, e * n, args, device=d)

    def _capture_episode(self, ep: _Episode):
        """Capture run_episode's F frames as one graph; the cloth's state is left as it was."""
        d = self._wp_device
        if self._grid is not None:
            self._grid.reserve(self.num_envs * self.n_max, with_groups=True)
        snap, flags = self.snapshot(), self._t["flags"].clone()
        self._episode_frame(ep, min(1, ep.n_frames - 1), threads=False)  # loads every module first
        self._put_back(snap, flags)
        with wp.ScopedCapture(device=d, force_module_load=False) as cap:
            for f in range(ep.n_frames):
                self._episode_frame(ep, f, threads=False)
        self._put_back(snap, flags)  # a CPU capture also runs what it records
        return cap.graph

    def _put_back(self, snap, flags: torch.Tensor) -> None:
        """Restore ``snap`` in every env with its divergence flags (E,) as they were."""
        self.restore(snap, torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        self._t["flags"].copy_(flags)


@dataclass
class _Episode:
    """run_episode's buffers for one episode length: Warp arrays ``a`` (a graph's fixed pointers) and
    their torch views ``t``, written in place between replays."""

    n_frames: int
    a: dict[str, wp.array]
    t: dict[str, torch.Tensor]
    graph: object | None = None
    key: tuple | None = None  # (F, kernel params) the graph was captured for
