"""Explicit-SIMD kernels of the CPU cloth path: straight-line LLVM vector code over ``LANES`` envs.

Why hand-built vector code: numba's loop over the lanes of a projection reads and writes two rows of
the same array, x[:, i] and x[:, j]; LLVM cannot prove they do not overlap, so it keeps the loop scalar
or guards it with run-time overlap checks that cost more than the 16 lanes' work (measured: 2.2x
slower than this code). Each kernel here loads whole rows as ``<LANES x float>`` vectors, computes with
IEEE adds, multiplies, divisions and ``llvm.sqrt`` in exactly the Warp kernel's order (no fast-math
flags: no contraction, no reassociation, NaN and inf kept), and stores; lanes that the Warp kernel
would skip (padding rows, held particles, frozen envs) store their old values back (selects).
Each kernel comes twice: ``*_simd`` masks the lanes past their env's last row, ``*_live`` does not,
for rows that every live lane has (``_Vec.active``).
Arrays must be C-contiguous with LANES as their last axis (``backend`` allocates them so).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core.extending import intrinsic

LANES = 16
"""Envs per block = float32 lanes per vector: one AVX-512 register (two AVX2 ones)."""

_F32, _I64, _I32 = ir.FloatType(), ir.IntType(64), ir.IntType(32)
_VF, _VI = ir.VectorType(_F32, LANES), ir.VectorType(_I64, LANES)


def _c_arrays(*tys) -> bool:
    """True if every type is a C-contiguous array: the kernels index rows as flat LANES-wide runs."""
    return all(isinstance(t, types.Array) and t.layout == "C" for t in tys)


class _Vec:
    """IR-building helpers for one intrinsic: typed array rows as vectors, lane-wise float maths."""

    def __init__(self, context, builder, tys, args, masked):
        self.c, self.b = context, builder
        self.tys, self.args, self.masked = tys, args, masked

    def i64(self, k: int) -> ir.Value:
        """Scalar argument k as i64."""
        return self.c.cast(self.b, self.args[k], self.tys[k], types.int64)

    def f32(self, k: int) -> ir.Value:
        """Argument k as a float vector: a scalar splatted, or a (LANES,) float32 array loaded (a
        per-env value, e.g. a lane's material)."""
        if isinstance(self.tys[k], types.Array):
            return self.load(self.ptr(k))
        return self.splat(self.c.cast(self.b, self.args[k], self.tys[k], types.float32), _VF)

    def splat(self, value: ir.Value, vty: ir.VectorType) -> ir.Value:
        """A vector with ``value`` in every lane."""
        one = self.b.insert_element(ir.Constant(vty, None), value, ir.Constant(_I32, 0))
        mask = ir.Constant(ir.VectorType(_I32, LANES), [0] * LANES)
        return self.b.shuffle_vector(one, ir.Constant(vty, None), mask)

    def const(self, value: float) -> ir.Value:
        """A float32 constant in every lane."""
        return ir.Constant(_VF, [value] * LANES)

    def ptr(self, k: int, *index: ir.Value | int, vty: ir.VectorType = _VF) -> ir.Value:
        """Pointer to the LANES elements of array argument k at ``index`` (all axes but the last)."""
        arr = self.c.make_array(self.tys[k])(self.c, self.b, value=self.args[k])
        shape = cgutils.unpack_tuple(self.b, arr.shape, self.tys[k].ndim)
        flat = ir.Constant(_I64, 0)
        for ax, i in enumerate(index):
            i = ir.Constant(_I64, i) if isinstance(i, int) else i
            flat = self.b.add(self.b.mul(flat, shape[ax]), i)
        flat = self.b.mul(flat, ir.Constant(_I64, LANES))
        return self.b.bitcast(self.b.gep(arr.data, [flat]), vty.as_pointer())

    def load(self, p: ir.Value) -> ir.Value:
        return self.b.load(p, align=4)

    def store(self, value: ir.Value, p: ir.Value) -> None:
        self.b.store(value, p, align=4)

    def add(self, a, b):
        return self.b.fadd(a, b)

    def sub(self, a, b):
        return self.b.fsub(a, b)

    def mul(self, a, b):
        return self.b.fmul(a, b)

    def div(self, a, b):
        return self.b.fdiv(a, b)

    def sqrt(self, a):
        fn = cgutils.get_or_insert_function(
            self.b.module, ir.FunctionType(_VF, [_VF]), f"llvm.sqrt.v{LANES}f32"
        )
        return self.b.call(fn, [a])

    def gt(self, a, b):
        return self.b.fcmp_ordered(">", a, b)

    def sel(self, m, a, b):
        return self.b.select(m, a, b)

    def norm(self, a):
        """sqrt(a0 a0 + a1 a1 + a2 a2), Warp's ``length`` order."""
        return self.sqrt(self.add(self.add(self.mul(a[0], a[0]), self.mul(a[1], a[1])), self.mul(a[2], a[2])))

    def fmin(self, a, b):
        """Warp's host ``min``: a <= b ? a : (b == b ? b : a)."""
        return self.sel(self.b.fcmp_ordered("<=", a, b), a, self.sel(self.b.fcmp_ordered("==", b, b), b, a))

    def fmax(self, a, b):
        """Warp's host ``max``: a >= b ? a : (b == b ? b : a)."""
        return self.sel(self.b.fcmp_ordered(">=", a, b), a, self.sel(self.b.fcmp_ordered("==", b, b), b, a))

    def active(self, mask: ir.Value, rows_arg: int, need_arg: int) -> ir.Value:
        """``mask`` and the lanes where need < rows (rows: an int64 (LANES,) argument).

        Unmasked kernels (``*_live``) skip the compare: callers use them on rows that every live lane
        has (``kernels.live_rows``); lanes without rows (padding, frozen or diverged envs) then
        run on, and ``frame.store_block`` discards their scratch. The compare and the packing of
        its 64-bit lanes cost 8-18 % of a sweep on AVX2 (``scripts/kernel_timings.py``, 2026-12-17).
        """
        if not self.masked:
            return mask
        rows = self.b.load(self.ptr(rows_arg, vty=_VI), align=8)
        need = self.splat(self.i64(need_arg), _VI)
        return self.b.and_(self.b.icmp_signed("<", need, rows), mask)


def _kernel(build):
    """The (masked, unmasked) intrinsics of one kernel: ``build(masked)`` returns its typer."""
    pair = []
    for masked, suffix in ((True, "simd"), (False, "live")):
        typer = build(masked)
        typer.__name__ = f"{typer.__name__}_{suffix}"
        pair.append(intrinsic(typer))
    return tuple(pair)


def _project(masked: bool):
    """``project_simd`` and ``project_live``'s typer."""

    def project(typingctx, x, w, lam, geo, rows, slot, i, j, rest_row, alpha_t, mode, need):
        """``xpbd.constraints._project`` of constraint (i, j) in all lanes: x (3, N, L), w (N, L),
        lam (6, N, L), geo (5, L) rest lengths (row ``rest_row``), rows (L,) int64; active where need < rows
        (``*_live``: every lane, ``_Vec.active``).

        mode: 0 accumulate the multiplier, 1 start it at 0, 2 keep none (``xpbd.constraints.LAM_*``).
        """
        if not _c_arrays(x, w, lam, geo, rows):
            return None

        def codegen(context, builder, sig, args):
            v = _Vec(context, builder, sig.args, args, masked)
            slot_, i_, j_, mode_ = v.i64(5), v.i64(6), v.i64(7), v.i64(10)
            px = [v.ptr(0, c, i_) for c in range(3)]
            pj = [v.ptr(0, c, j_) for c in range(3)]
            plam = v.ptr(2, slot_, i_)
            xi, xj = [v.load(p) for p in px], [v.load(p) for p in pj]
            wi, wj = v.load(v.ptr(1, i_)), v.load(v.ptr(1, j_))
            lam_old, rest = v.load(plam), v.load(v.ptr(3, v.i64(8)))
            alpha, zero = v.f32(9), v.const(0.0)
            wsum = v.add(wi, wj)
            d = [v.sub(a, b) for a, b in zip(xi, xj, strict=True)]
            length = v.norm(d)
            lam0 = v.sel(builder.icmp_signed("==", mode_, ir.Constant(_I64, 0)), lam_old, zero)
            ok = v.active(builder.and_(v.gt(wsum, zero), v.gt(length, v.const(1.0e-9))), 4, 11)
            den = v.add(wsum, alpha)
            num = v.sub(v.sub(rest, length), v.mul(alpha, lam0))
            s = v.div(num, v.mul(den, length))
            for c in range(3):
                corr = v.mul(s, d[c])
                v.store(v.sel(ok, v.add(xi[c], v.mul(wi, corr)), xi[c]), px[c])
                v.store(v.sel(ok, v.sub(xj[c], v.mul(wj, corr)), xj[c]), pj[c])
            d_lam = v.sel(ok, v.div(num, den), zero)
            keep = builder.icmp_signed("!=", mode_, ir.Constant(_I64, 2))
            v.store(v.sel(keep, v.add(lam0, d_lam), lam_old), plam)
            return context.get_dummy_value()

        return types.void(x, w, lam, geo, rows, slot, i, j, rest_row, alpha_t, mode, need), codegen

    return project


project_simd, project_live = _kernel(_project)


def _predict(masked: bool):
    """``predict_simd`` and ``predict_live``'s typer."""

    def predict(typingctx, x, v, xp, f, w, rows, k, row, dt, gravity, decay):
        """``frame_kernel``'s prediction of particle k (grid row ``row``) in all lanes; xp keeps it.

        x, v, xp, f (3, N, L); w (N, L); rows (L,) int64. Free (w > 0) particles of real rows only.
        """
        if not _c_arrays(x, v, xp, f, w, rows):
            return None

        def codegen(context, builder, sig, args):
            q = _Vec(context, builder, sig.args, args, masked)
            k_ = q.i64(6)
            wk = q.load(q.ptr(4, k_))
            upd = q.active(q.gt(wk, q.const(0.0)), 5, 7)
            dt_, decay_ = q.f32(8), q.f32(10)
            grav = (q.const(0.0), q.const(0.0), q.f32(9))
            for c in range(3):
                pv, px, pxp = q.ptr(1, c, k_), q.ptr(0, c, k_), q.ptr(2, c, k_)
                v0, x0 = q.load(pv), q.load(px)
                v1 = q.add(q.mul(v0, decay_), q.mul(dt_, q.add(grav[c], q.mul(q.load(q.ptr(3, c, k_)), wk))))
                v1 = q.sel(upd, v1, v0)
                x1 = q.sel(upd, q.add(x0, q.mul(dt_, v1)), x0)
                q.store(v1, pv)
                q.store(x1, px)
                q.store(x1, pxp)
            return context.get_dummy_value()

        return types.void(x, v, xp, f, w, rows, k, row, dt, gravity, decay), codegen

    return predict


predict_simd, predict_live = _kernel(_predict)


def _ground(masked: bool):
    """``ground_simd`` and ``ground_live``'s typer."""

    def ground(typingctx, x, v, xp, w, rows, k, row, dt, thickness, mu):
        """``xpbd.contact.ground`` and the velocity update v += (x - x_pred) / dt of particle k, all lanes.

        x, v, xp (3, N, L); w (N, L); rows (L,) int64. Free particles of real rows only.
        """
        if not _c_arrays(x, v, xp, w, rows):
            return None

        def codegen(context, builder, sig, args):
            q = _Vec(context, builder, sig.args, args, masked)
            k_ = q.i64(5)
            zero = q.const(0.0)
            upd = q.active(q.gt(q.load(q.ptr(3, k_)), zero), 4, 6)
            dt_, th, mu_ = q.f32(7), q.f32(8), q.f32(9)
            px, pv = [q.ptr(0, c, k_) for c in range(3)], [q.ptr(1, c, k_) for c in range(3)]
            p = [q.load(a) for a in px]
            vel = [q.load(a) for a in pv]
            pred = [q.load(q.ptr(2, c, k_)) for c in range(3)]
            t0 = q.sub(p[0], q.sub(pred[0], q.mul(dt_, vel[0])))
            t1 = q.sub(p[1], q.sub(pred[1], q.mul(dt_, vel[1])))
            depth = q.sub(th, p[2])
            slide = q.sqrt(q.add(q.add(q.mul(t0, t0), q.mul(t1, t1)), q.mul(zero, zero)))
            scale = q.fmin(q.const(1.0), q.div(q.mul(mu_, depth), q.fmax(slide, q.const(1.0e-12))))
            hit = q.gt(depth, zero)
            g = [q.sel(hit, q.sub(p[a], q.mul(scale, t)), p[a]) for a, t in ((0, t0), (1, t1))]
            g.append(q.sel(hit, th, p[2]))
            for c in range(3):
                q.store(q.sel(upd, g[c], p[c]), px[c])
                q.store(q.sel(upd, q.add(vel[c], q.div(q.sub(g[c], pred[c]), dt_)), vel[c]), pv[c])
            return context.get_dummy_value()

        return types.void(x, v, xp, w, rows, k, row, dt, thickness, mu), codegen

    return ground


ground_simd, ground_live = _kernel(_ground)


def _aero(masked: bool):
    """``aero_simd`` and ``aero_live``'s typer."""

    def aero(typingctx, x, v, f, rows, i0, i1, i2, need, k_drag, k_lift):
        """``formulas.aero_vertex_force`` of triangle (i0, i1, i2) added to its vertices' f, all lanes.

        x, v, f (3, N, L) [m], [m/s], [N]; rows (L,) int64; active where need < rows
        (``*_live``: every lane, ``_Vec.active``).
        """
        if not _c_arrays(x, v, f, rows):
            return None

        def codegen(context, builder, sig, args):
            q = _Vec(context, builder, sig.args, args, masked)
            ids = [q.i64(4), q.i64(5), q.i64(6)]
            xs = [[q.load(q.ptr(0, c, i)) for c in range(3)] for i in ids]
            vs = [[q.load(q.ptr(1, c, i)) for c in range(3)] for i in ids]
            e = [q.sub(xs[1][c], xs[0][c]) for c in range(3)]
            g = [q.sub(xs[2][c], xs[0][c]) for c in range(3)]
            n = [
                q.sub(q.mul(e[(c + 1) % 3], g[(c + 2) % 3]), q.mul(e[(c + 2) % 3], g[(c + 1) % 3]))
                for c in range(3)
            ]
            n_len = q.norm(n)
            three = q.const(3.0)
            vr = [q.div(q.add(q.add(vs[0][c], vs[1][c]), vs[2][c]), three) for c in range(3)]
            speed = q.norm(vr)
            ok = q.active(builder.and_(q.gt(n_len, q.const(1.0e-12)), q.gt(speed, q.const(1.0e-9))), 3, 7)
            area = q.mul(q.const(0.5), n_len)
            u = [q.div(n[c], n_len) for c in range(3)]
            vn = q.add(q.add(q.mul(vr[0], u[0]), q.mul(vr[1], u[1])), q.mul(vr[2], u[2]))
            cos_a = q.div(vn, speed)
            neg = q.const(-1.0)
            sd = q.mul(q.mul(q.mul(q.mul(neg, q.f32(8)), area), speed), vn)
            sl = q.mul(q.mul(q.mul(q.mul(q.mul(neg, q.f32(9)), area), speed), speed), cos_a)
            fi = []
            for c in range(3):
                lift = q.mul(sl, q.sub(u[c], q.mul(cos_a, q.div(vr[c], speed))))
                fi.append(q.div(q.add(q.mul(sd, u[c]), lift), three))
            for i in ids:
                for c in range(3):
                    pf = q.ptr(2, c, i)
                    old = q.load(pf)
                    q.store(q.sel(ok, q.add(old, fi[c]), old), pf)
            return context.get_dummy_value()

        return types.void(x, v, f, rows, i0, i1, i2, need, k_drag, k_lift), codegen

    return aero


aero_simd, aero_live = _kernel(_aero)
