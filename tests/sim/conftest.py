"""Fixtures of the cloth tests."""

import pytest

from clothfling.sim.xpbd.numba.backend import XpbdCpuCloth
from clothfling.sim.xpbd.warp.backend import XpbdCloth


@pytest.fixture(params=[XpbdCloth, XpbdCpuCloth], ids=["warp", "numba"])
def xpbd_cls(request) -> type:
    """The XPBD backend a physics check builds: Warp's kernels, then the numba CPU path, which repeats
    their float32 operations and so must meet the same known answers."""
    return request.param
