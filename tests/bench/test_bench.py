"""``clothfling bench --quick``: JSON schema and finite values (never timings)."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from clothfling.bench.host import vector_isa
from clothfling.cli import main
from clothfling.config import ConfigError
from clothfling.presets import env_preset

KEYS = (
    "device",
    "envs",
    "s_per_sim_s_per_env",
    "env_frames_per_s",
    "max_stretch_pinned",
    "final_mean_height",
)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def test_quick_bench_writes_schema(tmp_path):
    path = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--skip-vbd", "--workers", "2", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["defaults"]["sim"]["xpbd_shortcuts"] is True and data["defaults"]["cloth"]["friction"] == 0.5
    assert data["host"]["cores"] >= 1 and data["host"]["vector_isa"] in ("avx512f", "avx2", "sse2", "none")
    xpbd = data["cloth"]["backends"]["xpbd"]
    assert xpbd["device"] == "cpu" and xpbd["envs"] == 2
    for key in KEYS[2:] + ("compile_s", "flat_fraction"):
        assert _finite(xpbd[key]), key
    assert 1.0 <= xpbd["max_stretch_pinned"] < 1.5
    assert 0.0 <= xpbd["flat_fraction"] <= 1.0
    assert data["cloth"]["xpbd_big"]["envs"] == 4
    fid = data["fidelity"]["backends"]["xpbd"]
    for motion in fid["motions"].values():
        for key in ("coverage", "coverage_projected", "flipped_fraction", "overlap_ratio"):
            assert all(_finite(v) for v in motion[key]), key
    assert 0.0 <= fid["difficulty"]["mean_coverage"] <= 1.05
    assert fid["workers"] == 2 and len(fid["motions"]) == 2  # split over two processes, merged back
    for motion in fid["motions"].values():
        assert len(motion["ensemble"]["coverage_mean"]) == len(data["fidelity"]["lengths"])
    assert data["fidelity"]["xpbd_refined"]["sim"] == {"iterations": 8}
    assert data["fidelity"]["refinement"]["max_ensemble_gap_points"] >= 0.0
    landing = data["landing"]["runs"]
    assert set(landing) == {"xpbd_16x1", "xpbd_64x1", "xpbd_16x4"}  # --skip-vbd drops the VBD runs
    for run in landing.values():
        assert run["samples"][-1]["t_after_release"] == pytest.approx(0.25)
        assert all(_finite(v) for v in run["samples"][-1].values())
    conv = data["convergence"]
    assert conv["reference"] == "16x2" and set(conv["runs"]) == {"16x1", "16x2"}  # quick: 2 runs
    assert conv["runs"]["16x2"]["gap_to_reference"]["max_ensemble_gap_points"] == 0.0
    diff = data["difficulty"]
    # quick: 1 generation, 2 x 2 candidates; 2 winners on 1 held-out length and 4 near the suite length
    assert diff["episodes"] == 1 * 2 * 2 * 1 + 2 * (1 + 4)
    near, means = diff["near_suite"], [sum(c) / len(c) for c in diff["held_out"]["coverage"]]
    pick = means.index(max(means))  # the fixed motion: best held-out mean of the objective (coverage)
    assert near["fixed_reward"] == pytest.approx(sum(near["reward"][pick][0]) / 4)
    assert near["length_aware_reward"] == pytest.approx(sum(near["reward"][1][0]) / 4)
    assert len(diff["search_best"]) == 2 and len(diff["held_out"]["coverage"]) == 2
    held = diff["held_out"]
    assert all(0.0 <= v <= 1.05 for v in held["coverage"][0] + held["coverage"][1] + held["length_aware"])
    assert diff["objective"] == "coverage"
    assert diff["best_fixed_mean"] == pytest.approx(max(sum(c) / len(c) for c in held["coverage"]))
    rew = held["reward"][pick]
    assert diff["best_fixed_reward_mean"] == pytest.approx(sum(rew) / len(rew))
    assert diff["best_fixed"].keys() == {"start_x", "start_z", "goal_x", "goal_z", "tau", "weight_blocks_raw"}
    assert not list(tmp_path.glob("*.tmp"))  # the atomic write leaves no temporary file


def test_bench_rejects_unknown_section():
    from clothfling.bench import BenchOpts

    with pytest.raises(ConfigError, match="bench.sections"):
        BenchOpts(sections=("nope",))
    with pytest.raises(ConfigError, match="bench.envs"):
        BenchOpts(envs=0)
    with pytest.raises(ConfigError, match="bench.difficulty_objective"):
        BenchOpts(difficulty_objective="spread")
    with pytest.raises(ConfigError, match="bench.frontier_population"):
        BenchOpts(frontier_population=2)
    with pytest.raises(ConfigError, match="bench.frontier_generations"):
        BenchOpts(frontier_generations=0)


def _motion(cov: list[float], std: float = 0.0) -> dict:
    ens = {"coverage_mean": cov, "coverage_projected_mean": cov, "coverage_std": [std] * len(cov)}
    return {"coverage": cov, "ensemble": ens}


def test_cem_update_finds_a_quadratic_optimum():
    from clothfling.bench.difficulty import cem_update

    gen = torch.Generator().manual_seed(0)
    c = torch.tensor([0.7, -1.2, 0.3, 2.0, -0.4], dtype=torch.float64)
    mean, std = torch.zeros(5, dtype=torch.float64), torch.ones(5, dtype=torch.float64)
    for _ in range(15):
        x = mean + std * torch.randn(24, 5, generator=gen, dtype=torch.float64)
        mean, std = cem_update(x, -((x - c) ** 2).sum(1), 6)
    assert float((mean - c).abs().max()) < 0.05
    assert float(std.min()) >= 0.05  # the floor keeps the search alive


def test_search_basis_sets_start_goal_tau_and_weight_blocks():
    from clothfling.bench.difficulty import SEARCHED, search_basis
    from clothfling.config import DmpCfg
    from clothfling.motion.dmp import decode_action

    cfg = DmpCfg()
    straight = search_basis(0, cfg.n_weights)
    raw = torch.tensor([[0.3, -0.2, 1.0, 0.5, -1.0]], dtype=torch.float64)
    want = torch.zeros(1, 55, dtype=torch.float64)
    want[0, list(SEARCHED)] = raw[0]
    assert torch.equal(raw @ straight, want)
    blocks = search_basis(2, cfg.n_weights)  # kernels 0-12 and 13-24
    assert blocks.shape == (9, 55)
    p = decode_action(torch.tensor([[0.0] * 5 + [1.0, 0.0, 0.0, -0.5]], dtype=torch.float64) @ blocks, cfg)
    w = p.w[0]  # (2, M): x then z
    scale = cfg.weight_scale
    assert torch.allclose(w[0, :13], torch.full((13,), scale * math.tanh(1.0), dtype=torch.float64))
    assert torch.all(w[0, 13:] == 0.0) and torch.all(w[1, :13] == 0.0)
    assert torch.allclose(w[1, 13:], torch.full((12,), scale * math.tanh(-0.5), dtype=torch.float64))


def test_near_suite_lengths_step_inward_and_stay_in_range():
    from clothfling.bench.difficulty import NEAR, near_lengths

    got = near_lengths(torch.tensor([0.45, 0.575, 0.70], dtype=torch.float64), (0.45, 0.70)).reshape(3, -1)
    steps = torch.tensor(NEAR, dtype=torch.float64)
    assert torch.allclose(got[0], 0.45 + steps) and torch.allclose(got[2], 0.70 - steps)
    assert torch.allclose(got[1], 0.575 - steps)  # the middle itself steps down
    assert bool(((got >= 0.45) & (got <= 0.70)).all())


def test_difficulty_and_gaps_on_hand_made_results():
    from clothfling.bench.fidelity import difficulty, gaps

    # a: good on long cloths, b: good on short ones; a length-aware choice gets 1.0 everywhere
    x = {"a": _motion([0.5, 1.0, 1.0]), "b": _motion([1.0, 0.6, 0.4])}
    d = difficulty(x)
    assert d["best_motion"] == "a"
    assert d["mean_coverage"] == pytest.approx(2.5 / 3) and d["spread"] == pytest.approx(0.5)
    assert d["length_aware_mean"] == pytest.approx(1.0)
    v = {"a": _motion([0.4, 1.0, 0.9], std=0.06), "b": _motion([1.0, 0.6, 0.7])}
    g = gaps(x, v, members=5)
    assert g["max_coverage_gap_points"] == pytest.approx(30.0)
    assert g["max_ensemble_gap_points"] == pytest.approx(30.0)
    assert g["motion_mean_gap_points"]["a"] == pytest.approx(20.0 / 3)
    assert g["motion_mean_gap_points"]["b"] == pytest.approx(-10.0)
    # 3 lengths, each ensemble mean +- 6 / sqrt(4) points on one side only: sqrt(3 * 9) / 3
    assert g["motion_mean_gap_se_points"]["a"] == pytest.approx(3.0**0.5)
    assert g["motion_mean_gap_se_points"]["b"] == 0.0
    assert gaps(x, v, members=1)["motion_mean_gap_se_points"]["a"] is None


def test_per_motion_splits_nominal_and_ensemble():
    from clothfling.bench.fidelity import per_motion

    cov = torch.tensor([0.1, 0.2, 0.3, 0.5, 0.9, 0.7])  # motions m0, m1 x scales (0.9, 1.0, 1.1) x 1 length
    out = per_motion({"coverage": cov}, ["m0", "m1"], (0.9, 1.0, 1.1))
    assert out["m0"]["coverage"] == pytest.approx([0.2]) and out["m1"]["coverage"] == pytest.approx([0.9])
    assert out["m1"]["ensemble"]["coverage_mean"] == pytest.approx([0.7])
    assert out["m0"]["ensemble"]["coverage_std"] == pytest.approx([(2 / 300) ** 0.5])


def test_bench_options_name_the_field():
    from clothfling.bench import BenchOpts

    with pytest.raises(ConfigError, match="bench.motions"):
        BenchOpts(motions=("nope",))
    with pytest.raises(ConfigError, match="bench.time_scales"):
        BenchOpts(time_scales=(0.9,))
    with pytest.raises(ConfigError, match="bench.vbd_iterations"):
        BenchOpts(vbd_iterations=0)


def test_vbd_reference_reuses_matching_results_and_names_a_mismatch(tmp_path):
    from clothfling.bench.fidelity import REFERENCE_KEYS, reference_backend

    plan = {"lengths": [0.45], "time_scales": [1.0], "settle_s": 0.5, "vbd_material": "springs"}
    plan |= {"vbd_iterations": 15, "vbd_substeps": 8, "vbd_contact_ke": 1.0e3}
    assert set(plan) == set(REFERENCE_KEYS)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"fidelity": plan | {"backends": {"vbd": {"motions": {"m0": _motion([0.4])}}}}}))
    legacy = {k: v for k, v in plan.items() if k not in ("vbd_substeps", "vbd_contact_ke")}  # before them
    b.write_text(json.dumps(legacy | {"backends": {"vbd": {"motions": {"m1": _motion([0.9])}}}}))
    ref = reference_backend((str(a), str(b)), plan, ["m1", "m0"])
    assert list(ref["motions"]) == ["m1", "m0"] and ref["difficulty"]["best_motion"] == "m1"
    with pytest.raises(ConfigError, match="motions \\['m2'\\]"):
        reference_backend((str(a),), plan, ["m0", "m2"])
    with pytest.raises(ConfigError, match="vbd_iterations = 15"):
        reference_backend((str(a),), plan | {"vbd_iterations": 5}, ["m0"])


def test_frontier_envelope_is_the_best_usable_coverage_at_or_beyond_each_corner_x():
    from clothfling.bench.frontier import envelope, pareto

    cov = torch.tensor([0.9, 1.0, 0.7, 0.95, 0.5], dtype=torch.float64)
    cx = torch.tensor([0.35, 0.42, 0.61, 0.7, 0.9], dtype=torch.float64)
    usable = torch.tensor([1, 1, 1, 0, 1])  # episode 3 broke the safety band
    bins = torch.tensor([0.3, 0.4, 0.5, 0.65, 0.95], dtype=torch.float64)
    best, idx = envelope(cov, cx, usable, bins)
    assert idx.tolist() == [1, 1, 2, 4, -1]
    assert best[:4].tolist() == [1.0, 1.0, 0.7, 0.5] and best[4] == -torch.inf
    front = pareto(cov, cx, usable)  # the exact envelope: episode 0 is beaten by 1 on both counts
    assert front == [1, 2, 4]
    for b, v in zip(bins.tolist(), best.tolist(), strict=True):  # it gives envelope's value at every bin
        assert max((cov[i].item() for i in front if cx[i] >= b), default=-torch.inf) == v


def test_quick_frontier_writes_a_monotone_envelope_and_a_plot(tmp_path):
    path = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--sections", "frontier", "--json", str(path)]) == 0
    fr = json.loads(path.read_text())["frontier"]
    assert fr["limits"] == "time-scale" and fr["generations"] == 1 and fr["population"] == 2
    per = fr["lengths"][0]
    # 2 corner-x targets and the fling search x 2 members, 4 re-runs per winner
    assert fr["episodes"] == 3 * 2 + 4 * len(per["winners"])
    assert fr["preset"] == "fling" and fr["dmp_x_range"] == [-0.20, 0.55]
    assert 0 <= per["fling_episodes"] <= per["usable_episodes"] <= 6
    for key in ("search", "rescored", "fling_search", "fling_rescored"):
        vals = [v for v in per[key] if v is not None]
        assert all(0.0 <= v <= 1.2 for v in vals)
        assert vals == sorted(vals, reverse=True)  # an upper envelope only falls as corner-x grows
    assert per["pareto"] and all(0.0 <= c <= 1.2 for _, c in per["pareto"])
    assert len(per["points"]) == per["usable_episodes"]  # every usable search episode, for the plot
    assert sum(p[2] for p in per["points"]) == per["fling_episodes"]
    assert "policy" not in per  # only a search started at a trained policy re-scores its action
    assert (tmp_path / "bench.frontier.png").stat().st_size > 0


def test_speed_ceiling_is_feasible_and_beats_every_sampled_joint_motion():
    from clothfling.bench.ceiling import forward_speed_ceiling
    from clothfling.config import RobotCfg
    from clothfling.robot import dual_arm, panda

    cfg = RobotCfg(dtype="float64")
    scene = dual_arm.make_scene(cfg)
    q = dual_arm.start_posture(torch.tensor([[0.2, 0.5]], dtype=torch.float64), cfg, scene)
    jac = dual_arm.arm_poses(q, scene)[1][0].numpy()  # (2, 6, 7)
    qd_max = panda.limits().qd_max.numpy()
    v, qd = forward_speed_ceiling(jac, qd_max, level=True)
    for arm in range(2):  # the LP's joint velocities move both tools forward at v, nothing else
        np.testing.assert_allclose(jac[arm] @ qd[7 * arm : 7 * arm + 7], [v, 0, 0, 0, 0, 0], atol=1e-7)
    assert np.all(np.abs(qd) <= np.tile(qd_max, 2) + 1e-9)
    # Independent: any joint motion with the same task velocity direction, scaled into the limits
    rng = np.random.default_rng(0)
    sampled = np.full(2000, np.inf)
    for arm in range(2):
        j = jac[arm]
        base = np.linalg.pinv(j) @ np.array([1.0, 0, 0, 0, 0, 0])  # (7,) per unit forward speed
        null = np.linalg.svd(j)[2][6:].T  # (7, 1)
        dirs = base[None] + rng.normal(0, 3, (2000, 1)) @ null.T  # (2000, 7)
        sampled = np.minimum(sampled, (qd_max[None] / np.abs(dirs)).min(1))
    assert sampled.max() <= v + 1e-9
    assert sampled.max() > 0.95 * v  # the sampled 1-D null space gets close to the optimum


@pytest.mark.parametrize("method", ["cem", "cmaes"])
def test_a_killed_frontier_resumes_from_its_saved_generations(tmp_path, method):
    from clothfling.bench.frontier import _search
    from clothfling.task.env import FlingEnv

    lengths = torch.tensor([0.5, 0.5, 0.6, 0.6], dtype=torch.float64)  # 2 lengths x 2 members
    env = FlingEnv(replace(env_preset("ci"), num_envs=4), lengths=lengths)
    basis = torch.eye(55, dtype=torch.float64)[:3]  # (3, 55): start x, start z, goal x
    head = (env, basis, 2)  # env, basis, n_l; then generations
    rest = (2, torch.tensor([0.5]), torch.tensor([0.0]), torch.zeros(4, 55), 1.5, method, 3)
    whole = _search(*head, 2, *rest)
    state = tmp_path / "state.pt"
    _search(*head, 1, *rest, state)  # "killed" after generation 1
    resumed = _search(*head, 2, *rest, state)
    assert torch.equal(resumed[0], whole[0])  # the same samples: the search replayed to where it was
    assert torch.equal(resumed[1], whole[1])
    with pytest.raises(ConfigError, match="frontier_state.*another search"):
        _search(*head, 2, 2, torch.tensor([0.7]), *rest[2:], state)
    other_seed = _search(*head, 1, *rest[:-1], 4)
    assert not torch.equal(other_seed[0][0], whole[0][0])


def test_cmaes_and_cem_find_a_quadratic_optimum():
    from clothfling.bench.search import make_search

    c = torch.tensor([0.7, -1.2, 0.3], dtype=torch.float64)
    for method in ("cem", "cmaes"):
        search = make_search(method, 2, 3, 16, 1.0, 0)  # two searches, the second after -c
        for _ in range(40):
            x = search.ask()  # (2, 16, 3)
            target = torch.stack([c, -c]).unsqueeze(1)
            search.tell(x, -((x - target) ** 2).sum(-1))
        best = search.ask().mean(1)
        assert torch.allclose(best, torch.stack([c, -c]), atol=0.05), method


def test_the_fling_search_climbs_the_margin_then_coverage():
    from clothfling.bench.frontier import _objective

    # coverage, corner_x, usable, fling, peak, margin: a near miss, a far miss, two flings
    ep = torch.tensor(
        [
            [0.9, 0.6, 1, 0, 1.0, -0.05],
            [0.9, 0.6, 1, 0, 1.0, -0.30],
            [0.5, 0.6, 1, 1, 1.0, 0.01],
            [0.8, 0.6, 1, 1, 1.0, 0.01],
        ],
        dtype=torch.float64,
    )
    fling = _objective(ep, torch.zeros(4, dtype=torch.float64), torch.ones(4, dtype=torch.float64))
    assert fling[3] > fling[2] > fling[0] > fling[1]
    # a fling search aimed at 0.7 m (bonus 1 + SHORTFALL x 0.7): a flagged episode at corner-x 0 still
    # beats an unflagged one that reaches the target
    from clothfling.bench.frontier import FLING_BONUS, SHORTFALL

    far = torch.tensor([[1.0, 0.7, 1, 0, 1.0, -0.01], [0.0, 0.0, 1, 1, 1.0, 0.0]], dtype=torch.float64)
    aimed = _objective(
        far,
        torch.full((2,), 0.7, dtype=torch.float64),
        torch.full((2,), FLING_BONUS + SHORTFALL * 0.7, dtype=torch.float64),
    )
    assert aimed[1] > aimed[0]
    plain = _objective(ep, torch.zeros(4, dtype=torch.float64), torch.zeros(4, dtype=torch.float64))
    assert torch.equal(plain, ep[:, 0])  # no bonus: coverage alone (target 0 is always met)


def test_vector_isa_names_the_widest_enabled_extension():
    assert vector_isa("+sse2,+avx2,-avx512f,+fma") == "avx2"
    assert vector_isa("+avx2,+avx512f") == "avx512f"
    assert vector_isa("-avx2,+sse2") == "sse2"
    assert vector_isa("-sse2") == "none"
