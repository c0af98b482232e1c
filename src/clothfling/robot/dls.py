"""The dual-arm damped-least-squares update (paper Eq. 4) as a fixed sequence of tensor ops on buffers.

Why a workspace: ``dual_arm.track`` runs one update per 120 Hz frame, ~360 in sequence per episode, on
E ~ 32 envs of 12 x 14 systems. At that size the cost is the number of tensor ops, their allocations and
the strided loops of small broadcasts, not arithmetic. ``Dls`` builds its index, coefficient and output
buffers once per call; then each update is ~45 ops: the per-joint transforms come from dense operands
(one vectorised loop), the FK chain writes only the frames' top three rows into one buffer, Eq. 4's
stacked J is one gather from it and one exact scaling, and the three rotation errors are two ``bmm``.

It performs every floating-point operation of the plain formulation (``tests/robot/test_dls.py``) on the same
operands, in the same order and with the same kernels (``bmm``'s small-matrix loop, ``addcmul``'s fused
multiply-add, ``linalg.cross``, LAPACK's Cholesky), so the results are bitwise equal: only views, copies,
exact scalings (by 1/2 and -1) and products with 0 and 1 are rearranged.
"""

from __future__ import annotations

import torch

from clothfling.config import RobotCfg
from clothfling.robot.scene import Scene
from clothfling.robot.so3 import so3_log

_MIX = ((0.5, 0.5, 0, 0, 0), (0, 0, 0.5, 0.5, 0), (-1.0, 1.0, 0, 0, 0), (0, 0, 0, 0, 1.0))
"""Rows of (E, 5, 3) [p1; p2; -e_1; -e_2; -e_r] -> (E, 4, 3) [p_a; -e_a; p_r; -e_r]: each output sums at
most two exact products, so any summation order gives the same bits."""
_BLOCK_WEIGHTS = ((0.5, 0.5), (-1.0, 1.0))
"""Eq. 4's J = [[J1/2, J2/2], [-J1, J2]]: weight of (block row, arm); exact scalings."""


def _jacobian_index(n_env: int, device: torch.device) -> torch.Tensor:
    """(E, 12, 14) flat indices into ``Dls.frames_lin`` of J's entries before the block weights: row
    (block, lin/ang, xyz), column (arm, joint) <- lin[joint, 2 e + arm, xyz] or frames[joint, n, xyz, 2]."""
    n = 2 * n_env
    e = torch.arange(n_env, device=device).view(n_env, 1, 1, 1, 1, 1)
    la = torch.arange(2, device=device).view(1, 1, 2, 1, 1, 1)
    xyz = torch.arange(3, device=device).view(1, 1, 1, 3, 1, 1)
    arm = torch.arange(2, device=device).view(1, 1, 1, 1, 2, 1)
    joint = torch.arange(7, device=device).view(1, 1, 1, 1, 1, 7)
    chain = 2 * e + arm
    lin = 7 * n * 12 + joint * n * 3 + chain * 3 + xyz
    ang = joint * n * 12 + chain * 12 + xyz * 4 + 2
    idx = torch.where(la == 0, lin, ang).expand(n_env, 2, 2, 3, 2, 7)  # (E, block, lin/ang, xyz, arm, joint)
    return idx.reshape(n_env, 12, 14)


