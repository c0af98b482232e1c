"""The block-per-env XPBD kernel (``sim.xpbd_kernel = "block"``) against the env-thread reference.

Colouring changes the constraint order, so the physics is checked statistically (issue 14): peak
stretch at the defaults <= 5 % and the motion suite's ensemble coverage within 2 standard errors of
the env-thread kernel's, here on a reduced ensemble (the full suite: ``clothfling bench --sections
block_parity``). Per feature: free fall, a self-contact fold, NaN guard, bitwise snapshot/restore,
the episode graph and FlingEnv's episode call (bitwise against the per-frame loop), the pair search
and its colouring, 4 CPU lanes against 1. CUDA checks are marked ``gpu`` and skip without a CUDA
device.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import replace

import pytest
import torch
import warp as wp

from clothfling.bench.gpu import _lengths, _targets, _with_kernel, suite_gaps
from clothfling.bench.runner import BenchOpts
from clothfling.bench.swing import swing_scene
from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.presets import env_preset
from clothfling.sim import make_cloth
from clothfling.sim.materials import SILK, TOWEL, EnvMaterials
from clothfling.sim.xpbd.block.backend import BlockXpbdCloth
from clothfling.sim.xpbd.warp.backend import XpbdCloth
from clothfling.task.env import FlingEnv

G = 9.81
BLOCK = SimCfg(xpbd_kernel="block")
NO_AIR = ClothCfg(air_density=0.0, self_contact=False)


def _cuda() -> bool:
    wp.init()
    return wp.is_cuda_available()


needs_cuda = pytest.mark.skipif(not _cuda(), reason="needs a CUDA device")


def grasp(e: int, z: float = 1.0) -> torch.Tensor:
    """(E, 2, 3) [m] grasp points W apart along y at height z."""
    g = torch.zeros(e, 2, 3)
    g[:, 0, 1], g[:, 1, 1], g[:, :, 2] = -0.35, 0.35, z
    return g


def folded(c: XpbdCloth, low: float = 0.0, high: float = 0.006) -> torch.Tensor:
    """(E, n_max, 3) [m] each cloth flat at z = low [m], its second half folded back at z = high."""
    x = c.positions().clone()
    for e, r in enumerate(c.rows.tolist()):
        half = r // 2
        row = torch.arange(r, dtype=torch.float32)
        fold_x = torch.where(row < half, row, 2 * half - row) * float(c._t["rest"][e][1])
        p = x[e, : r * c.cols].view(r, c.cols, 3)
        p[..., 0] = fold_x[:, None]
        p[..., 2] = torch.where(row < half, low, high)[:, None]
    return x


def test_the_config_field_selects_the_block_kernel_and_rejects_others():
    c = make_cloth(ClothCfg(), BLOCK, torch.tensor([0.5]), grasp(1))
    assert isinstance(c, BlockXpbdCloth) and c.block_dim == 1  # the CPU runs tile code with one lane
    with pytest.raises(ConfigError, match="sim.xpbd_kernel"):
        SimCfg(xpbd_kernel="warp")
    with pytest.raises(ConfigError, match="targets_w"):
        c.run_frames(torch.zeros(2, 3, 2, 3))


def test_free_fall_matches_half_g_t2():
    cfg = replace(NO_AIR, damping=0.0, spacing=0.1)  # symplectic Euler: 1/n = 0.2 % at 16 substeps
    c = make_cloth(cfg, BLOCK, torch.tensor([0.5, 0.7]), grasp(2, z=5.0))
    z0 = c.positions()[..., 2].clone()
    c.set_grasped(torch.zeros(2, 2, dtype=torch.bool))
    for _ in range(30):
        c.step(grasp(2, z=5.0))
    t = 30 * BLOCK.frame_dt
    drop = (z0 - c.positions()[..., 2])[c.active_mask()]
    assert float((drop / (0.5 * G * t * t) - 1).abs().max()) < 0.01


def test_peak_stretch_of_the_swing_scene_stays_within_5_percent():
    opts = BenchOpts(envs=2, skip_vbd=True, settle_s=0.0)
    r = swing_scene("xpbd", 2, _with_kernel(opts, "block"))
    assert r["max_stretch_pinned"] <= 1.05 and r["diverged_envs"] == 0


def test_reduced_suite_ensemble_agrees_with_the_env_thread_kernel():
    # 2 fast flings x 3 timings on one length: a broken constraint set or contact moves coverage by
    # tens of points, far outside 2 s.e.; the floor of 1 point is the raster's resolution, for
    # ensembles whose members all land the same (s.e. 0)
    names = ["fling_fast_release", "fling_fast_hold"]
    g = suite_gaps("cpu", names, (0.96, 1.0, 1.04), (0.575,), settle=0.3)
    assert g["diverged_envs"] == {"block": 0, "env-thread": 0}
    for name, gap in g["motion_mean_gap_points"].items():
        se = g["motion_mean_gap_se_points"][name]
        assert abs(gap) <= max(2.0 * se, 1.0), (name, gap, se)


@pytest.mark.parametrize("self_contact", [True, False])
def test_a_folded_layer_rests_on_the_one_below(self_contact):
    # a folded cloth released on the ground: with self-contact the top layer keeps >= 3/4 of the
    # thickness over the layer below (the pairs run colour by colour); without, it falls through
    cfg = replace(ClothCfg(), self_contact=self_contact)
    c = make_cloth(cfg, BLOCK, torch.tensor([0.6]), grasp(1))
    state = c.snapshot()
    state.positions, state.grasped[:] = folded(c, 0.004, 0.0085), False
    state.velocities.zero_()
    c.restore(state, torch.tensor([True]))
    for _ in range(30):
        c.step(grasp(1))
    r = int(c.rows[0])
    z = c.positions()[0, : r * c.cols, 2].view(r, c.cols)
    half = r // 2
    gap = z[half + 1 : 2 * half - 1] - z[2:half].flip(0)  # row h + k over row h - k, inner rows
    assert not c.diverged().any()
    assert (float(gap.min()) >= 0.75 * cfg.thickness) == self_contact


def test_divergence_guard_flags_only_the_poisoned_env():
    lengths = torch.tensor([0.5, 0.6, 0.7])
    clean = make_cloth(ClothCfg(), BLOCK, lengths, grasp(3))
    bad = make_cloth(ClothCfg(), BLOCK, lengths, grasp(3))
    snap = bad.snapshot()
    bad.positions()[1, 30, 0] = float("nan")
    for _ in range(5):
        clean.step(grasp(3, 1.01))
        bad.step(grasp(3, 1.01))
    assert bad.diverged().tolist() == [False, True, False] and not clean.diverged().any()
    for e in (0, 2):
        assert torch.equal(bad.positions()[e], clean.positions()[e])
    assert torch.isfinite(bad.positions()).all() and float(bad.velocities()[1].abs().max()) == 0.0
    bad.restore(snap, torch.tensor([False, True, False]))
    assert not bad.diverged().any()


def test_restore_is_bitwise_and_two_threads_equal_one():
    lengths = torch.tensor([0.45, 0.6, 0.7])
    a = make_cloth(ClothCfg(), BLOCK, lengths, grasp(3))
    b = make_cloth(ClothCfg(), replace(BLOCK, cpu_threads=1), lengths, grasp(3))
    targets = _targets(3, 25, 0.7, BLOCK.frame_dt, "cpu")
    for f in range(1, 6):
        a.step(targets[:, f])
    snap = a.snapshot()
    for f in range(6, 25):
        a.step(targets[:, f])
    first = a.positions().clone()
    a.restore(snap, torch.ones(3, dtype=torch.bool))
    assert torch.equal(a.positions(), snap.positions)
    for f in range(6, 25):
        a.step(targets[:, f])
    assert torch.equal(a.positions(), first) and torch.equal(a.velocities(), a.snapshot().velocities)
    for f in range(1, 25):
        b.step(targets[:, f])
    assert torch.equal(b.positions(), first)


def test_two_materials_in_one_batch_equal_each_alone():
    # silk and towel in one batch: each env steps with its own per-env material, as if it ran alone
    # (shortcuts off: they are batch-wide, and towel's heavy particles keep stretch multipliers on)
    lengths = torch.tensor([0.5, 0.6])
    mats = EnvMaterials.fixed(SILK, 2).where(torch.tensor([False, True]), EnvMaterials.fixed(TOWEL, 2))
    sim = replace(BLOCK, xpbd_shortcuts=False)
    both = make_cloth(ClothCfg(), sim, lengths, grasp(2), mats)
    alone = [
        make_cloth(ClothCfg(), sim, lengths[e : e + 1], grasp(1), EnvMaterials.fixed(c, 1))
        for e, c in enumerate((SILK, TOWEL))
    ]
    targets = _targets(2, 30, 0.7, BLOCK.frame_dt, "cpu")
    for f in range(1, 30):
        both.step(targets[:, f])
        for e, c in enumerate(alone):
            c.step(targets[e : e + 1, f])
    for e, c in enumerate(alone):
        assert torch.equal(both.positions()[e], c.positions()[0])


def test_episode_graph_equals_per_frame_steps():
    # Warp captures the same launches into a CPU graph; on CUDA this is the CUDA graph path
    lengths = _lengths(3, ClothCfg())
    c = make_cloth(ClothCfg(), BLOCK, lengths, grasp(3))
    targets = _targets(3, 20, 0.7, BLOCK.frame_dt, "cpu")
    start = c.snapshot()
    c.run_frames(targets, release_at=12, graph=False)
    steps = (c.positions().clone(), c.velocities().clone(), c.grasped().clone())
    for _ in range(2):  # capture, then a replay with the targets copied in place
        c.restore(start, torch.ones(3, dtype=torch.bool))
        c.run_frames(targets, release_at=12, graph=True)
        assert torch.equal(c.positions(), steps[0]) and torch.equal(c.velocities(), steps[1])
        assert torch.equal(c.grasped(), steps[2]) and not c.grasped().any()


def per_frame_episode(c: XpbdCloth, targets, release_at, end_at):
    """FlingEnv._run's per-frame loop (the reference of ``run_episode``): (final, diverged, corners)."""
    e, n_frames = targets.shape[:2]
    rows = torch.arange(e).unsqueeze(1)
    final, corners = torch.zeros(e, c.n_max, 3), torch.zeros(e, n_frames, 4, 3)
    diverged = torch.zeros(e, dtype=torch.bool)
    for f in range(n_frames):
        if bool((release_at == f).any()):
            c.set_grasped((f < release_at).unsqueeze(1).expand(-1, 2))
        if f > 0:
            c.step(targets[:, f])
        corners[:, f] = c.positions()[rows, c.corner_indices()]
        done = end_at == f
        final[done], diverged[done] = c.positions()[done], c.diverged()[done]
        c.freeze(done)
    return final, diverged, corners


