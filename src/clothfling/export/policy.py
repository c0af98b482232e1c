"""Policy export: ONNX and TorchScript of RSL-RL's export models, plus the decode spec as JSON.

The exported networks are RSL-RL's ``_OnnxMLPModel`` / ``_TorchMLPModel``: the observation normaliser
(``EmpiricalNormalization``, running mean and std frozen at export) followed by the actor MLP and the
Gaussian's deterministic output (its mean). Input: the raw observation (``obs``, float32, any batch:
the ONNX graph's first dimension is dynamic, ``batch``): 92 dims, 98 where the run's
``EnvCfg.observation`` is "oracle" (the spec gives the run's size and layout); output: the raw,
unbounded 55-D action (``actions``). Turning an action into a motion needs
``motion.dmp.decode_action`` and the DMP constants, which the decode spec beside each file holds
(``<file stem>.decode.json``), so a robot computer needs no clothfling config.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

from clothfling.atomic import atomic_write_bytes, atomic_write_text, remove_temporaries, temporary_folder
from clothfling.config import ConfigError, TrainCfg, ablation_of
from clothfling.motion.dmp import action_dim
from clothfling.rl.checkpoint import (
    load_checkpoint,
    load_config,
    load_weights,
    resolve_checkpoint,
    save_policy,
)
from clothfling.task.observations import OBS_DIM, ORACLE_LAYOUT, obs_dim

SPEC_VERSION = 1


def decode_spec(cfg: TrainCfg, checkpoint: Path) -> dict:
    """Everything a robot computer needs to turn the raw action into the placement trajectory."""
    dmp = cfg.env.dmp
    layout = {
        "0:14": "joint positions at the episode start, arm 1 then arm 2 [rad]",
        "14:28": "joint velocities at the episode start, arm 1 then arm 2 [rad/s]",
        "28:44": "absolute-frame (x, z) at the 8 probing samples, sample-major [m] world",
        "44:92": "free corners 2 and 3 (x, y, z) at the 8 probing samples, sample-major [m] world",
    }
    dim = obs_dim(cfg.env.observation)
    if dim > OBS_DIM:
        layout[f"{OBS_DIM}:{dim}"] = f"oracle: {ORACLE_LAYOUT}"
    return {
        "spec_version": SPEC_VERSION,
        "checkpoint": str(checkpoint),
        "method": ablation_of(cfg.env),
        "observation": {
            "name": "obs",
            "dim": dim,
            "dtype": "float32",
            "layout": layout,
            "normalisation": "baked into the exported network (RSL-RL EmpiricalNormalization)",
        },
        "action": {
            "name": "actions",
            "dim": action_dim(dmp),
            "layout": {
                "0:2": "y0 (x, z) raw",
                "2:4": "g (x, z) raw",
                f"4:{4 + 2 * dmp.n_weights}": "weights interleaved per kernel (w_1x, w_1z, w_2x, ...) raw",
                str(4 + 2 * dmp.n_weights): "tau raw",
            },
            "decode": {
                "y0, g": "lo + (hi - lo) * sigmoid(raw + logit((zero - lo) / (hi - lo))) in x_range, z_range "
                "with zero = y0_zero, g_zero",
                "w": "weight_scale * tanh(raw), paper scaling: the forcing term is (g - y0) f(x)",
                "tau": "tau_lo + (tau_hi - tau_lo) * sigmoid(raw) in tau_range [s]",
            },
        },
        "dmp": dataclasses.asdict(dmp),
        "episode": {
            "frame_dt_s": cfg.env.sim.frame_dt,
            "episode_s": cfg.env.episode_s,
            "start_xz_m": list(cfg.env.robot.home_xz),
            "grip_separation_m": cfg.env.robot.grip_separation,
        },
        "decoder": "clothfling.motion.dmp.decode_action(a, DmpCfg(**spec['dmp'])) and placement_trajectory",
    }


def _runner(cfg: TrainCfg, checkpoint: Path):
    """An RSL-RL runner holding the checkpoint's actor (built on a one-cloth FlingEnv for its shapes)."""
    from clothfling.rl.train import make_runner
    from clothfling.task.env import FlingEnv

    env = FlingEnv(dataclasses.replace(cfg.env, num_envs=1, probe_mode="once"))
    runner = make_runner(env, cfg.ppo)
    data = load_checkpoint(checkpoint, str(env.device), expect=cfg, actor_only=True)
    load_weights(runner.alg, data, checkpoint, actor_only=True)
    return runner


