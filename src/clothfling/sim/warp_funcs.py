"""The Warp funcs every Warp path shares: the air model and the pair-search radius.

Each is the Warp form of its definition in ``sim.formulas`` (tests/sim/test_formulas.py checks them
bitwise): the env-thread and block XPBD kernels and the VBD backend's air kernel all call these, so
the three fly the same aerodynamic model.
"""

from __future__ import annotations

import warp as wp

from clothfling.sim.formulas import CELL_SLACK

# forward only: no adjoints to compile (halves the first-use compile time)
wp.set_module_options({"enable_backward": False})

_CELL_SLACK = wp.constant(CELL_SLACK)


@wp.func
def aero_vertex_force(
    x0: wp.vec3, x1: wp.vec3, x2: wp.vec3, v0: wp.vec3, v1: wp.vec3, v2: wp.vec3, k_drag: float, k_lift: float
) -> wp.vec3:
    """``formulas.aero_vertex_force`` of one triangle: the force [N] on each of its vertices."""
    nrm = wp.cross(x1 - x0, x2 - x0)
    n_len = wp.length(nrm)
    vr = (v0 + v1 + v2) / 3.0
    speed = wp.length(vr)
    fi = wp.vec3(0.0)
    if n_len > 1.0e-12 and speed > 1.0e-9:
        area = 0.5 * n_len
        n = nrm / n_len
        vn = wp.dot(vr, n)
        vhat = vr / speed
        cos_a = vn / speed
        drag = (-k_drag * area * speed * vn) * n
        lift = (-k_lift * area * speed * speed * cos_a) * (n - cos_a * vhat)
        fi = (drag + lift) / 3.0
    return fi


@wp.func
def query_radius(reach: float, dx: float, dy: float) -> float:
    """``formulas.query_radius``: how far [m] from a particle a cell centre may hold a contact triangle."""
    return reach + _CELL_SLACK * (dx + dy)
