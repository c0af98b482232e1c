"""Shared test setup: CPU only, quiet Warp, one seed."""

import os

import pytest

os.environ.setdefault("WARP_CACHE_PATH", os.path.join(os.path.dirname(__file__), "..", ".warp_cache"))


@pytest.fixture(autouse=True)
def _seed():
    import torch

    torch.manual_seed(0)
    yield


def pytest_collection_finish(session):
    """Treat "no tests collected" as a failure, as CI requires."""
    if not session.items:
        raise pytest.UsageError("no tests collected")


@pytest.fixture(scope="session")
def ci_rollout():
    """One zero-action ``ci`` episode recorded every 20th frame, and the grid triangles (videos, figures)."""
    import torch

    from clothfling.presets import env_preset
    from clothfling.task.env import FlingEnv

    torch.set_num_threads(1)
    env = FlingEnv(env_preset("ci"))
    env.record_every = 20
    env.step(torch.zeros(env.num_envs, 55))
    return env, env.triangles