def test_run_episode_equals_the_per_frame_loop_and_replays_fresh_inputs():
    # per-env release (one never) and end frames, env 1 poisoned at the start: the guard before frame
    # 1 flags it in both; then a replay of the same graph with other targets, releases and ends
    c = make_cloth(ClothCfg(), BLOCK, _lengths(3, ClothCfg()), grasp(3))
    start = c.snapshot()
    start.positions[1, 30, 0] = float("nan")
    everyone = torch.ones(3, dtype=torch.bool)
    targets = _targets(3, 20, 0.7, BLOCK.frame_dt, "cpu")
    runs = [
        (targets, torch.tensor([5, 12, 20]), torch.tensor([10, 19, 15])),
        (targets + torch.tensor([0.02, 0.0, 0.0]), torch.tensor([20, 3, 8]), torch.tensor([19, 6, 12])),
    ]
    graph = None
    for tg, release_at, end_at in runs:
        c.restore(start, everyone)
        ref = per_frame_episode(c, tg, release_at, end_at)
        assert ref[1].tolist() == [False, True, False]
        for use_graph in (False, True):
            c.restore(start, everyone)
            out = c.run_episode(tg, release_at, end_at, graph=use_graph)
            assert all(torch.equal(a, b) for a, b in zip(out, ref, strict=True)), use_graph
            assert torch.equal(c.diverged(), ref[1])  # frozen at the end frames, as the loop leaves it
        graph = graph or c._episode.graph
        assert c._episode.graph is graph  # the second inputs replayed the first capture
    with pytest.raises(ConfigError, match="end_at"):
        c.run_episode(targets, runs[0][1], torch.tensor([0, 5, 20]))


