"""``clothfling export``: a trained policy on unseen cloths -> 1 kHz joint trajectories and report.json.

Per cloth ``cloth_<i>.npz`` (keys t, q, dq, ddq, jerk, tcp; q (T, 14) arm 1 then arm 2) and
``cloth_<i>.csv`` with the same columns and units in the header, unless the trajectory breaks the
chosen robot's limits: then no robot file is written unless ``allow_violations``, which writes the
files and ``cloth_<i>.violations.txt`` beside them. ``report.json`` always lists every cloth.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from clothfling import progress
from clothfling.atomic import atomic_write_bytes, atomic_write_text, remove_temporaries
from clothfling.config import ConfigError, EvalCfg
from clothfling.eval.evaluate import heldout_lengths, run_policy
from clothfling.export.report import summary_line, table_json, violations, worst_json
from clothfling.export.spline import EXPORT_HZ, REST_S
from clothfling.export.trajectory import (
    Exported,
    episode_samples,
    export_episode,
    moving_part,
    probe_joints,
    scene_for,
)
from clothfling.rl.checkpoint import load_config, resolve_checkpoint
from clothfling.robot import panda
from clothfling.robot.limits import LIMIT_KINDS


@dataclass
class ExportResult:
    """What the command prints: the report, one line per cloth, and every broken limit."""

    report: dict
    lines: list[str]
    broken: list[str]


def csv_text(ex: Exported) -> str:
    """The 1 kHz trajectory as CSV: t, q, dq, ddq, jerk (14 each), TCP (2 x 3); units in the header."""
    joints = [f"{a}_{j}" for a in (1, 2) for j in range(1, 8)]
    cols = ["t [s]"]
    for name, unit in (("q", "rad"), ("dq", "rad/s"), ("ddq", "rad/s^2"), ("jerk", "rad/s^3")):
        cols += [f"{name}{j} [{unit}]" for j in joints]
    cols += [f"tcp{a}_{c} [m]" for a in (1, 2) for c in "xyz"]
    tr = ex.traj
    data = np.concatenate([tr.t[:, None], tr.q, tr.dq, tr.ddq, tr.jerk, ex.tcp.reshape(-1, 6)], 1)
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")
    return buf.getvalue()


def write_trajectory(path: Path, ex: Exported) -> None:
    """``path`` .npz and .csv, each written atomically."""
    buf = io.BytesIO()
    tr = ex.traj
    np.savez(buf, t=tr.t, q=tr.q, dq=tr.dq, ddq=tr.ddq, jerk=tr.jerk, tcp=ex.tcp)
    atomic_write_bytes(path.with_suffix(".npz"), buf.getvalue())
    atomic_write_text(path.with_suffix(".csv"), csv_text(ex))


def _entry(ex: Exported, length: float, coverage: float) -> dict:
    """A cloth's report entry: timing, spline fidelity, rest at the ends, every limit of both tables."""
    tr = ex.traj
    t = tr.t.tolist()
    return {
        "length_m": length,
        "coverage_height_aware": coverage,
        "duration_s": float(tr.t[-1]),
        "samples_1khz": len(tr.t),
        "spline_prefilter": tr.prefilter,
        "knot_tcp_error_m": ex.knot_tcp_error,
        "between_knots_tcp_dev_m": ex.between_tcp_dev,
        "end_speed_rad_s": [float(np.abs(tr.dq[0]).max()), float(np.abs(tr.dq[-1]).max())],
        "end_acc_rad_s2": [float(np.abs(tr.ddq[0]).max()), float(np.abs(tr.ddq[-1]).max())],
        "limits": {m: {k: worst_json(w, k, t) for k, w in use.items()} for m, use in ex.use.items()},
    }


def _passes(entry: dict, model: str) -> bool:
    """Whether a report entry meets every limit of ``model``."""
    return all(w["ok"] for w in entry["limits"][model].values())


