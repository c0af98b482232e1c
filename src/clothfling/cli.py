"""The one ``clothfling`` command. Each subcommand is a small function; heavy imports stay inside."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated, Literal

import tyro

from clothfling import _cli_errors as errs
from clothfling.config import ConfigError, EvalCfg, check_range
from clothfling.rl.checkpoint import CheckpointError

PresetName = Literal["ci", "quick", "paper"]
MethodName = Literal["full", "static-start", "single-length"]


def _resolved(
    preset: str,
    method: str,
    *,
    device: str | None = None,
    envs: int | None = None,
    iterations: int | None = None,
    seed: int | None = None,
):
    """The preset's TrainCfg with CLI overrides applied (each override re-validated by the dataclasses)."""
    from clothfling.presets import train_preset

    cfg = train_preset(preset, method)
    env = cfg.env
    if device is not None:
        env = dataclasses.replace(env, sim=dataclasses.replace(env.sim, device=device))
    if envs is not None:
        env = dataclasses.replace(env, num_envs=envs)
    if seed is not None:
        env = dataclasses.replace(env, seed=seed)
    cfg = dataclasses.replace(cfg, env=env)
    if iterations is not None:
        cfg = dataclasses.replace(cfg, iterations=iterations)
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=seed)
    _setup_torch(cfg.env.sim.device)
    return cfg


def _setup_torch(device: str) -> None:
    """One torch thread on the CPU: the cloth kernels own the cores; torch small ops lose to contention."""
    import torch

    if device == "cpu":
        torch.set_num_threads(1)


def config(preset: PresetName = "quick", method: MethodName = "full") -> None:
    """Print the resolved training config of a preset as JSON."""
    from clothfling.presets import train_preset

    print(json.dumps(dataclasses.asdict(train_preset(preset, method)), indent=2))


def train(
    preset: PresetName = "quick",
    method: MethodName = "full",
    out: Path | None = None,
    seed: int = 0,
    device: str = "cpu",
    envs: int | None = None,
    iterations: int | None = None,
    resume: Path | None = None,
    no_progress: bool = False,
) -> None:
    """Train PPO on FlingEnv. Writes checkpoints, config.json, metrics.csv and TensorBoard to --out.

    --resume RUN_DIR continues a killed run from its last checkpoint with its saved config (an existing
    --out is never overwritten). Default --out: runs/<preset>-<method>-s<seed>.
    """
    from clothfling.rl.train import train as run_train

    if resume is not None:
        _setup_torch(device)
        from clothfling.rl.checkpoint import load_config

        cfg, out = load_config(resume), resume
        if iterations is not None:
            cfg = dataclasses.replace(cfg, iterations=iterations)
    else:
        cfg = _resolved(preset, method, device=device, envs=envs, iterations=iterations, seed=seed)
        out = out or Path("runs") / f"{preset}-{method}-s{seed}"
    last = run_train(cfg, out, resume=resume is not None, progress=not no_progress)
    print(f"clothfling: trained {cfg.iterations} iterations; last checkpoint {last}")


def evaluate(
    target: Annotated[Path, tyro.conf.Positional],
    cloths: int = 500,
    seed: int = 1_000_003,
    json: Path | None = None,
    batch_envs: int = 100,
    untrained: bool = False,
) -> None:
    """Evaluate a run folder (its latest checkpoint) or a checkpoint file on unseen cloths.

    Writes Tables I and II as JSON (--json, default <run>/eval.json) and Markdown beside it.
    --untrained evaluates the run's freshly initialised policy instead (the learning baseline).
    """
    from clothfling.eval.evaluate import evaluate as run_eval
    from clothfling.eval.evaluate import write_results

    ev = EvalCfg(n_cloths=cloths, seed=seed, batch_envs=batch_envs)
    run_dir = target if target.is_dir() else target.parent
    path = json or run_dir / ("eval_untrained.json" if untrained else "eval.json")
    errs.check_output(path, "--json", (".json",))
    _setup_torch("cpu")
    result = run_eval(target, ev, untrained=untrained)
    write_results(result, path)
    cov = result["coverage"]["height_aware"]
    print(
        f"clothfling: {result['n_cloths']} cloths, height-aware coverage {cov['mean'] * 100:.2f} "
        f"± {cov['std'] * 100:.2f} %, {cov['frac_above_80'] * 100:.1f} % above 80 %; wrote {path}"
    )


