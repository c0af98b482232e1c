"""One exported trajectory per cloth: the episode's 120 Hz joint samples, resampled, with TCP and limits.

The episode on the robots is what ``FlingEnv`` runs: the scripted probe from the start posture q0 (the
observation's input), a rest while the policy runs, then the placement the env executed (the DMP
placement after ``env.limits`` time-scaling, tracked by the dual-arm IK) up to its last moving frame.
The TCP comes from forward kinematics of the 1 kHz joints (what the robot would do), its velocity from
the Jacobian (v = J q'), its acceleration from second-order central differences of v at 1 kHz.

The spline is ``export.spline``'s bounded quintic (1 kHz joint derivatives within the range of the 120 Hz
samples' finite differences, which the env checks) with the smallest prefilter in ``PREFILTERS`` whose
TCP stays within ``TCP_TOL`` of the samples' at the sample times; the exact interpolating quintic is
the last resort. On 20 ci-policy cloths the first one (0) is taken every time, 0.11 mm off at worst.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.interpolate import make_interp_spline

from clothfling.config import EnvCfg
from clothfling.export.spline import REST_S, Resampled, resample, rest_frames, with_rest
from clothfling.motion.probing import probe_trajectory
from clothfling.robot import panda
from clothfling.robot.dual_arm import arm_poses, track
from clothfling.robot.limits import Worst, limit_use
from clothfling.robot.scene import Scene, make_scene

TCP_TOL = 5e-4
"""Largest TCP distance [m] from the 120 Hz samples' FK, at the sample times, that an export may have."""
PREFILTERS = (0.0, 0.25, 0.5, 0.75, 1.0, None)
"""``spline.resample`` betas tried in order (0: derivatives bounded by the samples'; None: interpolate)."""


@dataclass
class Exported:
    """A resampled episode with its TCP and its use of each limit table."""

    traj: Resampled
    tcp: np.ndarray  # (T, 2, 3) [m] world TCP positions, arm 1 then arm 2
    knot_tcp_error: float  # [m] largest TCP distance, spline vs sample, at the sample times (<= TCP_TOL)
    between_tcp_dev: float  # [m] largest TCP distance, 1 kHz FK vs a quintic through the sample TCPs
    use: dict[str, dict[str, Worst]]  # model -> kind -> worst sample


def probe_joints(cfg: EnvCfg, q0: torch.Tensor) -> torch.Tensor:
    """(Tp+1, 14) [rad] the probe's IK from q0 (14,), as ``FlingEnv`` tracks it (the same for every cloth)."""
    start = torch.tensor([cfg.robot.home_xz], dtype=q0.dtype, device=q0.device)  # (1, 2)
    xz = probe_trajectory(start, cfg.probe, cfg.sim.frame_dt).to(q0.dtype)  # (1, Tp+1, 2)
    return track(xz, cfg.robot, q0[None], make_scene(cfg.robot, q0.device)).q[0]


def moving_part(q: np.ndarray) -> np.ndarray:
    """q (F, 14) up to its last frame that differs from the frame before (the env holds after)."""
    moved = np.flatnonzero(np.any(q[1:] != q[:-1], axis=1))
    return q[: (moved[-1] + 2 if len(moved) else 1)]


def episode_samples(probe_q: np.ndarray | None, place_q: np.ndarray, knot_dt: float) -> np.ndarray:
    """(K, 14) samples: rest, probe, rest, placement, rest (or rest, placement, rest with no probe)."""
    n = rest_frames(REST_S, knot_dt)
    parts = [with_rest(place_q, 0, n)]
    if probe_q is not None:
        parts.insert(0, with_rest(probe_q, 0, n))
    return with_rest(np.concatenate(parts), n, 0)


def _tcp(q: np.ndarray, dq: np.ndarray, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """TCP positions and velocities (T, 2, 3) [m], [m/s] world from q, dq (T, 14)."""
    qt = torch.from_numpy(q).to(scene.base_w.dtype)
    tool_w, jac = arm_poses(qt, scene)  # (T, 2, 4, 4), (T, 2, 6, 7)
    dq2 = torch.from_numpy(dq).to(jac.dtype).reshape(-1, 2, 7, 1)  # (T, 2, 7, 1)
    vel = (jac[..., :3, :] @ dq2)[..., 0]  # (T, 2, 3)
    return tool_w[..., :3, 3].double().numpy(), vel.double().numpy()


def _knot_error(traj: Resampled, knot_tcp: np.ndarray, scene: Scene) -> float:
    """[m] largest TCP distance, spline vs samples (TCPs knot_tcp (K, 2, 3)), at the sample times."""
    at_knots = _tcp(traj.spline(traj.knot_t), np.zeros_like(traj.knot_q), scene)[0]  # (K, 2, 3)
    return float(np.linalg.norm(at_knots - knot_tcp, axis=-1).max())


def fit(
    samples: np.ndarray, knot_dt: float, scene: Scene, prefilters: tuple = PREFILTERS
) -> tuple[Resampled, float, np.ndarray]:
    """The 1 kHz resampling of samples (K, 14) with the first of ``prefilters`` within ``TCP_TOL`` (else
    the last), its knot TCP error [m], and the samples' TCPs (K', 2, 3) [m] (K' with the end padding)."""
    knot_tcp = None
    for beta in prefilters:
        traj = resample(samples, knot_dt, beta=beta)
        if knot_tcp is None:
            knot_tcp = _tcp(traj.knot_q, np.zeros_like(traj.knot_q), scene)[0]  # (K', 2, 3)
        err = _knot_error(traj, knot_tcp, scene)
        if err <= TCP_TOL:
            break
    return traj, err, knot_tcp


def export_episode(
    samples: np.ndarray, knot_dt: float, scene: Scene, prefilters: tuple = PREFILTERS
) -> Exported:
    """Resample the 120 Hz samples (K, 14) to 1 kHz (``fit``) and check them against the Panda and FR3
    tables. ``prefilters=(None,)`` gives the interpolating quintic (the export before the bound)."""
    traj, err, knot_tcp = fit(samples, knot_dt, scene, prefilters)
    tcp, vel = _tcp(traj.q, traj.dq, scene)
    acc = np.gradient(vel, traj.t, axis=0, edge_order=2)  # (T, 2, 3) [m/s^2]
    smooth = make_interp_spline(traj.knot_t, knot_tcp, k=5, axis=0)(traj.t)  # (T, 2, 3)
    use = {}
    for model in panda.MODELS:
        lim = panda.limits(model=model)
        arrays = (traj.q, traj.dq, traj.ddq, traj.jerk, vel, acc)
        use[model] = limit_use(*(torch.from_numpy(np.ascontiguousarray(a))[None] for a in arrays), lim)
    return Exported(
        traj,
        tcp,
        knot_tcp_error=err,
        between_tcp_dev=float(np.linalg.norm(tcp - smooth, axis=-1).max()),
        use=use,
    )


def scene_for(cfg: EnvCfg) -> Scene:
    """The dual-arm scene in float64 (the export's FK and Jacobians; the env may track in float32)."""
    return make_scene(replace(cfg.robot, dtype="float64"))


__all__ = [
    "PREFILTERS",
    "TCP_TOL",
    "Exported",
    "episode_samples",
    "export_episode",
    "fit",
    "moving_part",
    "probe_joints",
    "scene_for",
]
