"""The default CPU cloth backend: ``XpbdCloth``'s state and physics, stepped by vectorised numba code.

Same state arrays, construction, reshape, snapshot and restore as ``XpbdCloth`` (it subclasses it, so
both read the same configs the same way); only the stepping differs. Each control frame runs the pair
search, the substeps and the divergence guard for blocks of ``LANES`` envs laid out lane-innermost,
so each constraint projection is one vector operation across 16 envs (``simd``), and
``sim.cpu_threads`` threads step disjoint block ranges (numba releases the GIL). It repeats the Warp
kernels' float32 operations in the same order, so both backends agree bitwise
(tests/sim/test_cpu_parity.py). Its speed is measured, not quoted here, because it moves with every kernel
change: ``clothfling bench --sections cloth`` times it on the swing scene (``--sections env`` times a
FlingEnv step on this path and on the Warp kernels side by side, in one process).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
import warp as wp

from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim.base import split_ranges
from clothfling.sim.formulas import pair_search
from clothfling.sim.materials import EnvMaterials
from clothfling.sim.xpbd.numba.contact import GRID_DIM
from clothfling.sim.xpbd.numba.frame import frame_blocks
from clothfling.sim.xpbd.numba.kernels import LANES
from clothfling.sim.xpbd.warp.backend import XpbdCloth


def kernels_on_disk() -> bool:
    """Whether numba's disk cache holds the frame kernel, so this run loads it instead of compiling
    (~1 min on 2 cores); True when numba's cache layout is not the one known here (say nothing)."""
    try:
        return os.path.exists(frame_blocks._cache._cache_file._index_path)
    except AttributeError:
        return True


def _np(t: torch.Tensor) -> np.ndarray:
    """Zero-copy numpy view of a CPU tensor."""
    return t.numpy()


class XpbdCpuCloth(XpbdCloth):
    """E grid cloths stepped on the CPU's vector units and cores; see ``XpbdCloth`` for the layout."""

    def __init__(
        self,
        cloth: ClothCfg,
        sim: SimCfg,
        lengths: torch.Tensor,
        grasp_w: torch.Tensor,
        materials: EnvMaterials | None = None,
        span: EnvMaterials | None = None,
    ):
        """lengths (E,) [m]; grasp_w (E, 2, 3) [m] world; materials as ``XpbdCloth``'s. CPU only."""
        if sim.device != "cpu":
            raise ConfigError(
                f"sim.device = {sim.device!r} is not allowed with sim.cpu_impl = 'numba'; use cpu"
            )
        super().__init__(cloth, sim, lengths, grasp_w, materials, span)
        self._frames = 0
        self._frame_cache: tuple = (None, ())  # (the _params it was made from, _frame_params)
        self._alloc_blocks()
        self._views = self._state_views()

    def _thread_ranges(self, threads: int) -> tuple[list[tuple[int, int]], ThreadPoolExecutor | None]:
        """Split the env blocks into contiguous (first, count) ranges, one per thread."""
        return split_ranges(-(-self.num_envs // LANES), threads)

    def _alloc_blocks(self) -> None:
        """Per-block lane-innermost scratch (B = ceil(E / LANES) blocks) and pair-search tables."""
        b, n, lanes = -(-self.num_envs // LANES), self.n_max, LANES
        f32 = np.float32
        xs = [np.zeros((b, 3, n, lanes), f32) for _ in range(4)]  # x, v, x_pred, aero f: (B, 3, N, L)
        self._scratch = (*xs, np.zeros((b, n, lanes), f32), np.zeros((b, 6, n, lanes), f32))
        self._lanes = (
            np.zeros((b, lanes), np.int64),  # (B, L) rows of live envs, 0 for padding lanes
            np.zeros((b, 5, lanes), f32),  # (B, 5, L) [m] dx, dy, 2 dx, 2 dy, diagonal
            np.zeros((b, 2, 3, lanes), f32),  # (B, 2, 3, L) [m] grasp at frame start
            np.zeros((b, 2, 3, lanes), f32),  # (B, 2, 3, L) [m] grasp target
            np.zeros((b, 2, lanes), np.int64),  # (B, 2, L) held corners
            np.zeros((b, 4, lanes), f32),  # (B, 4, L) kernel materials (materials.KERNEL_FIELDS)
        )
        cells = GRID_DIM**3
        self._tables = (
            np.zeros((b, n), np.int32),  # (B, N) hash of each cell
            np.zeros((b, n), np.int32),  # (B, N) cells bucketed by hash
            np.zeros((b, 2, n), np.int32),  # (B, 2, N) grid row and column of each bucketed cell
            np.full((b, cells), -1, np.int64),  # (B, 32^3) stamp of the search that filled a bucket
            np.zeros((b, cells), np.int32),  # (B, 32^3) first entry of a bucket in ``order``
            np.zeros((b, cells), np.int32),  # (B, 32^3) entries in a bucket
            np.zeros((b, 2, n, 16), f32),  # (B, 2, N, 16) per-triangle terms of the candidate tests
            np.zeros((b, 3, n), np.int64),  # (B, 3, N) virtual cell of each centre
            np.zeros((b, 2, 3), np.int64),  # (B, 2, 3) lowest, highest queried cell per axis
            np.zeros((b, n, 32), f32),  # (B, N, 32) triangle terms and vertex i00 per sorted cell
        )

    def _state_views(self) -> tuple:
        """Zero-copy numpy views of the Warp-owned state and pair arrays, in ``frame_blocks``' order."""
        e, t = self.num_envs, self._t
        pairs = (
            _np(wp.to_torch(self._pair_p).view(e, -1)),  # (E, cap)
            _np(wp.to_torch(self._pair_tri).view(e, -1, 3)),  # (E, cap, 3)
            _np(wp.to_torch(self._pair_side).view(e, -1)),  # (E, cap)
        )
        count, lost = (_np(wp.to_torch(a)) for a in (self._pair_count, self._pair_overflow))
        state = [t["x3"], t["v3"], t["w"].view(e, self.n_max), t["rows"], t["rest"]]
        state += [t["g_from3"], t["g_to3"], t["held2"], t["flags"], t["mat"].view(e, 4)]
        return (*(_np(a) for a in state), pairs, count, lost)

    def _search(self) -> tuple[float, float, int]:
        """(reach [m], 1 / cell [1/m], frame number) of the pair search, reach -1 without self-contact."""
        if not self.cloth.self_contact:
            return (np.float32(-1.0), np.float32(1.0), self._frames)
        reach, cell = pair_search(self.cloth, self.cols, self.rows_max)
        return (np.float32(reach), np.float32(1.0) / np.float32(cell), self._frames)

    def _frame_params(self):
        """``_params`` as numba scalars (``FrameParams.numba``); converted once per ``_params``
        (``reshape`` makes a new one), not per frame."""
        if self._frame_cache[0] is not self._params:
            self._frame_cache = (self._params, self._params.numba())
        return self._frame_cache[1]

    def step(self, grasp_w: torch.Tensor) -> None:
        """Advance one control frame; held corners move linearly to ``grasp_w`` (E, 2, 3) [m]."""
        self._t["g_to3"].copy_(grasp_w)
        tail = (*self._views, self._scratch, self._lanes, self._tables, self._frame_params(), self._search())
        if self._pool is None:
            frame_blocks(0, self._ranges[0][1], *tail)
        else:
            jobs = [self._pool.submit(frame_blocks, b0, b0 + n, *tail) for b0, n in self._ranges]
            for j in jobs:
                j.result()
        self._frames += 1
