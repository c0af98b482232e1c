"""The run subcommands: config, train, eval, bench, reproduce, report. Heavy imports stay inside each."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Annotated, Literal

import tyro

from clothfling.cli import errors as errs
from clothfling.cli.overrides import Overrides, apply, pending
from clothfling.config import ABLATIONS, METHOD_REGISTRY, METHODS, ConfigError, EvalCfg, check_pairs
from clothfling.config import registry as reg
from clothfling.config.cross import named_fields
from clothfling.presets import PRESETS, REGISTRIES, REGISTRY

PresetName = Literal[PRESETS]  # the registries' names (presets.REGISTRY, config.METHOD_REGISTRY)
MethodName = Literal[ABLATIONS]
PresetFlag = Annotated[PresetName, tyro.conf.arg(help="Named preset: " + reg.help_text(REGISTRY))]
MethodFlag = Annotated[MethodName, tyro.conf.arg(help="Method: " + reg.help_text(METHOD_REGISTRY))]
AirName = Literal["off", "drag-lift"]
LimitsName = Literal["time-scale", "velocity", "off"]


def _resolved(
    preset: str,
    method: str,
    *,
    device: str | None = None,
    envs: int | None = None,
    iterations: int | None = None,
    seed: int | None = None,
    robot: str | None = None,
    air: str | None = None,
    limits: str | None = None,
):
    """The preset's TrainCfg with CLI overrides applied (each override re-validated by the dataclasses),
    its cross-field pairs checked (``config.cross``)."""
    from clothfling.presets import train_preset

    over = pending()
    cfg = apply(train_preset(preset, method), over)
    env = cfg.env
    if device is not None:
        env = dataclasses.replace(env, sim=dataclasses.replace(env.sim, device=device))
    if envs is not None:
        env = dataclasses.replace(env, num_envs=envs)
    if seed is not None:
        env = dataclasses.replace(env, seed=seed)
    if robot is not None:
        env = dataclasses.replace(env, robot=dataclasses.replace(env.robot, model=robot))
    if air is not None:
        env = dataclasses.replace(env, cloth=dataclasses.replace(env.cloth, air=air))
    if limits is not None:
        env = dataclasses.replace(env, limits=limits)
    cfg = dataclasses.replace(cfg, env=env)
    if iterations is not None:
        cfg = dataclasses.replace(cfg, iterations=iterations)
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=seed)
    return check_pairs(cfg, named_fields(over.fields))  # after the shortcuts: one may make a field moot


def _prepare_run(device: str, progress: bool = True) -> None:
    """Before a command simulates: one torch thread on the CPU (the cloth kernels own the cores; torch
    small ops lose to contention), progress bars on or off, and a line if the kernels are about to be
    compiled."""
    import torch

    from clothfling import progress as bars

    bars.set_enabled(progress)
    if device == "cpu":
        torch.set_num_threads(1)
    errs.compile_notice(device)


def config(
    preset: PresetFlag = "quick",
    method: MethodFlag = "full",
    air: AirName | None = None,
    limits: LimitsName | None = None,
    list: bool = False,
) -> None:
    """Print the resolved training config of a preset as JSON (with every flag applied).

    Args:
        air: cloth.air: off (the paper's PhysX default) or drag-lift (None: the preset's).
        limits: env.limits: time-scale, velocity or off (None: the preset's).
        list: List the presets and methods, one line each, instead.
    """
    if list:
        print("\n".join(line for title, names in REGISTRIES.items() for line in reg.listing(title, names)))
        return
    cfg = _resolved(preset, method, air=air, limits=limits)
    print(json.dumps(dataclasses.asdict(cfg), indent=2))


def train(
    preset: PresetFlag = "quick",
    method: MethodFlag = "full",
    out: Path | None = None,
    seed: int = 0,
    device: str = "cpu",
    envs: int | None = None,
    iterations: int | None = None,
    resume: Path | None = None,
    no_progress: bool = False,
    robot: Literal["panda", "fr3"] | None = None,
    air: AirName | None = None,
    limits: LimitsName | None = None,
    logger: Literal["tensorboard", "wandb"] = "tensorboard",
) -> None:
    """Train PPO on FlingEnv. Writes checkpoints, config.json, metrics.csv and TensorBoard to --out.

    Args:
        out: Run folder (default runs/<preset>-<method>-s<seed>); an existing one is never overwritten.
        seed: Training seed (cloth draws, network init, PPO sampling).
        device: cpu, or cuda / cuda:N.
        envs: Parallel envs, env.num_envs (None: the preset's).
        iterations: PPO iterations (None: the preset's); with --resume, extends the run.
        resume: A killed or finished run folder to continue from its last checkpoint, with its config.
        no_progress: No progress bar.
        robot: panda or fr3: the limit tables the env keeps placements inside (None: the preset's).
        air: cloth.air: off (the paper's physics) or drag-lift; recorded in config.json.
        limits: env.limits: time-scale, velocity or off; recorded in config.json.
        logger: tensorboard, or wandb too (RSL-RL's writer; $WANDB_PROJECT, WANDB_MODE=offline).
    """
    from clothfling.rl.train import train as run_train

    if resume is not None:
        if pending() != Overrides():
            raise ConfigError("--resume keeps the run's saved config; drop --config and the --FIELD flags")
        _prepare_run(device)
        from clothfling.rl.checkpoint import load_config

        cfg, out = load_config(resume), resume
        if iterations is not None:
            cfg = dataclasses.replace(cfg, iterations=iterations)
    else:
        cfg = _resolved(
            preset,
            method,
            device=device,
            envs=envs,
            iterations=iterations,
            seed=seed,
            robot=robot,
            air=air,
            limits=limits,
        )
        out = out or Path("runs") / f"{preset}-{method}-s{seed}"
        _prepare_run(cfg.env.sim.device)
    last = run_train(cfg, out, resume=resume is not None, progress=not no_progress, logger=logger)
    if os.environ.get("RANK", "0") == "0":  # under torchrun, rank 0 speaks for the job
        print(f"clothfling: trained {cfg.iterations} iterations; last checkpoint {last}")


def evaluate(
    target: Annotated[Path, tyro.conf.Positional],
    cloths: int = 500,
    seed: int = 1_000_003,
    json: Path | None = None,
    batch_envs: int = 100,
    untrained: bool = False,
    no_progress: bool = False,
    force: bool = False,
) -> None:
    """Evaluate a run folder (its latest checkpoint) or a checkpoint file on unseen cloths.

    Writes Tables I and II as JSON and Markdown beside it.

    Args:
        target: A run folder (its latest checkpoint, else its policy.pt) or a model_<it>.pt / policy.pt.
        cloths: Unseen cloths to evaluate on.
        seed: Eval seed of the cloth draw (the paper-style tables use 1000003).
        json: Output JSON (default <run>/eval.json, or eval_untrained.json).
        batch_envs: Cloths simulated at once (results do not depend on it).
        untrained: Evaluate the run's freshly initialised policy (the learning baseline).
        no_progress: No progress bar.
        force: Replace an existing JSON (otherwise refused; a new --json path keeps both).
    """
    from clothfling.eval.evaluate import evaluate as run_eval
    from clothfling.eval.results import write_results

    ev = EvalCfg(n_cloths=cloths, seed=seed, batch_envs=batch_envs)
    run_dir = target if target.is_dir() else target.parent
    path = json or run_dir / ("eval_untrained.json" if untrained else "eval.json")
    errs.check_output(path, "--json", (".json",))
    if path.exists() and not force:
        raise ConfigError(f"--json {path} exists; pass --force to replace it, or another --json path")
    _prepare_run("cpu", progress=not no_progress)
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
    frontier_preset: PresetName = "fling",
    frontier_state: Path | None = None,
    frontier_init: Path | None = None,
    frontier_targets: tuple[float, ...] | None = None,
    frontier_fling_targets: tuple[float, ...] = (0.0,),
    frontier_generations: int = 8,
    frontier_population: int = 16,
    frontier_search: Literal["cem", "cmaes"] = "cem",
    frontier_seed: int = 0,
    frontier_air: AirName | None = None,
    frontier_limits: LimitsName | None = None,
    probe_air: AirName | None = None,
    quick: bool = False,
    no_progress: bool = False,
    sections: tuple[str, ...] = (
        "startup",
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

    _prepare_run(device, progress=not no_progress)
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
        frontier_preset=frontier_preset,
        frontier_state=frontier_state,
        frontier_init=frontier_init,
        frontier_targets=frontier_targets,
        frontier_fling_targets=frontier_fling_targets,
        frontier_generations=frontier_generations,
        frontier_population=frontier_population,
        frontier_search=frontier_search,
        frontier_seed=frontier_seed,
        frontier_air=frontier_air,
        frontier_limits=frontier_limits,
        probe_air=probe_air,
        quick=quick,
        sections=sections,
        **scales,
    )
    run(opts, json_path=json)


def reproduce(
    preset: PresetFlag = "quick",
    methods: Annotated[
        tuple[MethodName, ...],
        tyro.conf.arg(help="Methods to train, of these: " + reg.help_text(METHOD_REGISTRY)),
    ] = METHODS,
    out: Path = Path("results/reproduce"),
    seeds: tuple[int, ...] = (0,),
    device: str = "cpu",
    cloths: int = 500,
    iterations: int | None = None,
    no_video: bool = False,
    no_progress: bool = False,
    air: AirName | None = None,
    limits: LimitsName | None = None,
    showcase: Path | None = Path("policies/full"),
) -> None:
    """Train each method, evaluate all on the same unseen cloths, write REPORT.md with Tables I-II, Figs. 2-4.

    Re-running the same command resumes: finished runs and evaluations are reused, partial runs resumed.

    Args:
        out: Report folder; run folders go to <out>/<method>-s<seed>.
        seeds: Training seeds; several give mean +- std over all cloths and the s.e. over seeds.
        device: cpu, or cuda / cuda:N.
        cloths: Unseen cloths every method is evaluated on (the same for all).
        iterations: PPO iterations per run (None: the preset's).
        no_video: No rollout.mp4.
        no_progress: No progress bars.
        air: cloth.air: off (the paper's physics) or drag-lift (None: the preset's).
        limits: env.limits: time-scale, velocity or off (None: the preset's).
        showcase: A shipped run in the same physics whose rollout the report shows, labelled, when the
            run's own full policy flings no cloth.
    """
    from clothfling.eval.reproduce import reproduce as run_reproduce

    if not methods:
        raise ConfigError(f"--methods is empty; choose one or more of {', '.join(ABLATIONS)}")
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {' '.join(map(str, seeds))}: give one or more distinct seeds")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; pass a folder for the report")
    ev = EvalCfg(n_cloths=cloths, batch_envs=max(1, min(cloths, 100)))
    # the base is the preset's full method: each method is applied to it (a first ablation's changes,
    # e.g. single-material's fixed material, would otherwise outlive it in the later methods' runs)
    cfg = _resolved(
        preset, "full", device=device, iterations=iterations, seed=seeds[0], air=air, limits=limits
    )
    _prepare_run(device, progress=not no_progress)
    path = run_reproduce(
        cfg, methods, out, ev, seeds=seeds, video=not no_video, progress=not no_progress, showcase=showcase
    )
    print(f"clothfling: report written to {path}")


def report(
    runs: Annotated[tuple[Path, ...], tyro.conf.Positional],
    cloths: int = 500,
    seed: int = 1_000_003,
    out: Path = Path("results/report"),
    batch_envs: int = 100,
    no_video: bool = False,
    no_progress: bool = False,
) -> None:
    """REPORT.md and results.json (as reproduce writes them) from run folders trained before.

    Args:
        runs: Run folders (config.json + model_<it>.pt), grouped by their config's method and seed.
        cloths: Unseen cloths each run is evaluated on.
        seed: Eval seed of the cloth draw.
        out: Report folder.
        batch_envs: Cloths simulated at once (results do not depend on it).
        no_video: No rollout.mp4.
        no_progress: No progress bars.

    A run's eval.json is reused only when it records the SHA-256 of the run's latest checkpoint and of
    its env config, on the same cloths; otherwise the run is evaluated again and the report says why.
    """
    from clothfling.eval.reproduce import group_runs, write_report

    if not runs:
        raise ConfigError("no run folders given; pass one or more RUN_DIR (config.json + model_<it>.pt)")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; pass a folder for the report")
    ev = EvalCfg(n_cloths=cloths, seed=seed, batch_envs=batch_envs)
    _prepare_run("cpu", progress=not no_progress)
    path = write_report(out, group_runs(list(runs)), ev, video=not no_video)
    print(f"clothfling: report written to {path}")
