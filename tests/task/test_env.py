"""FlingEnv: the VecEnv contract, the observation, baselines, probe modes and divergence handling."""

import dataclasses
from dataclasses import replace

import pytest
import torch
from rsl_rl.env import VecEnv

from clothfling.config import ClothCfg, EvalCfg, MaterialCfg
from clothfling.config.material import MATERIAL_MODES
from clothfling.eval.evaluate import heldout_lengths, heldout_materials
from clothfling.presets import env_preset, train_preset
from clothfling.sim.materials import EnvMaterials
from clothfling.task.env import NUM_ACTIONS, FlingEnv, draw_lengths, env_materials
from clothfling.task.env_state import env_state, load_env_state
from clothfling.task.observations import (
    JOINT_VEL,
    OBS_DIM,
    ORACLE_DIM,
    PROBE_ABS,
    PROBE_CORNERS,
    oracle_features,
)

torch.set_num_threads(1)


def _cfg(**kw):
    base = env_preset("ci")
    return dataclasses.replace(base, num_envs=2, **kw)


@pytest.fixture(scope="module")
def env():
    # with the drag-lift air: in the paper's air-free physics the probe swings the free corners inward
    # by up to 0.3 m (measured), which the layout checks below would read as a wrong slot
    base = env_preset("ci")
    return FlingEnv(_cfg(cloth=dataclasses.replace(base.cloth, air="drag-lift")))


def test_vecenv_contract(env):
    assert isinstance(env, VecEnv)
    assert (env.num_envs, env.num_actions, env.max_episode_length) == (2, NUM_ACTIONS, 1)
    obs = env.get_observations()
    assert obs["policy"].shape == (2, OBS_DIM) and obs.batch_size == torch.Size([2])
    o, r, d, extras = env.step(torch.zeros(2, NUM_ACTIONS))
    assert r.shape == (2,) and torch.isfinite(r).all()
    assert torch.equal(d, torch.ones(2, dtype=d.dtype))
    assert "time_outs" not in extras  # one-step episodes: A = r_T - V(s0), Eq. 9
    for key in (
        "reward/area",
        "reward/direction_weighted",
        "coverage/height_aware",
        "penalty/safety_frac",
        "diverged/count",
    ):
        assert key in extras["log"]
    # probe mode "once": the observation never changes between episodes
    assert torch.equal(o["policy"], obs["policy"])


def test_observation_layout(env):
    obs = env.get_observations()["policy"]
    assert torch.allclose(obs[:, :14], env.q0.float())
    assert torch.equal(obs[:, JOINT_VEL], torch.zeros(2, 14))
    abs_xz = obs[:, PROBE_ABS].reshape(2, 8, 2)
    assert abs_xz[:, :, 1].min() > 0.5  # the probe moves around the hanging start height
    corners = obs[:, PROBE_CORNERS].reshape(2, 8, 2, 3)
    # free corners hang below the grippers at y = -W/2 and +W/2 and swing with the probe
    assert torch.allclose(corners[:, :, 0, 1], torch.full((2, 8), -0.35), atol=0.1)
    assert torch.allclose(corners[:, :, 1, 1], torch.full((2, 8), 0.35), atol=0.1)
    assert corners[..., 0].std(dim=1).min() > 1e-3


def test_episode_is_deterministic_and_resets(env):
    a = 0.3 * torch.randn(2, NUM_ACTIONS, generator=torch.Generator().manual_seed(3))
    _, r1, _, _ = env.step(a)
    _, r2, _, _ = env.step(a)
    assert torch.equal(r1, r2)  # each step starts from the same settled snapshot


@pytest.mark.parametrize("impl", ["numba", "warp"])
def test_freezing_finished_envs_changes_no_result(impl, monkeypatch):
    """Each env is frozen after its end frame: results equal bitwise those of a run that steps every
    env to the batch's last frame (actions of different durations, so the end frames differ)."""
    ci = env_preset("ci")
    env = FlingEnv(replace(ci, num_envs=3, sim=replace(ci.sim, cpu_impl=impl)))
    a = torch.zeros(3, NUM_ACTIONS)
    a[:, 54] = torch.tensor([-3.0, 0.0, 3.0])  # tau: short, mid and long placements
    env.step(a)
    frozen = env.last
    monkeypatch.setattr(env.cloth, "freeze", lambda env_mask: None)
    env.step(a)
    assert len(set(env.last.end_frame.tolist())) == 3
    for name in ("total", "coverage_height_aware", "diverged", "fling", "fling_margin", "final_positions"):
        assert torch.equal(getattr(frozen, name), getattr(env.last, name)), name
    for key in frozen.terms:
        assert torch.equal(frozen.terms[key], env.last.terms[key]), key


def test_static_start_zeroes_probing():
    env = FlingEnv(_cfg(method="static-start"))
    obs = env.get_observations()["policy"]
    assert torch.equal(obs[:, 28:], torch.zeros(2, OBS_DIM - 28))
    assert obs[:, :14].abs().sum() > 0


