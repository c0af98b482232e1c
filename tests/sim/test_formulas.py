"""Each shared cloth formula (``sim.formulas``) against every copy a kernel compiles of it, bitwise.

The air model has three: the Warp func every Warp path calls (``sim.warp_funcs``) and the numba
path's hand-written LLVM, masked and unmasked (``sim.xpbd.numba.simd``). The pair-search radius has
a Warp func; the numba path compiles ``formulas.query_radius`` itself. The frame kernels take the
``FrameParams`` record (a Warp struct made from its fields, a named tuple for numba).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp
from numba import njit

from clothfling.config import ClothCfg
from clothfling.sim import formulas
from clothfling.sim.vbd.model import grid_shape
from clothfling.sim.warp_funcs import aero_vertex_force, query_radius
from clothfling.sim.xpbd.numba.contact import query_radius as numba_query_radius
from clothfling.sim.xpbd.numba.simd import LANES, aero_live, aero_simd
from clothfling.sim.xpbd.params import FrameParams, FrameParamsWp

K_DRAG, K_LIFT = 0.72, 0.18  # cotton's 1/2 rho C at air density 1.2 kg/m^3


def triangles(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """x, v (n, 3, 3) float32: random triangles and vertex velocities, with the guards' cases: a
    collapsed triangle, still air, and a near-still one."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, (n, 3, 3)).astype(np.float32)
    v = rng.normal(0.0, 3.0, (n, 3, 3)).astype(np.float32)
    x[0, 1] = x[0, 0]  # |n| = 0
    v[1] = 0.0  # still air
    v[2] = np.float32(1e-10)  # |v| below 1e-9
    return x, v


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.float32).view(np.uint32)


@wp.kernel
def _aero_kernel(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), kd: float, kl: float,
                 out: wp.array(dtype=wp.vec3)):  # fmt: skip
    i = 3 * wp.tid()
    out[i // 3] = aero_vertex_force(x[i], x[i + 1], x[i + 2], v[i], v[i + 1], v[i + 2], kd, kl)


@wp.kernel
def _radius_kernel(reach: wp.array(dtype=float), dx: wp.array(dtype=float), dy: wp.array(dtype=float),
                   out: wp.array(dtype=float)):  # fmt: skip
    i = wp.tid()
    out[i] = query_radius(reach[i], dx[i], dy[i])


@njit
def _aero_lanes(x, v, f, rows, masked, kd, kl):
    """One triangle (vertices 0, 1, 2) per lane through the CPU path's air intrinsic."""
    if masked:
        aero_simd(x, v, f, rows, 0, 1, 2, 0, kd, kl)
    else:
        aero_live(x, v, f, rows, 0, 1, 2, 0, kd, kl)


def reference(x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n, 3) the definition's force per vertex of each triangle."""
    return formulas.aero_vertex_force(*x.transpose(1, 0, 2), *v.transpose(1, 0, 2), K_DRAG, K_LIFT)


def test_air_reference_is_the_formula():
    # drag = -k_d A |v| (v.n) n on a triangle in the plane z = 0 falling at 2 m/s, 1/3 per vertex
    x = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], np.float32)
    v = np.full((1, 3, 3), [0.0, 0.0, -2.0], np.float32)
    f = reference(x, v)
    assert f[0] == pytest.approx([0.0, 0.0, K_DRAG * 0.5 * 2.0 * 2.0 / 3.0], rel=1e-6)
    assert not reference(*triangles(3))[:3].any()  # the three guarded cases


def test_air_warp_func_is_bitwise_the_reference():
    x, v = triangles(256)
    out = wp.zeros(256, dtype=wp.vec3, device="cpu")
    xs, vs = (wp.array(a.reshape(-1, 3), dtype=wp.vec3, device="cpu") for a in (x, v))
    wp.launch(_aero_kernel, 256, [xs, vs, K_DRAG, K_LIFT, out], device="cpu")
    assert np.array_equal(bits(out.numpy()), bits(reference(x, v)))


@pytest.mark.parametrize("masked", [True, False])
def test_air_numba_llvm_is_bitwise_the_reference(masked):
    x, v = triangles(4 * LANES, seed=1)
    rows = np.ones(LANES, np.int64)
    for b in range(0, len(x), LANES):
        xb = np.ascontiguousarray(x[b : b + LANES].transpose(2, 1, 0))  # (3, 3 vertices, LANES)
        vb = np.ascontiguousarray(v[b : b + LANES].transpose(2, 1, 0))
        f = np.zeros_like(xb)
        _aero_lanes(xb, vb, f, rows, masked, np.float32(K_DRAG), np.float32(K_LIFT))
        ref = reference(x[b : b + LANES], v[b : b + LANES]) + np.float32(0.0)  # it adds to f = 0
        for k in range(3):  # every vertex got the same share
            assert np.array_equal(bits(f[:, k, :].T), bits(ref))


def test_query_radius_kernels_are_bitwise_the_reference():
    rng = np.random.default_rng(2)
    reach, dx, dy = (rng.uniform(0.001, 0.1, 64).astype(np.float32) for _ in range(3))
    ref = formulas.query_radius(reach, dx, dy)
    out = wp.zeros(64, dtype=float, device="cpu")
    args = [wp.array(a, dtype=float, device="cpu") for a in (reach, dx, dy)]
    wp.launch(_radius_kernel, 64, [*args, out], device="cpu")
    assert np.array_equal(bits(out.numpy()), bits(ref))
    compiled = [numba_query_radius(r, a, b) for r, a, b in zip(reach, dx, dy, strict=True)]
    assert np.array_equal(bits(np.array(compiled, np.float32)), bits(ref))


def test_vbd_grid_uses_rows_for_length():
    cloth = ClothCfg()
    lengths = torch.linspace(cloth.length_min, cloth.length_max, 41, dtype=torch.float64)
    cols, rows, rows_max = grid_shape(cloth, lengths)
    assert cols == formulas.rows_for_length(cloth.width, cloth.spacing)
    assert rows.tolist() == [formulas.rows_for_length(x, cloth.spacing) for x in lengths.tolist()]
    assert rows_max == formulas.rows_for_length(cloth.length_max, cloth.spacing)


def test_frame_kernels_take_the_frame_params_record():
    from clothfling.sim.xpbd.block import frame as BF
    from clothfling.sim.xpbd.warp import kernels as K

    assert list(FrameParamsWp.vars) == list(FrameParams._fields)
    for kernel in (K.frame_kernel, BF.frame_kernel(1)):
        last = kernel.adj.args[-1]
        assert (last.label, last.type) == ("p", FrameParamsWp)
    p = FrameParams(*range(1, 9), *(0.1 * k for k in range(9)))
    s = p.warp()
    assert [getattr(s, k) for k in FrameParams._fields] == pytest.approx(list(p), rel=1e-7)
    assert [type(v) for v in p.numba()] == [np.int64] * 8 + [np.float32] * 9