def passed_by_limit(cloths: list[dict], model: str) -> dict[str, int]:
    """Cloths meeting each limit of ``model`` on its own: which limit a set of trajectories breaks, since
    a run trained with ``env.limits = velocity`` is held to q and qd only and ``passed`` to them all."""
    return {kind: sum(c["limits"][model][kind]["ok"] for c in cloths) for kind in LIMIT_KINDS}


def _episodes(cfg, lengths: torch.Tensor, checkpoint: Path, placement_only: bool, batch: int):
    """Yield (length, coverage, 120 Hz samples (K, 14)) per cloth, running the policy as ``eval`` does."""
    for chunk in torch.split(lengths, batch):
        env = run_policy(cfg, chunk, checkpoint, record_every=1)
        q = env.recording.q.double().cpu().numpy()  # (F, E, 14) [rad]
        probe = None if placement_only else probe_joints(cfg.env, env.q0[0]).double().cpu().numpy()
        cov = env.last.coverage_height_aware.tolist()
        for e, length in enumerate(chunk.tolist()):
            yield length, cov[e], episode_samples(probe, moving_part(q[:, e]), cfg.env.sim.frame_dt)


def export_trajectories(
    target: Path,
    out: Path,
    ev: EvalCfg,
    *,
    placement_only: bool = False,
    allow_violations: bool = False,
    robot: str | None = None,
) -> ExportResult:
    """Run the policy of ``target`` (run folder or checkpoint) on ev.n_cloths unseen cloths; write files.

    ``robot`` is the table a robot file must meet; None takes the one the run was trained for
    (``env.robot.model``), so a policy trained for an FR3 is held to the FR3's limits by default.
    """
    run_dir, checkpoint = resolve_checkpoint(target)
    cfg = load_config(run_dir)
    robot = cfg.env.robot.model if robot is None else robot
    if robot not in panda.MODELS:
        raise ConfigError(f"--robot = {robot!r} is not allowed; choose one of {', '.join(panda.MODELS)}")
    scene = scene_for(cfg.env)
    dt = cfg.env.sim.frame_dt
    remove_temporaries(out)  # what a killed export's writes left
    cloths, lines, broken = [], [], []
    episodes = _episodes(cfg, heldout_lengths(cfg, ev), checkpoint, placement_only, ev.batch_envs)
    shown = progress.bar(ev.n_cloths, "export", "cloth")
    for i, (length, coverage, samples) in enumerate(episodes):
        shown.update()
        name = f"cloth_{i:03d}"
        ex = export_episode(samples, dt, scene)
        entry = _entry(ex, length, coverage)
        bad = violations(entry["limits"], robot, name)
        entry["file"] = None
        if not bad or allow_violations:
            write_trajectory(out / name, ex)
            entry["file"] = f"{name}.npz"
        if bad and allow_violations:
            atomic_write_text(out / f"{name}.violations.txt", "\n".join(bad) + "\n")
        cloths.append(entry)
        lines.append(summary_line(name, entry))
        broken += bad
    shown.close()
    report = {
        "source": str(checkpoint),
        "seed": ev.seed,
        "n_cloths": ev.n_cloths,
        "robot_checked": robot,
        "robot_trained": cfg.env.robot.model,
        "placement_only": placement_only,
        "rate_hz": EXPORT_HZ,
        "sample_hz": round(1.0 / dt),
        "rest_s": REST_S,
        "tables": {m: table_json(m) for m in panda.MODELS},
        "passed": {m: sum(_passes(c, m) for c in cloths) for m in panda.MODELS},
        "passed_by_limit": {m: passed_by_limit(cloths, m) for m in panda.MODELS},
        "cloths": cloths,
    }
    atomic_write_text(out / "report.json", json.dumps(report, indent=2, allow_nan=False))
    return ExportResult(report, lines, broken)


__all__ = ["ExportResult", "csv_text", "export_trajectories", "write_trajectory"]
