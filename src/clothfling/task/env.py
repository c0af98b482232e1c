"""FlingEnv: the paper's task as an RSL-RL ``VecEnv`` where one step is one whole placement episode."""

from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from clothfling.config import ClothCfg, EnvCfg
from clothfling.motion.dmp import placement_trajectory
from clothfling.motion.probing import probe_trajectory, sample_frames
from clothfling.robot import retime as lim
from clothfling.robot.dual_arm import start_posture
from clothfling.robot.scene import make_scene
from clothfling.sim import EnvMaterials, draw_materials, make_cloth
from clothfling.sim.base import collapse_padding, grid_triangles
from clothfling.sim.materials import material_span
from clothfling.task import coverage as cov
from clothfling.task import mesh
from clothfling.task import rewards as rew
from clothfling.task.episode import EpisodeResult, Recording, fling_measures, peak_speed
from clothfling.task.memory import check_fits
from clothfling.task.observations import build_observation, oracle_features

NUM_ACTIONS = 55
SETTLE_HANG_S = 1.5  # the hanging cloth comes to rest from its straight build (measured: KE < 1e-4 J)


def uniform_lengths(cloth: ClothCfg, n: int, generator: torch.Generator) -> torch.Tensor:
    """(n,) cloth lengths [m] drawn from U[length_min, length_max]."""
    u = torch.rand(n, generator=generator, dtype=torch.float64)
    return cloth.length_min + (cloth.length_max - cloth.length_min) * u


def draw_lengths(cfg: EnvCfg, n: int, generator: torch.Generator) -> torch.Tensor:
    """(n,) training cloth lengths [m]: uniform, or all length_max for single-length."""
    if cfg.method == "single-length":
        return torch.full((n,), cfg.cloth.length_max, dtype=torch.float64)
    return uniform_lengths(cfg.cloth, n, generator)


def env_materials(cfg: EnvCfg, n: int, generator: torch.Generator) -> EnvMaterials:
    """(n,) training materials: ``cfg.cloth``'s in every env (fixed, single; draws nothing, so the
    generator's stream is the paper setup's), or drawn from ``cfg.material.ranges`` (random)."""
    if cfg.material.mode != "random":
        return EnvMaterials.fixed(cfg.cloth, n)
    return draw_materials(cfg.material.ranges, n, generator)


def env_span(cfg: EnvCfg) -> EnvMaterials:
    """(2,) the lowest and highest material any env of ``cfg`` may have: ``cfg.cloth``'s alone when
    fixed, else its hull with ``cfg.material.ranges`` (single trains on one material and is evaluated
    on the ranges). The cloth's batch-wide solver choices come from it, not from the batch."""
    return material_span(cfg.cloth, None if cfg.material.mode == "fixed" else cfg.material.ranges)