class Dls:
    """Buffers for DLS updates of E envs in ``scene``; ``step`` is one update (not thread-safe)."""

    def __init__(self, scene: Scene, cfg: RobotCfg, n_env: int):
        e, n = n_env, 2 * n_env
        like = scene.q_rest
        f = {"dtype": like.dtype, "device": like.device}
        self.cfg, self.scene, self.e = cfg, scene, e
        j = torch.arange(8, device=like.device).clamp_max(6)  # (8,) joint 7 twice: the TCP row reuses it
        b = torch.arange(2, device=like.device)
        env = torch.arange(e, device=like.device)
        # (8, E, 2, 1, 1) flat indices of q (E, 14): joint-major theta, as the FK chain reads it.
        self.theta_idx = (env[:, None] * 14 + b * 7 + j[:, None, None]).reshape(8, e, 2, 1, 1)
        self.trig = torch.empty(2, 8, e, 2, 1, 1, **f)  # cos, sin of theta
        self.trig_full = torch.empty(2, 8, e, 2, 4, 4, **f)  # the same broadcast over each 4 x 4 entry
        self.coef = scene.chain.expand(3, 8, e, 2, 4, 4).contiguous()  # all operands dense: vectorised
        self.local = torch.empty(8, e, 2, 4, 4, **f)  # per-joint transforms, env-major chains
        # One buffer for joint frames 1-7 (top rows, world) and the Jacobian's linear columns, so that one
        # gather builds J from both.
        self.frames_lin = torch.empty(7 * n * 15, **f)
        self.frames = self.frames_lin[: 7 * n * 12].view(7, n, 3, 4)  # (7, N, 3, 4)
        self.lin = self.frames_lin[7 * n * 12 :].view(7, n, 3)  # (7, N, 3) z_i x (p_tcp - o_i)
        self.jac_idx = _jacobian_index(e, like.device)  # (E, 12, 14) into frames_lin
        self.jac = torch.empty(e, 12, 14, **f)  # Eq. 4's stacked J
        w = torch.tensor(_BLOCK_WEIGHTS, **f)[:, None, :, None].expand(2, 6, 2, 7)  # (block row, arm)
        self.weights = w.reshape(12, 14)
        self.tcp = torch.empty(n, 3, 4, **f)  # top rows of the tool poses (E, 2) in world
        self.rot = torch.empty(e, 9, 3, **f)  # [R1 R_d^T; R2 R_d^T; R2 R1^T] per env
        self.rot_d_t = scene.rot_w.mT.expand(e, 3, 3)
        self.mix = torch.tensor(_MIX, **f).expand(e, 4, 5)
        self.damp = cfg.ik_damping**2 * torch.eye(12, **f)
        # 0-dim operands instead of Python floats: no wrapped-scalar tensor per op, the same values.
        self.null_gain = torch.tensor(cfg.null_gain, **f)
        self.step_clip = torch.tensor(cfg.ik_step_clip, **f)

    def step(
        self, q: torch.Tensor, target4: torch.Tensor, q_null: torch.Tensor, out: torch.Tensor | None = None
    ) -> torch.Tensor:
        """One update of q (E, 14) toward target4 (E, 4, 3) (``dual_arm._targets4`` rows), pulled toward
        q_null (E, 14) in the null space; written to ``out`` (E, 14) when given.

        dq = J^T A^-1 (e - J k (q_null - q)) + k (q_null - q), A = J J^T + lambda^2 I, then clamped to the
        joint limits. A is SPD (lambda > 0), so a Cholesky solve replaces the LU one.
        """
        self._chain(q)
        jac = self._jacobian()  # (E, 12, 14)
        err = self._error(target4).view(self.e, 12, 1)  # (E, 12, 1)
        pull = torch.sub(q_null, q).mul_(self.null_gain).unsqueeze(-1)  # (E, 14, 1)
        a = torch.baddbmm(self.damp, jac, jac.mT)  # (E, 12, 12)
        rhs = torch.baddbmm(err, jac, pull, alpha=-1.0)  # (E, 12, 1)
        if self.cfg.ik_damping > 0:
            x = torch.cholesky_solve(rhs, torch.linalg.cholesky_ex(a)[0])  # (E, 12, 1)
        else:
            x = torch.linalg.solve(a, rhs)
        q_new = torch.baddbmm(q.unsqueeze(-1) + pull, jac.mT, x).squeeze(-1)  # (E, 14)
        return torch.clamp(q_new, self.scene.q_min, self.scene.q_max, out=out)

    def _chain(self, q: torch.Tensor) -> None:
        """FK of both arms (``panda.chain_pose_and_jacobian``'s products) into frames and tcp."""
        theta = torch.take(q, self.theta_idx)  # (8, E, 2, 1, 1)
        torch.cos(theta, out=self.trig[0])
        torch.sin(theta, out=self.trig[1])
        cs = self.trig_full.copy_(self.trig.expand_as(self.trig_full))  # (2, 8, E, 2, 4, 4)
        c = self.coef  # (3, 8, E, 2, 4, 4): C0 + cos C1 + sin C2
        torch.addcmul(c[0], cs[0], c[1], out=self.local).addcmul_(cs[1], c[2])
        local = self.local.view(8, -1, 4, 4)  # (8, N, 4, 4)
        f = self.frames
        f[0].copy_(local[0, :, :3])
        for i in range(1, 7):  # the bottom row stays [0 0 0 1]: top rows of the product only
            torch.bmm(f[i - 1], local[i], out=f[i])
        torch.bmm(f[5], local[7], out=self.tcp)  # TCP: frame 6 @ (T_7 @ flange, hand, tool)

    def _jacobian(self) -> torch.Tensor:
        """(E, 12, 14) J = [[J1/2, J2/2], [-J1, J2]] from the chain's frames (world Jacobians of both)."""
        z, origin = self.frames[..., 2], self.frames[..., 3]  # (7, N, 3) joint axes, origins
        torch.linalg.cross(z, self.tcp[:, :, 3] - origin, dim=-1, out=self.lin)
        torch.take(self.frames_lin, self.jac_idx, out=self.jac)
        return self.jac.mul_(self.weights)

    def _error(self, target4: torch.Tensor) -> torch.Tensor:
        """(E, 4, 3) task error [e_a (pos, rot); e_r (pos, rot)] in world, each block clipped to
        ``ik_step_clip`` (step-size control).

        e_a = (log(R_d R1^T) + log(R_d R2^T)) / 2 (log(R_d R_a^T) to first order in kappa_12, which the
        tool frames keep ~0) and e_r = log(R1 R2^T); log(R_d Ri^T) = -log(Ri R_d^T).
        """
        e = self.e
        tcp = self.tcp.view(e, 2, 3, 4)
        torch.bmm(self.tcp.view(e, 6, 4)[..., :3], self.rot_d_t, out=self.rot[:, :6])
        torch.bmm(tcp[:, 1, :, :3], tcp[:, 0, :, :3].mT, out=self.rot[:, 6:])
        w = so3_log(self.rot.view(-1, 3, 3)).view(e, 3, 3)  # (E, 3, 3): -e_1, -e_2, -e_r
        x = torch.cat([tcp[..., 3], w], 1)  # (E, 5, 3)
        err = target4 - torch.bmm(self.mix, x)  # (E, 4, 3)
        limit = self.step_clip
        scale = torch.linalg.vector_norm(err, dim=-1, keepdim=True)  # (E, 4, 1)
        scale.clamp_min_(limit).reciprocal_().mul_(limit)  # limit / max(|e|, limit), as reciprocal * limit
        return err.mul_(scale)