@pytest.fixture(scope="module")
def fling_runs():
    """A 2-env ci FlingEnv on the block kernel and the per-frame loop's results (forced by recording)
    for two action pairs whose release frames differ per env and between the pairs."""
    torch.set_num_threads(1)  # as the other FlingEnv tests: the env's small ops contend for cores
    ci = env_preset("ci")
    cfg = replace(ci, num_envs=2, sim=replace(ci.sim, xpbd_kernel="block"))
    env = FlingEnv(cfg, lengths=torch.tensor([0.5, 0.65], dtype=torch.float64))
    a = torch.stack([torch.zeros(55), torch.randn(55, generator=torch.Generator().manual_seed(3))])
    actions = [a, a.flip(0)]  # swapped: the same F, other targets and release frames per env
    refs = []
    for a in actions:
        env.record_every = 10_000  # only frame 0: the per-frame loop, as before run_episode
        env.step(a)
        refs.append(env.last)
        assert env.last.last_frame[0] != env.last.last_frame[1]
    env.record_every = 0
    assert refs[0].last_frame.max() == refs[1].last_frame.max()  # same F: the graph is replayed
    assert refs[0].last_frame.tolist() != refs[1].last_frame.tolist()
    return env, actions, refs


def same_episode(a, b) -> bool:
    fields = ("final_positions", "corners_path_w", "total", "coverage_height_aware", "diverged")
    return all(torch.equal(getattr(a, k), getattr(b, k)) for k in fields)


