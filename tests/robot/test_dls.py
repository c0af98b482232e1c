"""The buffered DLS workspace (robot/dls.py) against the plain formulation it replaced, bit for bit.

The reference below is the straightforward update: both arms' FK and Jacobians from ``arm_poses``,
Eq. 4's J by concatenation, the three rotation errors by one ``bmm`` and ``so3_log`` written out,
one ``cholesky_solve``, a list of frames stacked at the end. ``dls.Dls`` only rearranges views, copies
and exact scalings of the same floating-point operations, so ``track`` and ``start_posture`` must equal
it in every bit (compared as integers, so that even the sign of a zero counts), in float32 (what the
shipped policies use) and float64, for batch sizes with and without vector-loop tails.
"""

import math

import pytest
import torch

from clothfling.config import RobotCfg
from clothfling.robot import dual_arm as da


def _ref_so3_log(r: torch.Tensor) -> torch.Tensor:
    v = (r - r.mT).flatten(-2)[..., torch.tensor([7, 2, 3])]
    s2 = v.norm(dim=-1, keepdim=True)
    c2 = r.diagonal(dim1=-2, dim2=-1).sum(-1, keepdim=True) - 1.0
    theta = torch.where(c2 > 0, torch.atan(s2 / c2), torch.pi / 2 - torch.atan(c2 / s2))  # atan2(s2, c2)
    return v * torch.where(s2 > 1e-9, theta / s2.clamp_min(1e-12), 0.5)


def _ref_step(q, target4, q_null, scene, cfg):
    """One DLS update of q (E, 14) toward target4 (E, 4, 3) rows [p_a, 0, p_r, 0]."""
    e = q.shape[0]
    tool_w, jac_w = da.arm_poses(q, scene)  # (E, 2, 4, 4), (E, 2, 6, 7)
    j1, j2 = jac_w[:, 0], jac_w[:, 1]
    jac = torch.cat([torch.cat([j1 / 2, j2 / 2], -1), torch.cat([-j1, j2], -1)], 1)  # (E, 12, 14)
    r = tool_w[:, :, :3, :3]  # (E, 2, 3, 3)
    lhs = torch.stack([r[:, 0], r[:, 1], r[:, 1]], 1).reshape(-1, 3, 3)  # R1, R2, R2
    rhs = torch.stack([scene.rot_w.mT.expand(e, 3, 3)] * 2 + [r[:, 0].mT], 1).reshape(-1, 3, 3)
    w = _ref_so3_log(torch.bmm(lhs, rhs)).reshape(e, 3, 3)  # -e_1, -e_2, -e_r
    p1, p2 = tool_w[:, 0, :3, 3], tool_w[:, 1, :3, 3]
    err = target4 - torch.stack([(p1 + p2) / 2, (w[:, 0] + w[:, 1]) / 2, p2 - p1, w[:, 2]], 1)  # (E, 4, 3)
    err = err * (cfg.ik_step_clip / err.norm(dim=-1, keepdim=True).clamp_min(cfg.ik_step_clip))
    pull = (cfg.null_gain * (q_null - q)).unsqueeze(-1)  # (E, 14, 1)
    a = torch.baddbmm(cfg.ik_damping**2 * torch.eye(12, dtype=q.dtype), jac, jac.mT)
    b = torch.baddbmm(err.reshape(e, 12, 1), jac, pull, alpha=-1.0)
    x = torch.cholesky_solve(b, torch.linalg.cholesky_ex(a)[0])
    return torch.clamp(torch.baddbmm(q.unsqueeze(-1) + pull, jac.mT, x).squeeze(-1), scene.q_min, scene.q_max)


def _targets4(xz: torch.Tensor, scene: da.Scene) -> torch.Tensor:
    p = torch.stack([xz[..., 0], torch.zeros_like(xz[..., 0]), xz[..., 1]], -1)
    zero = torch.zeros_like(p)
    return torch.stack([p, zero, scene.p_rel_w.expand_as(p), zero], -2)


def _ref_track(xz, cfg, q0, scene):
    q_null = q = q_prev = q0
    out = []
    for target in _targets4(xz, scene).unbind(1):
        q_prev, q = q, torch.clamp(2 * q - q_prev, scene.q_min, scene.q_max)
        for _ in range(cfg.ik_iterations):
            q = _ref_step(q, target, q_null, scene, cfg)
        out.append(q)
    return torch.stack(out, 1)


def _ref_start(xz, cfg, scene):
    q_rest = scene.q_rest.expand(xz.shape[0], 14)
    q, target = q_rest.clone(), _targets4(xz, scene)
    for _ in range(cfg.start_iterations):
        q = _ref_step(q, target, q_rest, scene, cfg)
    return q


def _bits(x: torch.Tensor) -> torch.Tensor:
    return x.view(torch.int32 if x.dtype == torch.float32 else torch.int64)


def _flings(e: int, t: int, dtype: torch.dtype) -> torch.Tensor:
    """(E, T, 2) fast forward-and-down sweeps through the DMP box, some past the joint limits."""
    g = torch.Generator().manual_seed(e)
    s = torch.linspace(0, 1, t, dtype=torch.float64)[None]
    x = -0.1 + 0.7 * torch.rand(e, 1, generator=g, dtype=torch.float64) * (1 - torch.cos(math.pi * s)) / 2
    z = 0.85 - 0.8 * torch.rand(e, 1, generator=g, dtype=torch.float64) * s**2
    return torch.stack([x, z], -1).to(dtype)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("e", [32, 5])
def test_track_and_start_posture_equal_the_plain_update_bitwise(dtype, e):
    cfg = RobotCfg(dtype=dtype, ik_iterations=1 if e == 32 else 2)
    scene = da.make_scene(cfg)
    xz = _flings(e, 120, scene.q_rest.dtype)
    q0 = da.start_posture(xz[:, 0], cfg, scene)
    assert torch.equal(_bits(q0), _bits(_ref_start(xz[:, 0], cfg, scene)))
    tr = da.track(xz, cfg, q0, scene)
    assert torch.equal(_bits(tr.q), _bits(_ref_track(xz, cfg, q0, scene)))


def test_so3_log_equals_the_plain_formula_bitwise():
    w = torch.randn(257, 3, dtype=torch.float64)
    w = w / w.norm(dim=-1, keepdim=True) * torch.rand(257, 1, dtype=torch.float64) * 3.0
    w[:5] = 0.0  # identities: the small-angle branch
    for dtype in (torch.float32, torch.float64):
        r = da.so3_exp(w).to(dtype)
        assert torch.equal(_bits(da.so3_log(r)), _bits(_ref_so3_log(r)))
