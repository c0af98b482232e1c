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