class FlingEnv(VecEnv):
    """Dynamic bimanual cloth placement (paper Sections IV-D to IV-G).

    Hook order.
    Construction: draw lengths, then materials (seeded, ``cfg.material``) -> start posture by IK ->
    build cloths hanging from the TCPs -> settle ``SETTLE_HANG_S`` -> snapshot (the episode start) ->
    probe (scripted 3 s motion, 8 samples) -> build the 92-dim observation (+ the oracle's 6) ->
    restore the snapshot.
    ``step(actions)``: check actions -> DMP placement trajectory (E, T+1, 2) -> dual-arm IK -> limits
    (``cfg.limits``: "time-scale" checks every placement with ``robot.feasibility`` and slows the
    infeasible ones down where they are too fast, ``robot.retime``, so env e's motion lasts J_e >= T frames;
    "velocity" does so for joint position and velocity alone; "off" runs the commanded motion) ->
    restore the start snapshot -> J_e frames with the grasped corners on the TCPs -> release env e at its
    own frame and settle ``settle_s`` -> terminal state of env e at its own end frame -> rewards, safety
    penalty, coverage, fling flag, diagnostics -> divergence handling (reward ``-divergence_penalty``; the
    next restore resets the env) -> probe_mode ``resample``: every ``resample_every`` episodes all envs
    get new lengths and materials, settle and re-probe.
    Limits: time-scaling, not a rejection penalty, because the zero action and 512 of 512 random actions
    break the Panda's joint velocity (2.9x for the zero action) and acceleration (7.6x) limits as
    commanded: rejecting them would give PPO one reward for every action it starts from, while slowing
    them keeps their path and their reward signal (``robot.retime``, ``EnvCfg.limits``).
    ``dones`` is 1 on every step and ``time_outs`` is never reported, so RSL-RL's GAE reduces to
    A = r_T - V(s0) (Eq. 9). The runner never calls ``reset``; the env restores itself in ``step``.
    """

    def __init__(
        self, cfg: EnvCfg, lengths: torch.Tensor | None = None, materials: EnvMaterials | None = None
    ):
        """``lengths`` (E,) [m] and ``materials`` (E,) override the seeded draws (the eval cloths)."""
        check_fits(cfg)  # before any allocation: a batch that cannot fit is one line, not the OOM killer
        self.cfg = cfg
        self.num_envs = cfg.num_envs
        self.num_actions = NUM_ACTIONS
        self.max_episode_length = 1
        self.device = torch.device(cfg.sim.device)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self._generator = torch.Generator().manual_seed(cfg.seed)
        self._frame_dt = cfg.sim.frame_dt
        self._episodes = 0
        if lengths is None:
            lengths = draw_lengths(cfg, self.num_envs, self._generator)
        if lengths.shape != (self.num_envs,):
            raise ValueError(f"lengths has shape {tuple(lengths.shape)}; expected ({self.num_envs},)")
        self.lengths = lengths.to(torch.float64)
        self.materials = (
            env_materials(cfg, self.num_envs, self._generator) if materials is None else materials
        )
        home = torch.tensor(cfg.robot.home_xz, dtype=torch.float32, device=self.device)
        self._start_xz = home.expand(self.num_envs, 2).contiguous()  # (E, 2) [m] world
        self._scene = make_scene(cfg.robot, self.device)
        self.q0 = start_posture(self._start_xz, cfg.robot, self._scene)  # (E, 14) [rad]
        rc = cfg.reward
        self._arms = lim.Arms(
            cfg.robot, self._scene, self.q0, rc.gripper_distance_band, rc.gripper_min_height, self._frame_dt
        )
        tcp0_w = self._arms.track(self._start_xz.unsqueeze(1)).tcp_w[:, 0]  # (E, 2, 3) [m]
        self._tcp0_w = tcp0_w.to(torch.float32)
        span = env_span(cfg)
        self.cloth = make_cloth(cfg.cloth, cfg.sim, self.lengths, tcp0_w, self.materials, span)
        self.triangles = grid_triangles(  # (F, 3) shared by all envs (padding collapsed)
            self.cloth.n_max // self.cloth.cols, self.cloth.cols, self.device
        )
        self._new_cloths()
        self.last: EpisodeResult | None = None
        self.record_every = 0  # > 0: keep every k-th frame of the next episodes in ``self.recording``
        self.recording: Recording | None = None

    # -- construction helpers -------------------------------------------------------------------------
    def _plan(self, actions: torch.Tensor) -> lim.Scaled:
        """Actions (E, 55) -> the placement as it will run: DMP, IK, and the limits of ``cfg.limits``."""
        abs_xz, vel = placement_trajectory(
            actions, self._start_xz, self.cfg.dmp, self.cfg.episode_s, self._frame_dt
        )  # (E, T+1, 2) [m], [m/s]
        if self.cfg.limits == "off":
            return lim.untouched(abs_xz, self._arms)
        return lim.time_scale(
            abs_xz,
            vel,
            self._arms,
            max_scale=self.cfg.max_time_scale,
            velocity_only=self.cfg.limits == "velocity",
            speedup=self.cfg.limits_speedup,
        )

    def _hold(self, grasp_w: torch.Tensor, seconds: float) -> None:
        """Step the cloth ``seconds`` with the grasp fixed at ``grasp_w`` (E, 2, 3)."""
        for _ in range(round(seconds / self._frame_dt)):
            self.cloth.step(grasp_w)

    def _run(
        self, q: torch.Tensor, tcp_w: torch.Tensor, release_at: torch.Tensor, end_at: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Step frames 1.. of tcp_w (E, F, 2, 3); env e opens both grippers at frame release_at[e] (E,)
        and its terminal state is the one after frame end_at[e] (E,); record.

        Returns the terminal positions (E, N, 3) (padding collapsed), divergence at each env's end (E,)
        and the four corners at every frame (E, F, 4, 3) [m] world. An env is frozen after its end frame
        (``ClothBackend.freeze``): nothing reads its later frames, and a batch runs as long as its
        slowest env.

        Between two cloth frames it runs one tensor op (the corners' ``take`` into a buffer): right after
        a frame each op costs tens of microseconds, several times its cost in a warm loop. A backend with
        ``run_episode`` (the block kernel) runs the whole episode itself, as one graph on CUDA, unless
        recording; the result is bitwise the same (tests/sim/test_block_kernel.py).
        """
        if self.record_every == 0 and hasattr(self.cloth, "run_episode"):
            final, diverged, corners = self.cloth.run_episode(tcp_w, release_at, end_at)
            return collapse_padding(final, self.cloth.rows, self.cloth.cols), diverged, corners
        frames: list[int] = []
        kept: list[torch.Tensor] = []
        e, n_frames = self.num_envs, tcp_w.shape[1]
        opens = set(release_at.tolist())  # host-side: no sync per frame
        ending: dict[int, list[int]] = {}  # frame -> the envs whose terminal state it is
        for env, f in enumerate(end_at.tolist()):
            ending.setdefault(f, []).append(env)
        grasp = tcp_w.unbind(1)  # F x (E, 2, 3)
        take = self._corner_take()  # (E * 12,)
        corners = self.cloth.positions().new_empty(n_frames, take.numel())  # (F, E * 4 * 3)
        final = torch.zeros(e, self.cloth.n_max, 3, device=self.device)  # (E, N, 3)
        diverged = torch.zeros(e, dtype=torch.bool, device=self.device)  # (E,)
        for f in range(n_frames):
            if f in opens:
                self.cloth.set_grasped((f < release_at).unsqueeze(1).expand(-1, 2))
            if f > 0:
                self.cloth.step(grasp[f])
            torch.take(self.cloth.positions(), take, out=corners[f])
            if f in ending:
                done = torch.tensor(ending[f], device=self.device)  # (E_f,)
                final[done] = self._positions(done).to(final.dtype)
                diverged[done] = self.cloth.diverged()[done]
                self.cloth.freeze(end_at == f)  # its later frames would be wasted
            if self.record_every and f % self.record_every == 0:
                frames.append(f)
                kept.append(self._positions())
        if frames:
            t = torch.tensor(frames) * self._frame_dt
            self.recording = Recording(
                t, torch.stack(kept), q[:, frames].transpose(0, 1), tcp_w[:, frames].transpose(0, 1)
            )
        return final, diverged, corners.view(n_frames, e, 4, 3).transpose(0, 1).contiguous()

    def _corner_take(self) -> torch.Tensor:
        """(E * 4 * 3,) flat indices of the four corners' coordinates in ``cloth.positions()`` (E, N, 3),
        env-major: ``take`` gives the (E, 4, 3) corners in one op."""
        env = torch.arange(self.num_envs, device=self.device).unsqueeze(1)  # (E, 1)
        point = env * self.cloth.n_max + self.cloth.corner_indices()  # (E, 4)
        return (point.unsqueeze(-1) * 3 + torch.arange(3, device=self.device)).reshape(-1)

    def _positions(self, envs: torch.Tensor | None = None) -> torch.Tensor:
        """(E', N, 3) [m] world particle positions of ``envs`` (E',) (default all) with padding rows
        collapsed (a copy)."""
        pos, rows = self.cloth.positions(), self.cloth.rows
        if envs is not None:
            pos, rows = pos[envs], rows.to(self.device)[envs]
        return collapse_padding(pos, rows, self.cloth.cols).clone()

    def _new_cloths(self) -> None:
        """Settle the current cloths, snapshot the start state, probe, and build the observation."""
        self._hold(self._tcp0_w, SETTLE_HANG_S)
        self._start = self.cloth.snapshot()
        self._obs = self._probe()
        self.cloth.restore(self._start, torch.ones(self.num_envs, dtype=torch.bool, device=self.device))

    def _probe(self) -> torch.Tensor:
        """Run the scripted probing motion and return the (E, 92) observation."""
        probe_xz = probe_trajectory(self._start_xz, self.cfg.probe, self._frame_dt)  # (E, Tp+1, 2)
        ik = self._arms.track(probe_xz)
        samples = set(int(i) for i in sample_frames(self.cfg.probe, self._frame_dt))
        free = self.cloth.corner_indices()[:, 2:]  # (E, 2)
        rows = torch.arange(self.num_envs, device=self.device).unsqueeze(1)
        corners = []
        for f in range(probe_xz.shape[1]):
            if f > 0:
                self.cloth.step(ik.tcp_w[:, f])
            if f in samples:
                corners.append(self.cloth.positions()[rows, free].clone())  # (E, 2, 3)
        corners_w = torch.stack(corners, dim=1)  # (E, S, 2, 3)
        abs_xz = probe_xz[:, sorted(samples)]  # (E, S, 2)
        ok = ~self.cloth.diverged()
        corners_w = torch.where(ok[:, None, None, None], corners_w, torch.zeros_like(corners_w))
        self.probe_diverged = int((~ok).sum())
        obs = build_observation(
            self.q0,
            torch.zeros_like(self.q0),
            abs_xz,
            corners_w,
            zero_probe=self.cfg.method == "static-start",
        )
        if self.cfg.observation == "oracle":
            obs = torch.cat([obs, oracle_features(self.lengths, self.materials).to(obs.device)], 1)
        return obs

    # -- VecEnv ---------------------------------------------------------------------------------------
    def get_observations(self) -> TensorDict:
        return TensorDict({"policy": self._obs}, batch_size=[self.num_envs], device=self.device)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        actions = _checked(actions, self.num_envs).to(self.device)
        plan = self._plan(actions)
        everyone = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self.cloth.restore(self._start, everyone)
        n_settle = round(self.cfg.settle_s / self._frame_dt)
        n_frames = int(plan.last.max()) + 1 + n_settle  # F: the longest env's motion, then settling
        q = lim.hold(plan.tracking.q, n_frames)[:, :n_frames]  # (E, F, 14) held after each motion
        tcp_w = lim.hold(plan.tracking.tcp_w, n_frames)[:, :n_frames]  # (E, F, 2, 3)
        never = torch.full_like(plan.last, n_frames)
        release_at = plan.last + 1 if self.cfg.release else never  # (E,)
        end_at = plan.last + n_settle  # (E,)
        final, diverged, corners = self._run(q, tcp_w, release_at, end_at)
        self.last = self._terminal(final, diverged, corners, plan, end_at)
        self.cloth.restore(self._start, everyone)
        self._episodes += 1
        if self.cfg.probe_mode == "resample" and self._episodes % self.cfg.resample_every == 0:
            self.lengths = draw_lengths(self.cfg, self.num_envs, self._generator)
            self.materials = env_materials(self.cfg, self.num_envs, self._generator)
            self.cloth.reshape(everyone, self.lengths, self._tcp0_w, self.materials)
            self._new_cloths()
        dones = torch.ones(self.num_envs, dtype=torch.long, device=self.device)
        return self.get_observations(), self.last.total, dones, {"log": self._log(self.last)}

    # -- terminal evaluation --------------------------------------------------------------------------
    def _terminal(
        self,
        pos: torch.Tensor,
        diverged: torch.Tensor,
        corners_path_w: torch.Tensor,
        plan: lim.Scaled,
        end_at: torch.Tensor,
    ) -> EpisodeResult:
        """Rewards, safety, coverage and diagnostics from the terminal positions pos (E, N, 3)."""
        mean_h = rew.mean_particle_height(pos, self.cloth.active_mask())  # (E,)
        rows = torch.arange(self.num_envs, device=self.device).unsqueeze(1)
        corners = pos[rows, self.cloth.corner_indices()]  # (E, 4, 3)
        rc = self.cfg.reward
        terms = rew.terminal_terms(corners, mean_h, rc.x_origin)
        tcp_w = plan.tracking.tcp_w  # (E, J+1, 2, 3) [m]
        safety = rew.safety_violation(tcp_w, rc) | plan.rejected
        total = rew.total(terms, rc) + rew.penalty(safety, rc)
        diverged = diverged | ~torch.isfinite(total)
        total = torch.where(diverged, torch.full_like(total, -rc.divergence_penalty), total)
        area = (self.lengths * self.cfg.cloth.width).to(pos.dtype).to(self.device)
        tris, cc = self.triangles, self.cfg.coverage
        on_ground = cov.coverage(pos, tris, area, height_aware=True, cell=cc.cell, ground_band=cc.ground_band)
        projected, overlap = cov.projected_coverage_and_overlap(pos, tris, area, cell=cc.cell)  # (E,)
        fling, fling_margin = fling_measures(corners_path_w, end_at, cc.ground_band)
        return EpisodeResult(
            terms=terms,
            weighted=rew.weighted(terms, rc),
            total=total.to(torch.float32),
            safety=safety,
            diverged=diverged,
            coverage_height_aware=on_ground,
            coverage_projected=projected,
            flipped=mesh.flipped_fraction(pos, tris),
            overlap=overlap,
            abs_xz=plan.xz,
            final_positions=pos,
            mesh_area_ratio=mesh.triangle_areas(pos, tris).sum(1) / area,
            tcp_w=tcp_w,
            corners_path_w=corners_path_w,
            last_frame=plan.last,
            end_frame=end_at,
            peak_tcp_speed=peak_speed(tcp_w, self._frame_dt),
            fling=fling,
            fling_margin=fling_margin,
            time_scale=plan.time_scale,
            rejected=plan.rejected,
            requested=plan.requested,
            executed=plan.executed,
        )

    def _log(self, r: EpisodeResult) -> dict[str, torch.Tensor]:
        """Every raw and weighted term, coverage, diagnostics and counts, for ``extras["log"]``."""
        ok = ~r.diverged
        log = {f"reward/{k}": v[ok].mean() for k, v in r.terms.items()}
        log |= {f"reward/{k}_weighted": v[ok].mean() for k, v in r.weighted.items()}
        log |= {
            "reward/total": r.total.mean(),
            "coverage/height_aware": r.coverage_height_aware[ok].mean(),
            "coverage/projected": r.coverage_projected[ok].mean(),
            "coverage/flipped": r.flipped[ok].mean(),
            "coverage/overlap": r.overlap[ok].mean(),
            "penalty/safety_frac": r.safety.float().mean(),
            "motion/peak_tcp_speed": r.peak_tcp_speed.mean(),
            "motion/fling_frac": r.fling.float().mean(),
            "limits/time_scale": r.time_scale.mean(),
            "limits/scaled_frac": (r.time_scale > 1).float().mean(),
            "limits/rejected_frac": r.rejected.float().mean(),
            "limits/infeasible_frac": (~lim.within_limits(r.executed)).float().mean(),
            "limits/requested_qd_ratio": r.requested.qd_ratio.mean(),
            "limits/requested_qdd_ratio": r.requested.qdd_ratio.mean(),
            "diverged/count": r.diverged.float().sum(),
            "diverged/probe": torch.tensor(float(self.probe_diverged)),
        }
        return {k: torch.nan_to_num(v.float(), nan=0.0) for k, v in log.items()}


def _checked(actions: torch.Tensor, num_envs: int) -> torch.Tensor:
    """Reject wrong shapes and NaN/Inf actions with the env and action index named."""
    if actions.shape != (num_envs, NUM_ACTIONS):
        raise ValueError(f"actions has shape {tuple(actions.shape)}; expected ({num_envs}, {NUM_ACTIONS})")
    bad = ~torch.isfinite(actions)
    if bad.any():
        env, idx = (int(i) for i in bad.nonzero()[0])
        raise ValueError(
            f"actions[{env}, {idx}] = {float(actions[env, idx])} is not finite; "
            f"actions must be finite reals (the env maps them to physical DMP ranges)"
        )
    return actions