def test_fling_env_episode_call_equals_the_per_frame_loop(fling_runs):
    env, actions, refs = fling_runs
    env.cloth.use_graph = False  # the CPU default: run_episode's kernels launched frame by frame
    env.step(actions[0])
    assert same_episode(env.last, refs[0])


def test_fling_env_episode_graph_equals_the_per_frame_loop_and_replays(fling_runs):
    env, actions, refs = fling_runs
    env.cloth.use_graph = True  # a CPU graph: the path CUDA takes by default
    env.step(actions[0])
    assert same_episode(env.last, refs[0])
    graph = env.cloth._episode.graph
    env.step(actions[1])  # other targets and release frames, the same graph
    assert env.cloth._episode.graph is graph and same_episode(env.last, refs[1])


@pytest.mark.parametrize("pairs_per_particle", [8, 1])
def test_pair_search_gives_the_reference_pair_lists(pairs_per_particle):
    cfg = replace(ClothCfg(), self_contact_pairs=pairs_per_particle)  # 1: lists overflow on the fold
    lengths = torch.tensor([0.45, 0.6, 0.7])
    ref = XpbdCloth(cfg, SimCfg(), lengths, grasp(3))
    blk = BlockXpbdCloth(cfg, BLOCK, lengths, grasp(3))
    x = folded(ref)
    for c in (ref, blk):
        c.positions().copy_(x)
        c._find_pairs()
    (n_ref, lost_ref), (n_blk, lost_blk) = ref.contact_pairs(), blk.contact_pairs()
    assert torch.equal(n_ref, n_blk) and torch.equal(lost_ref, lost_blk) and int(n_ref.min()) > 0
    assert (lost_ref > 0).all() == (pairs_per_particle == 1)
    for name in ("_pair_p", "_pair_tri", "_pair_side"):
        a, b = (wp.to_torch(getattr(c, name)).view(3, ref._pair_cap, -1) for c in (ref, blk))
        for e in range(3):
            m = int(n_ref[e])
            offset = e * ref.n_max if name != "_pair_side" else 0  # the block lists hold local indices
            assert torch.equal(a[e, :m] - offset, b[e, :m])