def spec_path(path: Path) -> Path:
    """Where the decode spec of an exported file goes: ``<stem>.decode.json`` beside it."""
    return path.with_name(f"{path.stem}.decode.json")


def _onnx_bytes(path: Path) -> bytes:
    """One self-contained ONNX file: torch's exporter stores the weights in a ``.data`` file beside it."""
    import onnx

    return onnx.load(str(path)).SerializeToString()  # loads the external data into the model


def _export_onnx(runner, folder: str, filename: str) -> None:
    """RSL-RL's ONNX model of the policy (``as_onnx``), exported as its runner does but with a dynamic
    batch dimension: its ``export_policy_to_onnx`` traces at batch 1, and a robot or a batched
    evaluator should not need one session call per observation."""
    import torch

    model = runner.alg.get_policy().as_onnx(verbose=False)
    model.to("cpu").eval()
    batch = torch.export.Dim("batch")
    torch.onnx.export(
        model,
        model.get_dummy_inputs(),
        str(Path(folder) / filename),
        export_params=True,
        opset_version=18,
        verbose=False,
        input_names=model.input_names,
        output_names=model.output_names,
        dynamic_shapes=tuple({0: batch} for _ in model.input_names),
    )


def _write_via(export, path: Path, onnx_file: bool) -> None:
    """Run an RSL-RL exporter (which writes in place) into a temporary folder, then write atomically."""
    with temporary_folder(path) as tmp:
        export(tmp, path.name)
        made = Path(tmp) / path.name
        atomic_write_bytes(path, _onnx_bytes(made) if onnx_file else made.read_bytes())


def export_policy(target: Path, onnx: Path | None, jit: Path | None, pt: Path | None = None) -> list[Path]:
    """Export a run folder's latest (or the given) checkpoint; returns the files written.

    ``pt``: the actor-only ``policy.pt`` (``rl.checkpoint.policy_record``) that eval, export and play
    read like the checkpoint it came from; ``onnx`` and ``jit`` go through RSL-RL's exporters."""
    if onnx is None and jit is None and pt is None:
        raise ConfigError("export-policy needs --onnx PATH, --jit PATH, --pt PATH or several")
    run_dir, checkpoint = resolve_checkpoint(target)
    cfg = load_config(run_dir)
    for path in (p for p in (pt, onnx, jit) if p is not None):  # what a killed export of them left
        remove_temporaries(path.parent, names=(path.name, spec_path(path).name))
    written: list[Path] = []  # a shared spec path (same stem and folder) is listed once
    if pt is not None:
        pt.parent.mkdir(parents=True, exist_ok=True)
        written.append(save_policy(checkpoint, pt, expect=cfg))
    if onnx is None and jit is None:
        return written
    runner = _runner(cfg, checkpoint)
    spec = json.dumps(decode_spec(cfg, checkpoint), indent=2, allow_nan=False)
    onnx_export = functools.partial(_export_onnx, runner)
    for path, export in ((onnx, onnx_export), (jit, runner.export_policy_to_jit)):
        if path is None:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_via(export, path, onnx_file=path is onnx)
        atomic_write_text(spec_path(path), spec)
        written += [p for p in (path, spec_path(path)) if p not in written]
    return written


def inference_policy(target: Path):
    """The PyTorch deterministic policy (TensorDict -> (E, 55)) that the exported files reproduce."""
    run_dir, checkpoint = resolve_checkpoint(target)
    return _runner(load_config(run_dir), checkpoint).get_inference_policy("cpu")


__all__ = ["decode_spec", "export_policy", "inference_policy", "spec_path"]