def bench(
    json: str | None = None,
    device: str = "cpu",
    envs: int = 8,
    big_envs: int = 64,
    skip_vbd: bool = False,
    vbd_material: Literal["springs", "neo-hookean"] = "springs",
    vbd_iterations: int = 5,
    vbd_substeps: int = 8,
    vbd_contact_ke: float = 1.0e4,
    motions: tuple[str, ...] = (),
    time_scales: tuple[float, ...] | None = None,
    vbd_reference: tuple[str, ...] = (),
    workers: int = 1,
    difficulty_objective: Literal["coverage", "reward"] = "coverage",
    difficulty_weight_blocks: int = 0,
    frontier_weight_blocks: int = 4,
    quick: bool = False,
    sections: tuple[str, ...] = (
        "cloth",
        "features",
        "motion",
        "env",
        "difficulty",
        "landing",
        "fidelity",
        "convergence",
    ),
) -> None:
    """Benchmark the cloth backends side by side (xpbd vs Newton VBD) and the scripted motion suite.

    Writes JSON to ``--json PATH`` (atomically) and prints a summary. ``--quick`` is a smoke run.
    ``--vbd-reference F.json ...`` reuses the VBD side of earlier fidelity runs instead of rerunning it.
    """
    from clothfling.bench import BenchOpts, run

    _setup_torch(device)
    scales = {} if time_scales is None else {"time_scales": time_scales}  # default: TIME_SCALES
    opts = BenchOpts(
        device=device,
        envs=envs,
        big_envs=big_envs,
        skip_vbd=skip_vbd,
        vbd_material=vbd_material,
        vbd_iterations=vbd_iterations,
        vbd_substeps=vbd_substeps,
        vbd_contact_ke=vbd_contact_ke,
        motions=motions,
        vbd_reference=vbd_reference,
        workers=workers,
        difficulty_objective=difficulty_objective,
        difficulty_weight_blocks=difficulty_weight_blocks,
        frontier_weight_blocks=frontier_weight_blocks,
        quick=quick,
        sections=sections,
        **scales,
    )
    run(opts, json_path=json)


def reproduce(
    preset: PresetName = "quick",
    methods: tuple[MethodName, ...] = ("full", "static-start", "single-length"),
    out: Path = Path("results/reproduce"),
    seed: int = 0,
    device: str = "cpu",
    cloths: int = 500,
    iterations: int | None = None,
    no_video: bool = False,
    no_progress: bool = False,
) -> None:
    """Train each method, evaluate all on the same unseen cloths, write REPORT.md with Tables I-II, Figs. 2-4.

    Re-running the same command resumes: finished runs and evaluations are reused, partial runs resumed.
    """
    from clothfling.eval.reproduce import reproduce as run_reproduce

    if not methods:
        raise ConfigError("--methods is empty; choose one or more of full, static-start, single-length")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; pass a folder for the report")
    ev = EvalCfg(n_cloths=cloths, batch_envs=max(1, min(cloths, 100)))
    cfg = _resolved(preset, methods[0], device=device, iterations=iterations, seed=seed)
    path = run_reproduce(cfg, methods, out, ev, video=not no_video, progress=not no_progress)
    print(f"clothfling: report written to {path}")