def test_pair_colouring_is_a_partition_into_independent_sets():
    from clothfling.sim.xpbd.block.kernels import NCOL

    lengths = torch.tensor([0.45, 0.6, 0.7])
    blk = BlockXpbdCloth(ClothCfg(), BLOCK, lengths, grasp(3))
    blk.positions().copy_(folded(blk))
    blk._find_pairs()
    count = blk.contact_pairs()[0]
    cap, nc = blk._pair_cap, int(NCOL) + 1
    order = wp.to_torch(blk._pair_order).view(3, cap)
    start = wp.to_torch(blk._pair_cstart).view(3, nc)
    pp = wp.to_torch(blk._pair_p).view(3, cap)
    tri = wp.to_torch(blk._pair_tri).view(3, cap, 3)
    ncol = wp.to_torch(blk._pair_ncol)
    for e in range(3):
        m = int(count[e])
        assert sorted(order[e, :m].tolist()) == list(range(m)) and int(start[e, int(ncol[e])]) == m
        # a whole half-cloth 6 mm over the other: ~40-70 pairs a colour, the serial last one 5-9 %
        serial = int(start[e, int(NCOL)] - start[e, int(NCOL) - 1])
        assert int(ncol[e]) > 1 and serial < 0.15 * m
        for col in range(min(int(ncol[e]), int(NCOL) - 1)):
            slots = order[e, int(start[e, col]) : int(start[e, col + 1])]
            touched = torch.cat([pp[e, slots][:, None], tri[e, slots]], 1).flatten()
            assert touched.unique().numel() == touched.numel()  # no particle twice in a colour


def test_multi_lane_cpu_blocks_equal_one_lane():
    # Warp's experimental CPU blocks run 4 lanes as fibers: the lane loops, the in-order prefix sum,
    # the pair colours and the guard's reduction give the one-lane result bitwise (colours hold
    # independent sets); this caught tile-element writes, which sync the block, in divergent loops
    lengths = torch.tensor([0.5, 0.7])
    one = BlockXpbdCloth(ClothCfg(), replace(BLOCK, cpu_threads=1), lengths, grasp(2))
    old = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    try:
        four = BlockXpbdCloth(ClothCfg(), replace(BLOCK, cpu_threads=1), lengths, grasp(2), block_dim=4)
        targets = _targets(2, 8, 0.7, BLOCK.frame_dt, "cpu")
        for f in range(1, 8):
            one.step(targets[:, f])
            four.step(targets[:, f])
        for c in (one, four):  # then released on the ground, folded: self-contact pairs by colour
            state = c.snapshot()  # layers 4.5 mm apart: in reach (19 mm), not overlapping (4 mm)
            state.positions, state.grasped[:] = folded(c, 0.004, 0.0085), False
            state.velocities.zero_()
            c.restore(state, torch.ones(2, dtype=torch.bool))
        for _ in range(3):
            one.step(targets[:, 0])
            four.step(targets[:, 0])
        assert int(one.contact_pairs()[0].min()) > 0
    finally:
        wp.config.enable_cpu_blocks = old
    assert torch.equal(one.positions(), four.positions())