def test_single_length_and_seeded_lengths():
    gen = lambda: torch.Generator().manual_seed(5)  # noqa: E731
    single = draw_lengths(_cfg(method="single-length"), 6, gen())
    assert torch.equal(single, torch.full((6,), 0.7, dtype=torch.float64))
    full = draw_lengths(_cfg(), 6, gen())
    assert torch.equal(full, draw_lengths(_cfg(), 6, gen()))
    assert full.min() >= 0.45 and full.max() <= 0.70 and full.std() > 0


def test_resample_changes_observation():
    env = FlingEnv(_cfg(probe_mode="resample", resample_every=1, seed=11))
    before, lengths = env.get_observations()["policy"].clone(), env.lengths.clone()
    o, *_ = env.step(torch.zeros(2, NUM_ACTIONS))
    assert not torch.equal(env.lengths, lengths)
    assert not torch.equal(o["policy"], before)


def test_bad_actions_are_rejected(env):
    a = torch.zeros(2, NUM_ACTIONS)
    a[1, 54] = float("nan")
    with pytest.raises(ValueError, match=r"actions\[1, 54\]"):
        env.step(a)
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(3, NUM_ACTIONS))


def test_divergence_gets_penalty_and_reset(env):
    """A NaN injected into one env's cloth: that env gets the penalty, the other is untouched."""
    a = torch.zeros(2, NUM_ACTIONS)
    _, clean, _, _ = env.step(a)
    original = env._start.positions.clone()
    env._start.positions[1, 5, 2] = float("nan")
    try:
        _, r, _, extras = env.step(a)
    finally:
        env._start.positions.copy_(original)
    assert r[1] == -env.cfg.reward.divergence_penalty
    assert r[0] == clean[0]
    assert float(extras["log"]["diverged/count"]) == 1.0
    _, again, _, _ = env.step(a)
    assert torch.equal(again, clean)


def test_random_materials_are_seeded_resampled_and_reach_the_cloth():
    cfg = _cfg(probe_mode="resample", resample_every=1, seed=4, material=MaterialCfg(mode="random"))
    env = FlingEnv(cfg)
    first = env.materials.table().clone()  # (E, 5)
    assert torch.equal(first, env_materials(cfg, 2, seeded_after_lengths(cfg)).table())
    assert not torch.equal(first[0], first[1])
    env.step(torch.zeros(2, NUM_ACTIONS))
    assert not torch.equal(env.materials.table(), first)  # redrawn with the lengths
    assert torch.equal(env.cloth.materials.table(), env.materials.table())
    state = env_state(env)
    fresh = FlingEnv(cfg)
    load_env_state(fresh, state)  # resume rebuilds the saved materials
    assert torch.equal(fresh.cloth.materials.table(), env.materials.table())


def seeded_after_lengths(cfg) -> torch.Generator:
    """The env's generator after its length draws (materials come next)."""
    gen = torch.Generator().manual_seed(cfg.seed)
    draw_lengths(cfg, cfg.num_envs, gen)
    return gen


def test_fixed_materials_draw_nothing_and_single_evaluates_on_random_ones():
    cfg = _cfg()
    gen = seeded_after_lengths(cfg)
    state = gen.get_state()
    assert torch.equal(env_materials(cfg, 2, gen).table(), EnvMaterials.fixed(cfg.cloth, 2).table())
    assert torch.equal(gen.get_state(), state)  # the paper setup's random stream is unchanged
    ev = EvalCfg(n_cloths=5)
    train = train_preset("ci")
    runs = {m: replace(train, env=replace(train.env, material=MaterialCfg(mode=m))) for m in MATERIAL_MODES}
    cotton = EnvMaterials.fixed(ClothCfg(), 5).table()
    assert torch.equal(heldout_materials(runs["fixed"], ev).table(), cotton)
    drawn = heldout_materials(runs["random"], ev)
    assert torch.equal(heldout_materials(runs["single"], ev).table(), drawn.table())  # same eval cloths
    static = replace(runs["random"], env=replace(runs["random"].env, method="static-start"))
    assert torch.equal(heldout_materials(static, ev).table(), drawn.table())
    assert torch.equal(heldout_lengths(runs["random"], ev), heldout_lengths(runs["fixed"], ev))


def test_oracle_observation_appends_length_and_material():
    env = FlingEnv(_cfg(observation="oracle", material=MaterialCfg(mode="random")))
    obs = env.get_observations()["policy"]
    assert obs.shape == (2, OBS_DIM + ORACLE_DIM)
    assert torch.equal(obs[:, OBS_DIM:], oracle_features(env.lengths, env.materials))
    assert torch.allclose(obs[:, OBS_DIM + 1].double(), env.materials.areal_density, rtol=1e-6)


def test_variety_preset_resamples_random_materials():
    cfg = env_preset("variety")
    assert (cfg.material.mode, cfg.probe_mode) == ("random", "resample")
    assert cfg.num_envs == env_preset("quick").num_envs
