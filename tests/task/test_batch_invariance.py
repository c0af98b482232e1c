"""An env's episode never depends on its batch (DESIGN.md convention 11; issue 32 item 1).

The same cloths (lengths, materials) and actions run alone, in a shuffled batch of 3 and in one batch
of 8 must give bitwise the same observation and every ``env.last`` field, on each CPU path of the
XPBD backend; and evaluation gives the same per-cloth rows whatever its ``batch_envs``.
"""

from dataclasses import replace

import pytest
import torch

from clothfling.config import MATERIAL_FIELDS
from clothfling.presets import env_preset, train_preset
from clothfling.sim.materials import EnvMaterials, draw_materials
from clothfling.task.env import FlingEnv

N = 8
PATHS = {
    "numba": {"cpu_impl": "numba"},
    "warp": {"cpu_impl": "warp"},
    "block": {"xpbd_kernel": "block"},
}


def _cloths(cfg, n: int = N):
    """n lengths [m], materials and (n, 55) actions from one seed: actions large enough that most
    placements are time-scaled by different amounts (so batch-wide padding shows)."""
    g = torch.Generator().manual_seed(11)
    lengths = cfg.cloth.length_min + (cfg.cloth.length_max - cfg.cloth.length_min) * torch.rand(
        n, generator=g, dtype=torch.float64
    )
    if cfg.material.mode == "random":
        mats = draw_materials(cfg.material.ranges, n, g)
    else:
        mats = EnvMaterials.fixed(cfg.cloth, n)
    return lengths, mats, 0.8 * torch.randn(n, 55, generator=g)


def _episodes(cfg, lengths, mats, actions, idx: list[int]) -> list[dict]:
    """Observation and ``of_env`` fields of envs ``idx`` run as one batch, in that order."""
    env = FlingEnv(
        replace(cfg, num_envs=len(idx), probe_mode="once"),
        lengths=lengths[idx],
        materials=EnvMaterials(**{k: getattr(mats, k)[idx] for k in MATERIAL_FIELDS}),
    )
    obs = env.get_observations()["policy"].clone()
    env.step(actions[idx])
    return [{"obs": obs[j], **env.last.of_env(j)} for j in range(len(idx))]


def _assert_same(a: dict, b: dict, what: str) -> None:
    assert a.keys() == b.keys()
    bad = [k for k in a if not torch.equal(a[k], b[k])]
    assert not bad, f"{what}: fields differ bitwise: {bad}"


@pytest.mark.parametrize("path", sorted(PATHS))
def test_env_alone_shuffled_and_batched_are_bitwise_equal(path):
    torch.set_num_threads(2)
    cfg = env_preset("ci")
    cfg = replace(cfg, sim=replace(cfg.sim, **PATHS[path]))
    cloths = _cloths(cfg)
    full = _episodes(cfg, *cloths, list(range(N)))
    assert len({float(r["time_scale"]) for r in full}) > 2, "the actions must time-scale differently"
    for i in (0, 5):
        _assert_same(_episodes(cfg, *cloths, [i])[0], full[i], f"{path}: env {i} alone")
    for j, i in enumerate(order := [6, 1, 3]):
        _assert_same(_episodes(cfg, *cloths, order)[j], full[i], f"{path}: env {i} at {j} of {order}")


def test_random_materials_do_not_leak_between_envs():
    """Per-env materials (towel to silk) in one batch: the XPBD shortcuts come from the config's span,
    so a heavy neighbour cannot switch them off for a light cloth."""
    cfg = replace(env_preset("ci"), material=replace(env_preset("variety").material))
    cloths = _cloths(cfg)
    full = _episodes(cfg, *cloths, list(range(N)))
    for i in (2, 7):
        _assert_same(_episodes(cfg, *cloths, [i])[0], full[i], f"random materials: env {i} alone")


def test_eval_rows_do_not_depend_on_batch_envs():
    from clothfling.eval.evaluate import rollout_cloths

    cfg = train_preset("ci")
    lengths = _cloths(cfg.env, 5)[0]
    five = rollout_cloths(cfg, lengths, None, batch_envs=5)
    two = rollout_cloths(cfg, lengths, None, batch_envs=2)
    assert five == two


def test_the_invariant_angle_and_sigmoid_agree_with_torch_and_with_themselves():
    """``so3._angle`` and ``dmp._sigmoid`` replace torch's atan2 and sigmoid, whose CPU vector loop and
    scalar tail round differently: the same values to rounding, and each element alone equals itself
    in any batch."""
    from clothfling.motion.dmp import _sigmoid
    from clothfling.robot.so3 import _angle

    g = torch.Generator().manual_seed(3)
    s, c = (
        torch.rand(997, generator=g, dtype=torch.float64) * 2,
        torch.randn(997, generator=g, dtype=torch.float64),
    )
    assert float((_angle(s, c) - torch.atan2(s, c)).abs().max()) < 1e-15
    x = torch.randn(997, generator=g) * 6
    assert float((_sigmoid(x) - torch.sigmoid(x)).abs().max()) < 2e-7
    for fn, args in ((_angle, (s.float(), c.float())), (_sigmoid, (x,))):
        whole = fn(*args)
        alone = torch.cat([fn(*(a[i : i + 1] for a in args)) for i in range(len(whole))])
        assert torch.equal(whole, alone)
