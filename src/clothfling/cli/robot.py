"""The rollout and robot subcommands: play, plot-motion, export, export-policy, replay."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Literal

import tyro

from clothfling.cli import errors as errs
from clothfling.cli.run import MethodName, PresetName, _prepare_run, _resolved
from clothfling.config import ConfigError, EvalCfg, check_range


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
    _prepare_run("cpu")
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
    from clothfling.robot.dual_arm import start_posture, track
    from clothfling.robot.scene import make_scene

    check_range("--scale", scale, 0.0, 100.0, lo_open=True)
    errs.check_output(out, "--out", (".png", ".pdf", ".svg"))
    _prepare_run("cpu")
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
    robot: Literal["panda", "fr3"] | None = None,
    batch_envs: int = 10,
    no_progress: bool = False,
) -> None:
    """Export 1 kHz joint trajectories (NPZ + CSV) of a run's policy on unseen cloths, with report.json.

    --placement-only leaves the probing motion out (rest, placement, rest). Each trajectory is checked
    against the Panda and FR3 limits; one that breaks --robot's (default: the robot the run was trained
    for, env.robot.model) is not written and the command exits 1 naming arm, joint, time, limit and
    excess, unless --allow-violations (then the files and cloth_<i>.violations.txt are written).
    """
    from clothfling.export.run import export_trajectories

    ev = EvalCfg(n_cloths=cloths, seed=seed, batch_envs=max(1, min(batch_envs, cloths)))
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; pass a folder for the trajectories")
    errs.check_output(out / "report.json", "--out")
    _prepare_run("cpu", progress=not no_progress)
    res = export_trajectories(
        target, out, ev, placement_only=placement_only, allow_violations=allow_violations, robot=robot
    )
    print("\n".join(res.lines))
    for line in res.broken:
        print(f"clothfling: {line}", file=sys.stderr)
    written = sum(c["file"] is not None for c in res.report["cloths"])
    within = res.report["passed_by_limit"][res.report["robot_checked"]]
    print(
        f"clothfling: within each {res.report['robot_checked']} limit: "
        + ", ".join(f"{k} {n}" for k, n in within.items())
    )
    print(f"clothfling: wrote {written} of {cloths} trajectories and {out / 'report.json'}")
    if res.broken and not allow_violations:
        print("clothfling: over-limit trajectories were not written (--allow-violations)", file=sys.stderr)
        raise SystemExit(1)


def export_policy(
    target: Annotated[Path, tyro.conf.Positional],
    onnx: Path | None = None,
    jit: Path | None = None,
    pt: Path | None = None,
) -> None:
    """Export a run's policy (latest or given checkpoint) to ONNX, TorchScript and/or a policy.pt.

    ONNX and TorchScript (via RSL-RL) map the raw 92-dim observation to the raw 55-D action (normaliser
    baked in); the decode spec (<file stem>.decode.json) beside each holds what
    ``motion.dmp.decode_action`` needs. --pt writes the actor-only policy file (no critic, optimizer or
    resume state; ~0.3 MB instead of 2 MB) that eval, export and play read like the checkpoint: put it
    in a folder with the run's config.json to ship the policy.

    Args:
        target: A run folder (its latest checkpoint) or a model_<it>.pt.
        onnx: ONNX file to write (.onnx).
        jit: TorchScript file to write (.pt).
        pt: Actor-only policy file to write (.pt), e.g. <run>/policy.pt.
    """
    from clothfling.export.policy import export_policy as run_export

    for path, flag, suffix in ((onnx, "--onnx", ".onnx"), (jit, "--jit", ".pt"), (pt, "--pt", ".pt")):
        if path is not None and (path.suffix != suffix or path.is_dir()):
            raise ConfigError(f"{flag} {path} must be a file path ending in {suffix}")
    _prepare_run("cpu")
    print(f"clothfling: wrote {', '.join(str(p) for p in run_export(target, onnx, jit, pt))}")


def replay(
    trajectory: Annotated[Path, tyro.conf.Positional],
    hosts: tuple[str, str] = ("127.0.0.11", "127.0.0.12"),
    speed: float = 1.0,
    robot: Literal["panda", "fr3"] = "panda",
    limit_test: bool = False,
) -> None:
    """Stream an exported cloth_<i>.npz to two arms (arm 1 to --hosts[0]) at 1 kHz through libfranka.

    The file is checked first and refused (exit 2, nothing sent) for a NaN, a joint or TCP limit of
    --robot broken by the exact stream, a TCP under the table or out of the workspace, the arms' links
    too close, or a first sample far from either arm. Each arm then moves slowly to the trajectory's
    start and the samples go out one per control cycle, unchanged. Exits 1 naming the arm and
    libfranka's reason when an arm refuses (a reflex or limit abort). Needs pylibfranka (clothfling[robot]).

    Args:
        trajectory: A cloth_<i>.npz written by clothfling export.
        hosts: The two arms' addresses (arm 1, arm 2).
        speed: Play every N-th sample (N times faster); above 1 only with --limit-test.
        robot: The limit table the stream must meet: panda or fr3.
        limit_test: Skip the joint and TCP rate limits and allow --speed > 1, to test the robot's own
            refusal (in a simulator); NaN, table, workspace, arm-to-arm and start checks still apply.
    """
    from clothfling.export.replay import replay as run_replay

    results = run_replay(trajectory, hosts, speed, robot=robot, limit_test=limit_test)
    for arm, r in enumerate(results, 1):
        state = "finished" if r.finished else f"refused after {r.commands - r.approach} samples: {r.message}"
        print(f"clothfling: arm {arm} ({r.host}): {state}")
    if not all(r.finished for r in results):
        raise SystemExit(1)


def _check_lengths(lengths: tuple[float, ...], cloth) -> None:
    """--lengths: 1 to 16 cloths, each inside the run's cloth range (the env builds nothing else)."""
    check_range("--lengths (count)", len(lengths), 1, 16)
    for i, length in enumerate(lengths):
        check_range(f"--lengths[{i}]", length, cloth.length_min, cloth.length_max)
