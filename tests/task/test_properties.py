"""Property tests (hypothesis) of the invariants the rest of the code relies on.

- coverage: 0 <= coverage <= (sum of projected triangle areas) / (W x L) + raster error / (W x L), for any
  cloth state (finite positions), both kinds; the union of the triangles cannot cover more than their
  summed areas, and the raster's error is bounded by ``coverage.raster_error_bound``;
- the DMP: any finite action decodes to start and goal inside the workspace box and a tau in its range,
  and the placement trajectory is finite and stays in the box (z >= the soft floor's band);
- rewards: finite for any finite corners and non-negative mean height;
- configs: a config written as JSON and read back (``rl.checkpoint`` save/load) is equal, field for field.
Only public functions are called (coverage's own plain tests live in test_coverage.py).
"""

from __future__ import annotations

import dataclasses
import json
import math

import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from clothfling.config import ConfigError, DmpCfg, TrainCfg
from clothfling.motion.dmp import decode_action, placement_trajectory
from clothfling.presets import PRESETS, train_preset
from clothfling.rl.checkpoint import config_json, load_config, parse_config, save_config
from clothfling.sim.base import grid_triangles
from clothfling.task import coverage as cov
from clothfling.task.mesh import triangle_areas
from clothfling.task.rewards import terminal_terms

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ROWS, COLS = 5, 4
finite32 = st.floats(allow_nan=False, allow_infinity=False, width=32)


@st.composite
def cloth_states(draw):
    """(1, ROWS*COLS, 3) positions [m]: a grid anywhere within 2 m, jittered, crumpled or folded, some
    vertices on the ground band and some above it."""
    spacing = draw(st.floats(0.01, 0.2))
    r, c = torch.meshgrid(torch.arange(ROWS), torch.arange(COLS), indexing="ij")
    base = torch.stack([r * spacing, c * spacing, torch.zeros_like(r, dtype=torch.float32)], -1)
    base = base.reshape(-1, 3).float()
    jitter = draw(st.lists(st.floats(-0.5, 0.5), min_size=3 * ROWS * COLS, max_size=3 * ROWS * COLS))
    scale = draw(st.floats(0.0, 1.0))
    pos = base + scale * torch.tensor(jitter, dtype=torch.float32).reshape(-1, 3)
    lift = draw(st.floats(0.0, 0.05))
    pos[:, 2] = pos[:, 2].abs() * lift / 0.5  # heights in [0, lift]: around the 15 mm band
    return pos.unsqueeze(0)


@SETTINGS
@given(cloth_states(), st.booleans(), st.sampled_from([0.0025, 0.005]))
def test_coverage_is_bounded_by_mesh_area_plus_raster_error(pos, height_aware, cell):
    tris = grid_triangles(ROWS, COLS)
    nominal = torch.tensor([0.7 * 0.45])
    kw = {"height_aware": height_aware, "cell": cell, "ground_band": 0.015}
    c = cov.coverage(pos, tris, nominal, **kw)
    mesh = triangle_areas(pos, tris, projected=True).sum(-1)
    err = cov.raster_error_bound(pos, tris, **kw)
    assert torch.isfinite(c).all()
    assert (c >= 0).all()
    assert (c <= (mesh + err) / nominal + 1e-6).all(), (c, mesh, err)


@SETTINGS
@given(st.lists(finite32, min_size=55, max_size=55), st.integers(1, 3))
def test_any_finite_action_decodes_inside_the_box_and_a_finite_trajectory(values, envs):
    dmp = DmpCfg()
    a = torch.tensor(values, dtype=torch.float32).expand(envs, 55).contiguous()
    p = decode_action(a, dmp)
    for point in (p.y0, p.g):
        assert (point[:, 0] >= dmp.x_range[0]).all() and (point[:, 0] <= dmp.x_range[1]).all()
        assert (point[:, 1] >= dmp.z_range[0]).all() and (point[:, 1] <= dmp.z_range[1]).all()
    assert (p.tau >= dmp.tau_range[0]).all() and (p.tau <= dmp.tau_range[1]).all()
    assert torch.isfinite(p.w).all() and (p.w.abs() <= dmp.weight_scale).all()
    start = torch.tensor([[0.0, 0.85]]).expand(envs, 2).contiguous()
    xz, vel = placement_trajectory(a, start, dmp, 3.0, 1.0 / 120.0)
    assert torch.isfinite(xz).all() and torch.isfinite(vel).all()
    assert (xz[..., 1] >= dmp.z_range[0] - dmp.z_floor_softness).all()  # the soft floor holds z up


coords = st.floats(-1000.0, 1000.0, allow_nan=False, width=32)


@SETTINGS
@given(st.lists(coords, min_size=12, max_size=12), st.floats(0.0, 1e3, width=32), st.floats(-10.0, 10.0))
def test_rewards_are_finite_for_any_finite_corners(values, height, x_origin):
    """Corners within +-1 km: far beyond any cloth (coverage clips at 8 m; the guard flags > 30 m/s)."""
    corners = torch.tensor(values, dtype=torch.float32).reshape(1, 4, 3)
    terms = terminal_terms(corners, torch.tensor([height], dtype=torch.float32), x_origin)
    for name, t in terms.items():
        assert torch.isfinite(t).all(), name
    assert terms["area"].item() >= 0 and 0 < terms["height"].item() <= 1


def _leaves(obj, prefix=""):
    """(dotted name, value) of every scalar field of a nested config."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            yield from _leaves(v, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", v


def _replace(obj, dotted: str, value):
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(obj, **{head: value})
    return dataclasses.replace(obj, **{head: _replace(getattr(obj, head), rest, value)})


@st.composite
def configs(draw) -> TrainCfg:
    """A valid TrainCfg: a preset and method with up to 4 scalar fields moved near their value."""
    cfg = train_preset(draw(st.sampled_from(PRESETS)), draw(st.sampled_from(["full", "static-start"])))
    leaves = [(n, v) for n, v in _leaves(cfg) if isinstance(v, (bool, int, float))]
    for _ in range(draw(st.integers(0, 4))):
        name, value = draw(st.sampled_from(leaves))
        if isinstance(value, bool):
            new = draw(st.booleans())
        elif isinstance(value, int):
            new = value + draw(st.integers(-2, 2))
        else:
            new = value * draw(st.floats(0.5, 1.5, allow_subnormal=False))
        try:
            cfg = _replace(cfg, name, new)
        except ConfigError:
            assume(False)
    return cfg


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(configs())
def test_config_round_trips_exactly_through_json_and_a_run_folder(tmp_path_factory, cfg):
    assert parse_config(config_json(cfg)) == cfg
    folder = tmp_path_factory.mktemp("cfg")
    save_config(folder, cfg)
    back = load_config(folder)
    assert back == cfg and config_json(back) == config_json(cfg)
    floats = [v for _, v in _leaves(back) if isinstance(v, float)]
    assert all(math.isfinite(v) for v in floats)
    assert json.loads((folder / "config.json").read_text()) == json.loads(json.dumps(dataclasses.asdict(cfg)))
