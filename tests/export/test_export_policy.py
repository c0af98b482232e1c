"""Policy export: RSL-RL's ONNX and TorchScript files reproduce the PyTorch policy; the decode spec."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from clothfling.cli import main
from clothfling.config import DmpCfg
from clothfling.export.policy import decode_spec, export_policy, inference_policy, spec_path
from clothfling.motion.dmp import decode_action
from clothfling.presets import train_preset
from clothfling.rl.checkpoint import load_config
from clothfling.rl.train import train

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A ci run (2 PPO iterations, so the observation normaliser holds real statistics), exported."""
    root = tmp_path_factory.mktemp("policy")
    train(train_preset("ci"), root / "run", progress=False)
    files = export_policy(root / "run", root / "out" / "policy.onnx", root / "out" / "policy.pt")
    return root, files


def _observations(policy, n=100, seed=0):
    """(n, 92) observations around the normaliser's running statistics (the policy's input range)."""
    gen = torch.Generator().manual_seed(seed)
    norm = policy.obs_normalizer
    return norm.mean + norm.std * torch.randn(n, norm.mean.shape[-1], generator=gen)  # (n, 92)


def test_onnx_and_torchscript_match_the_pytorch_policy(exported):
    ort = pytest.importorskip("onnxruntime")
    root, files = exported
    assert files == [root / "out" / n for n in ("policy.onnx", "policy.decode.json", "policy.pt")]
    policy = inference_policy(root / "run")
    assert policy.obs_normalization and float(policy.obs_normalizer.count) > 0  # a normaliser to bake in
    obs = _observations(policy)  # (100, 92)
    with torch.no_grad():
        ref = policy(TensorDict({"policy": obs}, batch_size=[100])).numpy()  # (100, 55)
    session = ort.InferenceSession(str(root / "out" / "policy.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["obs"]
    assert [o.name for o in session.get_outputs()] == ["actions"]
    onnx_one = np.concatenate([session.run(None, {"obs": o[None].numpy()})[0] for o in obs])  # batch 1
    onnx_out = session.run(None, {"obs": obs[:64].numpy()})[0]  # (64, 55): the batch is dynamic
    jit = torch.jit.load(str(root / "out" / "policy.pt"))
    with torch.no_grad():
        jit_out = jit(obs).numpy()
    assert ref.shape == (100, 55) and np.abs(ref).max() > 1e-3
    assert onnx_out.shape == (64, 55)
    assert np.abs(onnx_one - ref).max() < 1e-5
    assert np.abs(onnx_out - jit_out[:64]).max() < 1e-5
    assert np.abs(jit_out - ref).max() < 1e-5
    # the normaliser is really in the files: feeding normalised inputs gives other actions
    with torch.no_grad():
        assert np.abs(jit(policy.obs_normalizer(obs)).numpy() - ref).max() > 1e-3


def test_decode_spec_rebuilds_the_dmp_decoder(exported):
    root, _ = exported
    spec = json.loads(spec_path(root / "out" / "policy.onnx").read_text())
    cfg = load_config(root / "run")
    assert spec["observation"]["dim"] == 92 and spec["action"]["dim"] == 55
    assert spec["episode"]["frame_dt_s"] == cfg.env.sim.frame_dt
    fields = {f.name: f.type for f in dataclasses.fields(DmpCfg)}
    dmp = DmpCfg(**{k: tuple(v) if isinstance(v, list) else v for k, v in spec["dmp"].items()})
    assert set(spec["dmp"]) == set(fields) and dmp == cfg.env.dmp
    a = 2.0 * torch.randn(8, 55, generator=torch.Generator().manual_seed(1))
    mine, theirs = decode_action(a, dmp), decode_action(a, cfg.env.dmp)
    for name in ("y0", "g", "w", "tau"):
        assert torch.equal(getattr(mine, name), getattr(theirs, name))


def test_decode_spec_sizes_the_oracle_observation(tmp_path):
    """An oracle run's spec says 98 dims and lays out 92:98, as ``FlingEnv`` builds it."""
    cfg = train_preset("ci")
    oracle = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, observation="oracle"))
    for c, dim in ((cfg, 92), (oracle, 98)):
        obs = decode_spec(c, tmp_path / "model.pt")["observation"]
        assert obs["dim"] == dim and max(int(k.split(":")[-1]) for k in obs["layout"]) == dim


def test_cli_export_policy_and_bad_paths(exported, tmp_path, capsys):
    root, _ = exported
    assert main(["export-policy", str(root / "run"), "--jit", str(tmp_path / "p.pt")]) == 0
    assert (tmp_path / "p.pt").is_file() and (tmp_path / "p.decode.json").is_file()
    assert main(["export-policy", str(root / "run"), "--onnx", str(tmp_path / "p.txt")]) == 2
    assert "--onnx" in capsys.readouterr().err
    assert main(["export-policy", str(root / "run")]) == 2
    assert "--onnx PATH, --jit PATH" in capsys.readouterr().err


def test_actor_only_policy_file_evaluates_bit_identically(exported, tmp_path, capsys):
    """``export-policy --pt`` ships a run as config.json + policy.pt: a seventh of the checkpoint, the
    same eval rows bit for bit, the same actor SHA-256 (so stored evals stay matched), the same exported
    ONNX policy; resuming from it is refused (no critic or optimizer)."""
    from clothfling.config import EvalCfg
    from clothfling.errors import CheckpointError
    from clothfling.eval.evaluate import evaluate
    from clothfling.rl.checkpoint import POLICY_NAME, resolve_checkpoint, trained_iterations

    root, _ = exported
    ship = tmp_path / "ship"
    ship.mkdir()
    (ship / "config.json").write_bytes((root / "run" / "config.json").read_bytes())
    assert main(["export-policy", str(root / "run"), "--pt", str(ship / POLICY_NAME)]) == 0
    ckpt = resolve_checkpoint(root / "run")[1]
    assert resolve_checkpoint(ship) == (ship, ship / POLICY_NAME)
    assert (ship / POLICY_NAME).stat().st_size < ckpt.stat().st_size / 5
    assert trained_iterations(ship) == trained_iterations(root / "run")
    ev = EvalCfg(n_cloths=2, seed=1_000_003, batch_envs=2)
    a, b = evaluate(root / "run", ev), evaluate(ship, ev)
    assert a["per_cloth"] == b["per_cloth"] and a["actor_sha256"] == b["actor_sha256"]
    assert {k for k in a if a[k] != b[k]} == {"checkpoint"}
    obs = TensorDict({"policy": _observations(inference_policy(root / "run"))}, batch_size=[100])
    with torch.no_grad():
        same = [inference_policy(d)(obs) for d in (root / "run", ship)]  # 2 x (100, 55)
    assert torch.equal(*same)
    from clothfling.rl.checkpoint import load_config
    from clothfling.rl.train import train

    with pytest.raises(CheckpointError, match="actor-only"):
        train(load_config(ship), ship, resume=True, progress=False)
    assert sorted(p.name for p in ship.iterdir()) == ["config.json", POLICY_NAME]  # nothing written
    capsys.readouterr()
