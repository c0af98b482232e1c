"""The Gymnasium and SB3 front doors (issue 34 item 2): spaces, seeded resets, steps, an SB3 PPO learn."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import clothfling.gym  # noqa: E402,F401  (registers ClothFling-v0)


@pytest.fixture(scope="module")
def envs():
    e = gymnasium.make_vec("ClothFling-v0", num_envs=3, preset="ci")
    yield e
    e.close()


def test_spaces_and_a_step(envs):
    assert envs.single_observation_space.shape == (92,)
    assert envs.single_action_space.shape == (55,)
    obs, info = envs.reset(seed=5)
    assert obs.shape == (3, 92) and obs.dtype == np.float32
    assert envs.observation_space.contains(obs)
    actions = np.random.default_rng(0).normal(0.0, 0.5, (3, 55)).astype(np.float32)
    nxt, rew, term, trunc, info = envs.step(actions)
    assert nxt.shape == (3, 92) and rew.shape == (3,) and np.isfinite(rew).all()
    assert term.all() and not trunc.any()  # one step is one whole placement episode
    assert np.array_equal(info["final_obs"], obs) and info["coverage"].shape == (3,)


def test_reset_seed_redraws_the_same_cloths(envs):
    a, _ = envs.reset(seed=7)
    b, _ = envs.reset(seed=8)
    c, _ = envs.reset(seed=7)
    assert np.array_equal(a, c) and not np.array_equal(a, b)
    assert envs.unwrapped.cfg.seed == 7  # the env seed the cloths were drawn from


def test_sb3_ppo_learns_for_two_updates():
    sb3 = pytest.importorskip("stable_baselines3")
    venv = clothfling.gym.sb3_vec_env(num_envs=2, preset="ci")
    model = sb3.PPO("MlpPolicy", venv, n_steps=2, batch_size=4, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=8)  # 2 envs x 2 steps per rollout: 2 updates
    assert model.num_timesteps >= 8
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (2, 55)
