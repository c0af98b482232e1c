"""Rotation logs and exponentials, batched over leading dims (the dual-arm IK's orientation errors)."""

from __future__ import annotations

import torch

_SKEW_IDX = (7, 2, 3, 5, 6, 1)
"""Flat indices in a 3x3 matrix of (2, 1), (0, 2), (1, 0), then their transposes (1, 2), (2, 0), (0, 1):
the axis of the skew-symmetric part is the first three minus the last three."""
_CONSTANTS: dict[tuple[torch.device, torch.dtype], tuple[torch.Tensor, ...]] = {}


def _constants(like: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The skew gather index and the 0-dim constants 1, 1e-9 and 1/2 for ``like``'s dtype and device:
    a Python scalar operand costs a wrapped-tensor allocation per op (the same values either way)."""
    key = (like.device, like.dtype)
    if key not in _CONSTANTS:
        idx = torch.tensor(_SKEW_IDX, device=like.device)
        scalars = (torch.tensor(x, dtype=like.dtype, device=like.device) for x in (1.0, 1e-9, 0.5))
        _CONSTANTS[key] = (idx, *scalars)
    return _CONSTANTS[key]


def _angle(s: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """atan2(s, c) for s >= 0, from ``atan`` alone: torch's CPU atan2 rounds differently in its vector
    loop and its scalar tail, so an env's angle would depend on its place in the batch (measured on torch
    2.13, AVX2); atan is the same either way. Agrees with atan2 to 4.5e-16 in float64."""
    return torch.where(c > 0, torch.atan(s / c), torch.pi / 2 - torch.atan(c / s))


def so3_log(r: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> axis-angle vectors (..., 3) [rad], for angles below pi.

    Called once per IK update, so it is ten small tensor ops: one gather and one subtraction for the
    skew part (r - r^T), and the angle factor without a guard on the branch ``where`` drops.
    """
    idx, one, tiny, half = _constants(r)
    pairs = r.flatten(-2).index_select(-1, idx)  # (..., 6)
    v = pairs[..., :3] - pairs[..., 3:]  # (..., 3) = 2 sin(theta) axis
    s2 = torch.linalg.vector_norm(v, dim=-1, keepdim=True)  # 2 sin(theta)
    c2 = r.diagonal(dim1=-2, dim2=-1).sum(-1, keepdim=True) - one  # 2 cos(theta)
    theta = _angle(s2, c2)
    # theta / (2 sin theta) -> 1/2 as theta -> 0.
    return v * torch.where(s2 > tiny, theta / s2, half)


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Axis-angle vectors (..., 3) [rad] -> rotation matrices (..., 3, 3) (Rodrigues)."""
    theta = w.norm(dim=-1, keepdim=True)[..., None]  # (..., 1, 1)
    zero = torch.zeros_like(w[..., 0])
    k = torch.stack(
        [zero, -w[..., 2], w[..., 1], w[..., 2], zero, -w[..., 0], -w[..., 1], w[..., 0], zero], -1
    ).reshape(w.shape[:-1] + (3, 3))
    small = theta < 1e-6
    a = torch.where(small, 1.0 - theta**2 / 6, theta.sin() / theta.clamp_min(1e-12))
    b = torch.where(small, 0.5 - theta**2 / 24, (1.0 - theta.cos()) / (theta**2).clamp_min(1e-24))
    eye = torch.eye(3, dtype=w.dtype, device=w.device)
    return eye + a * k + b * (k @ k)