@pytest.mark.slow
def test_cuda_code_compiles_for_sm90():
    # NVRTC ships with warp-lang, so the CUDA build of the kernels is checked without a GPU (~25 s)
    from warp._src.context import runtime

    from clothfling.sim.xpbd.block import episode as EK
    from clothfling.sim.xpbd.block import frame as BF

    if not runtime.is_cuda_enabled:
        pytest.skip("this warp-lang build has no CUDA compiler (NVRTC)")
    with tempfile.TemporaryDirectory() as d:
        for k in (BF.frame_kernel(64), BF.pairs_kernel(64), EK.final_kernel):  # EK: one module
            wp.compile_aot_module(k.module, arch=90, module_dir=d)
        assert sum(f.endswith(".cubin") for f in os.listdir(d)) == 3


@pytest.mark.gpu
@needs_cuda
def test_cuda_block_kernel_matches_cpu_and_its_graph():
    lengths = _lengths(8, ClothCfg())
    targets = _targets(8, 31, 0.7, BLOCK.frame_dt, "cpu")
    out = {}
    for dev, bd in (("cpu", None), ("cuda", 32), ("cuda", 64), ("cuda", 128)):
        sim = replace(BLOCK, device=dev, cpu_threads=1)  # one CPU module copy to compile
        c = BlockXpbdCloth(ClothCfg(), sim, lengths, grasp(8).to(dev), block_dim=bd)
        start = c.snapshot()
        tg = targets.to(dev)
        c.run_frames(tg, release_at=20, graph=False)
        steps = c.positions().clone()
        if dev == "cuda":
            for _ in range(2):  # the CUDA graph: captured, then replayed
                c.restore(start, torch.ones(8, dtype=torch.bool, device=dev))
                c.run_frames(tg, release_at=20, graph=True)
                assert torch.equal(c.positions(), steps)
        assert not c.diverged().any()
        out[(dev, bd)] = steps.cpu()
    for key, x in out.items():  # FMA contraction and sqrt differ by device; 0.25 s of swinging
        torch.testing.assert_close(x, out[("cpu", None)], rtol=0, atol=2e-3, msg=str(key))


@pytest.mark.gpu
@needs_cuda
def test_cuda_run_episode_graph_equals_its_launches():
    # FlingEnv's episode on CUDA: the graph (captured, then replayed) against the same kernels
    # launched frame by frame, with per-env release and end frames
    dev, everyone = "cuda", torch.ones(8, dtype=torch.bool, device="cuda")
    c = BlockXpbdCloth(ClothCfg(), replace(BLOCK, device=dev), _lengths(8, ClothCfg()), grasp(8).to(dev))
    targets = _targets(8, 31, 0.7, BLOCK.frame_dt, dev)
    release_at = torch.arange(8, device=dev) + 18  # (E,) 18 .. 25
    end_at = 30 - torch.arange(8, device=dev)  # (E,) 30 .. 23: env 7 ends before its release
    start = c.snapshot()
    ref = c.run_episode(targets, release_at, end_at, graph=False)
    for _ in range(2):
        c.restore(start, everyone)
        out = c.run_episode(targets, release_at, end_at, graph=True)
        assert all(torch.equal(a, b) for a, b in zip(out, ref, strict=True))
    assert not ref[1].any()


@pytest.mark.gpu
@needs_cuda
def test_cuda_pair_search_and_guard():
    lengths = torch.tensor([0.45, 0.6, 0.7])
    ref = XpbdCloth(ClothCfg(), SimCfg(device="cuda"), lengths, grasp(3).cuda())
    blk = BlockXpbdCloth(ClothCfg(), SimCfg(device="cuda", xpbd_kernel="block"), lengths, grasp(3).cuda())
    x = folded(ref)
    for c in (ref, blk):
        c.positions().copy_(x)
        c._find_pairs()
    assert torch.equal(ref.contact_pairs()[0], blk.contact_pairs()[0])
    ref.step(grasp(3).cuda())  # the env-thread CUDA kernels too (the device check benches both)
    assert not ref.diverged().any()
    blk.positions()[1, 30, 0] = float("nan")
    blk.step(grasp(3).cuda())
    assert blk.diverged().tolist() == [False, True, False] and torch.isfinite(blk.positions()).all()