def play(
    target: Annotated[Path | None, tyro.conf.Positional] = None,
    preset: PresetName = "ci",
    method: MethodName = "full",
    out: Path = Path("results/play.mp4"),
    lengths: tuple[float, ...] = (0.45, 0.70),
    fps: int = 30,
    rrd: Path | None = None,
) -> None:
    """Render a rollout (trained run folder/checkpoint, or the untrained policy) to mp4 or gif, on the CPU.

    The video shows both arms, the cloth mesh and the ground from the side and from above. --rrd PATH also
    writes a Rerun recording (cloth mesh per frame, TCP paths, ground, reward terms; needs rerun-sdk).
    """
    import torch

    from clothfling.eval.evaluate import run_policy
    from clothfling.eval.video import render_rollout
    from clothfling.rl.checkpoint import load_config, resolve_checkpoint

    check_range("--fps", fps, 1, 240)
    errs.check_output(out, "--out", (".mp4", ".gif"))
    if rrd is not None:
        from clothfling.eval.rerun import require_rerun

        errs.check_output(rrd, "--rrd", (".rrd",))
        require_rerun()  # before the rollout, not after it
    _setup_torch("cpu")
    if target is not None:
        run_dir, ckpt = resolve_checkpoint(target)
        cfg = load_config(run_dir)
    else:
        cfg, ckpt = _resolved(preset, method), None
    _check_lengths(lengths, cfg.env.cloth)
    every = max(1, round(1.0 / (fps * cfg.env.sim.frame_dt)))
    env = run_policy(cfg, torch.tensor(lengths, dtype=torch.float64), ckpt, every)
    path = render_rollout(
        env.recording, cfg.env.robot, out, envs=tuple(range(len(lengths))), fps=fps, triangles=env.triangles
    )
    if rrd is not None:
        from clothfling.eval.rerun import write_rrd

        path = f"{path} and {write_rrd(env, rrd)}"
    cov = env.last.coverage_height_aware.tolist()
    print(f"clothfling: wrote {path}; height-aware coverage per cloth {[round(c, 3) for c in cov]}")


def plot_motion(
    out: Path = Path("results/motion.png"), action_seed: int | None = None, scale: float = 0.5
) -> None:
    """Plot one placement episode's absolute x-z DMP trajectory and both arms' joints (paper Fig. 3 top).

    The zero action by default; --action-seed S draws a raw action ~ N(0, scale^2) instead.
    """
    import torch

    from clothfling.config import EnvCfg
    from clothfling.eval.plots import plot_motion as draw
    from clothfling.motion.dmp import placement_trajectory
    from clothfling.robot.dual_arm import make_scene, start_posture, track

    check_range("--scale", scale, 0.0, 100.0, lo_open=True)
    errs.check_output(out, "--out", (".png", ".pdf", ".svg"))
    _setup_torch("cpu")
    cfg = EnvCfg(num_envs=1)
    a = torch.zeros(1, 55)
    if action_seed is not None:
        a = scale * torch.randn(1, 55, generator=torch.Generator().manual_seed(action_seed))
    start = torch.tensor([cfg.robot.home_xz])
    xz, _ = placement_trajectory(a, start, cfg.dmp, cfg.episode_s, cfg.sim.frame_dt)  # (1, T+1, 2)
    scene = make_scene(cfg.robot)
    q = track(xz.float(), cfg.robot, start_posture(start, cfg.robot, scene), scene).q  # (1, T+1, 14)
    t = torch.arange(xz.shape[1]) * cfg.sim.frame_dt
    print(f"clothfling: wrote {draw(t, xz[0], q[0], out)}")


def export(
    target: Annotated[Path, tyro.conf.Positional],
    out: Path = Path("results/export"),
    cloths: int = 20,
    seed: int = 1_000_003,
    placement_only: bool = False,
    allow_violations: bool = False,
    robot: Literal["panda", "fr3"] = "panda",
    batch_envs: int = 10,
) -> None:
    """Export 1 kHz joint trajectories (NPZ + CSV) of a run's policy on unseen cloths, with report.json.

    Each trajectory is checked against the Panda and FR3 limits; one that breaks --robot's is not written
    and the command exits 1 naming arm, joint, time, limit and excess, unless --allow-violations (then
    the files and cloth_<i>.violations.txt are written).
    """
    from clothfling.config import EvalCfg
    from clothfling.export.run import export_trajectories

    ev = EvalCfg(n_cloths=cloths, seed=seed, batch_envs=max(1, min(batch_envs, cloths)))
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; pass a folder for the trajectories")
    errs.check_output(out / "report.json", "--out")
    _setup_torch("cpu")
    res = export_trajectories(
        target, out, ev, placement_only=placement_only, allow_violations=allow_violations, robot=robot
    )
    print("\n".join(res.lines))
    for line in res.broken:
        print(f"clothfling: {line}", file=sys.stderr)
    written = sum(c["file"] is not None for c in res.report["cloths"])
    print(f"clothfling: wrote {written} of {cloths} trajectories and {out / 'report.json'}")
    if res.broken and not allow_violations:
        print("clothfling: over-limit trajectories were not written (--allow-violations)", file=sys.stderr)
        raise SystemExit(1)


def export_policy(
    target: Annotated[Path, tyro.conf.Positional], onnx: Path | None = None, jit: Path | None = None
) -> None:
    """Export a run's policy (latest or given checkpoint) to ONNX and/or TorchScript via RSL-RL.

    The files map the raw 92-dim observation to the raw 55-D action (normaliser baked in); the decode
    spec (<file stem>.decode.json) beside each holds what ``motion.dmp.decode_action`` needs.
    """
    from clothfling.export.policy import export_policy as run_export

    for path, flag, suffix in ((onnx, "--onnx", ".onnx"), (jit, "--jit", ".pt")):
        if path is not None and (path.suffix != suffix or path.is_dir()):
            raise ConfigError(f"{flag} {path} must be a file path ending in {suffix}")
    _setup_torch("cpu")
    print(f"clothfling: wrote {', '.join(str(p) for p in run_export(target, onnx, jit))}")


def replay(
    trajectory: Annotated[Path, tyro.conf.Positional],
    hosts: tuple[str, str] = ("127.0.0.11", "127.0.0.12"),
    speed: float = 1.0,
) -> None:
    """Stream an exported cloth_<i>.npz to two arms (arm 1 to --hosts[0]) at 1 kHz through libfranka.

    Each arm first moves slowly to the trajectory's start; the samples then go out one per control cycle,
    unchanged. --speed N plays every N-th sample. Exits 1 naming the arm and libfranka's reason when an
    arm refuses (a reflex or limit abort). Needs pylibfranka (clothfling[robot]).
    """
    from clothfling.export.replay import replay as run_replay

    results = run_replay(trajectory, hosts, speed)
    for arm, r in enumerate(results, 1):
        state = "finished" if r.finished else f"refused after {r.commands - r.approach} samples: {r.message}"
        print(f"clothfling: arm {arm} ({r.host}): {state}")
    if not all(r.finished for r in results):
        raise SystemExit(1)


SUBCOMMANDS = {
    "config": config,
    "train": train,
    "eval": evaluate,
    "reproduce": reproduce,
    "play": play,
    "plot-motion": plot_motion,
    "bench": bench,
    "export": export,
    "export-policy": export_policy,
    "replay": replay,
}


def _check_lengths(lengths: tuple[float, ...], cloth) -> None:
    """--lengths: 1 to 16 cloths, each inside the run's cloth range (the env builds nothing else)."""
    check_range("--lengths (count)", len(lengths), 1, 16)
    for i, length in enumerate(lengths):
        check_range(f"--lengths[{i}]", length, cloth.length_min, cloth.length_max)


def _fail(message: str) -> int:
    print(f"clothfling: error: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Entry point: dispatch to a subcommand. Bad input exits 2 with one line naming the flag, field or
    file; SIGTERM / Ctrl-C during training save a final checkpoint and exit 128 + the signal number."""
    from clothfling.rl.train import TrainingInterrupted

    argv, verbose = errs.split_verbose(list(sys.argv[1:] if argv is None else argv))
    errs.quiet_libraries(verbose)
    try:
        with errs.one_line_parse_errors():
            tyro.extras.subcommand_cli_from_dict(
                SUBCOMMANDS, args=argv, prog="clothfling", description=DESCRIPTION
            )
    except TrainingInterrupted as err:
        print(f"clothfling: {err}", file=sys.stderr)
        return 128 + err.signum
    except (ConfigError, CheckpointError) as err:
        return _fail(str(err))
    except OSError as err:
        if verbose:
            raise
        return _fail(errs.os_error_line(err))
    return 0


DESCRIPTION = (
    "Dynamic bimanual cloth flinging: train, evaluate, reproduce, render, benchmark. "
    "--verbose (anywhere) shows Warp's and RSL-RL's start-up output and full tracebacks of I/O errors."
)


__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
