"""The paper's figures from our own runs: Fig. 2 learning curves, Fig. 3 one rollout, Fig. 4 four envs,
plus coverage against cloth length (the generalisation question behind Table II).

Inputs are the artefacts the other commands already write (``metrics.csv`` per training run, the eval
JSON, ``FlingEnv.recording``), so ``clothfling reproduce`` can redraw any figure without re-running.
Stills of the scene reuse the video renderer (``clothfling.eval.video``), so figures and videos agree.
Everything uses matplotlib's object API on an Agg canvas.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

from clothfling.atomic import atomic_write_bytes
from clothfling.config import RobotCfg
from clothfling.eval import breakdown
from clothfling.eval.video import ViewArtists, arm_points, draw_frame, view_bounds

FIG2_PANELS: tuple[tuple[str, str], ...] = (
    ("reward/area", "r_area"),
    ("reward/height", "r_height"),
    ("reward/corner_x", "r_corner-x"),
    ("reward/direction", "r_direction"),
    ("reward/total", "total reward"),
    ("coverage/height_aware", "height-aware coverage"),
)
"""(metrics.csv column, panel title) of Fig. 2, in the paper's order, plus coverage."""


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path, dpi: int = 110, stills: Sequence[ViewArtists] = ()) -> Path:
    """Write the PNG; scene stills get their capsule widths from the final layout first."""
    if stills:
        fig.canvas.draw()
        for art in stills:
            art.set_scale()
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())  # a kill mid-save leaves no half PNG
    return path


def read_metrics(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a training ``metrics.csv`` as float arrays (empty cells become NaN)."""
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path} has no data rows")
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else math.nan for r in rows]) for k in rows[0]}


def running_average(x: np.ndarray, window: int) -> np.ndarray:
    """(T,) trailing mean over the last ``window`` values (fewer at the start), NaNs skipped."""
    ok = ~np.isnan(x)
    c = np.concatenate([[0.0], np.cumsum(np.where(ok, x, 0.0))])
    n = np.concatenate([[0], np.cumsum(ok)])
    lo = np.maximum(np.arange(1, len(x) + 1) - window, 0)
    hi = np.arange(1, len(x) + 1)
    count = n[hi] - n[lo]
    return np.where(count > 0, (c[hi] - c[lo]) / np.maximum(count, 1), math.nan)


def fig2_learning_curves(
    metrics: dict[str, str | Path], path: str | Path, *, window: int | None = None
) -> Path:
    """Fig. 2: per reward term and height-aware coverage, running average (solid) + raw (faint) per method.

    ``metrics`` maps a method name to its run's ``metrics.csv``; x is the PPO iteration. ``window``
    defaults to 5 % of the longest run (at least 1), the smoothing the paper's curves suggest.
    """
    if not metrics:
        raise ValueError("metrics is empty; need {method: metrics.csv}")
    data = {name: read_metrics(p) for name, p in metrics.items()}
    longest = max(len(d["iteration"]) for d in data.values())
    window = window or max(1, longest // 20)
    fig = _figure(13, 6.5)
    axes = fig.subplots(2, 3).ravel()
    for k, (name, d) in enumerate(data.items()):
        colour = f"C{k}"
        for ax, (col, _) in zip(axes, FIG2_PANELS, strict=True):
            if col not in d:
                continue
            ax.plot(d["iteration"], d[col], color=colour, alpha=0.25, lw=0.8)
            ax.plot(d["iteration"], running_average(d[col], window), color=colour, lw=1.6, label=name)
    for ax, (_, title) in zip(axes, FIG2_PANELS, strict=True):
        ax.set(title=title, xlabel="iteration")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Learning curves (running average over {window} iterations; faint: raw)")
    return _save(fig, path)


def _nearest_frames(t: torch.Tensor, times: Sequence[float]) -> list[int]:
    """Index of the recorded frame nearest each time [s]."""
    tt = t.cpu().double()
    return [int((tt - s).abs().argmin()) for s in times]


def _trajectory(recording, env: int, abs_xz: torch.Tensor | None, dt: float | None):
    """(T,) times [s] and (T, 2) [m] absolute x-z path: abs_xz (T, 2) at step dt, or the TCP midpoint."""
    if abs_xz is not None:
        if dt is None:
            raise ValueError("abs_xz needs dt (the frame step, SimCfg.frame_dt) to place it in time")
        xz = abs_xz.cpu().double().numpy()
        return np.arange(len(xz)) * dt, xz
    mid = recording.tcp_w[:, env].mean(1).cpu().double().numpy()  # (F, 3)
    return recording.t.cpu().double().numpy(), mid[:, [0, 2]]


def _plot_xz(ax, t: np.ndarray, xz: np.ndarray, marks: Sequence[float] = ()) -> None:
    """x-z path coloured by time, with numbered dots at the ``marks`` times [s]."""
    ax.plot(xz[:, 0], xz[:, 1], color="0.75", lw=1, zorder=1)
    sc = ax.scatter(xz[:, 0], xz[:, 1], c=t, s=5, cmap="viridis", zorder=2)
    for k, s in enumerate(marks):
        i = int(np.abs(t - s).argmin())
        ax.plot(*xz[i], "o", ms=7, mfc="none", mec="crimson", zorder=3)
        ax.annotate(str(k + 1), xz[i], xytext=(4, 4), textcoords="offset points", color="crimson", fontsize=8)
    ax.set(xlabel="x [m]", ylabel="z [m]")
    ax.grid(alpha=0.3)
    return sc


def fig3_rollout(
    recording,
    env_index: int,
    path: str | Path,
    times: Sequence[float] = (0.5, 0.75, 1.0, 1.33, 1.83, 2.5),
    *,
    triangles: torch.Tensor,
    robot_cfg: RobotCfg | None = None,
    abs_xz: torch.Tensor | None = None,
    dt: float | None = None,
) -> Path:
    """Fig. 3: the absolute x-z trajectory (top) and side-view frames at ``times`` (bottom).

    Times are seconds on ``recording.t`` (from the episode start); each frame is the nearest
    recorded one and is numbered on the trajectory. The trajectory is the recorded TCP midpoint,
    or ``abs_xz`` (T, 2) [m] (e.g. ``env.last.abs_xz[env_index]``) sampled every ``dt`` seconds.
    """
    robot_cfg = robot_cfg or RobotCfg()
    frames = _nearest_frames(recording.t, times)
    t, xz = _trajectory(recording, env_index, abs_xz, dt)
    fig = _figure(2.4 * len(times), 6.0)
    top, bottom = fig.subfigures(2, 1, height_ratios=(1.0, 1.0))
    ax = top.subplots()
    top.colorbar(_plot_xz(ax, t, xz, [float(recording.t[f]) for f in frames]), ax=ax, label="t [s]")
    ax.set_title(f"absolute trajectory, x-z plane (env {env_index})")
    ax.set_aspect("equal", adjustable="box")  # shrink the panel, not widen x to the figure's width
    ax.set_anchor("C")
    cloth = recording.positions_w[frames, env_index]  # (K, N, 3)
    arms = arm_points(recording.q[frames, env_index], robot_cfg)  # (K, 2, 10, 3)
    bounds = view_bounds("side", np.concatenate([cloth.cpu().numpy(), arms.reshape(len(frames), -1, 3)], 1))
    stills = []
    for k, (axk, f) in enumerate(zip(bottom.subplots(1, len(times)), frames, strict=True)):
        pose = recording.positions_w[f, env_index], recording.q[f, env_index]
        stills.append(draw_frame(axk, "side", *pose, robot_cfg, triangles, bounds))
        axk.set_title(f"{k + 1}: t = {float(recording.t[f]):.2f} s", fontsize=9)
    return _save(fig, path, stills=stills)


def fig4_envs(
    recording,
    env_indices: Sequence[int],
    lengths: torch.Tensor | Sequence[float],
    path: str | Path,
    *,
    triangles: torch.Tensor,
    robot_cfg: RobotCfg | None = None,
    abs_xz: torch.Tensor | None = None,
    dt: float | None = None,
    coverage: torch.Tensor | Sequence[float] | None = None,
) -> Path:
    """Fig. 4: each env's x-z trajectory (top) and its final cloth seen from above (bottom).

    ``lengths`` (E,) [m] are all envs' cloth lengths (``env.lengths``); ``abs_xz`` (E, T, 2) and
    ``coverage`` (E,) are optional, as in ``fig3_rollout``. Shared axes make the lengths comparable.
    """
    robot_cfg = robot_cfg or RobotCfg()
    envs = [int(e) for e in env_indices]
    lengths = [float(x) for x in lengths]
    fig = _figure(3.2 * len(envs), 6.4)
    axes = fig.subplots(2, len(envs), squeeze=False)
    final = recording.positions_w[-1]  # (E, N, 3)
    bounds = view_bounds("top", final[envs].cpu().numpy())
    paths = [_trajectory(recording, e, None if abs_xz is None else abs_xz[e], dt) for e in envs]
    lo = np.min([xz.min(0) for _, xz in paths], 0) - 0.05
    hi = np.max([xz.max(0) for _, xz in paths], 0) + 0.05
    stills = []
    for k, (e, (t, xz)) in enumerate(zip(envs, paths, strict=True)):
        _plot_xz(axes[0, k], t, xz)
        axes[0, k].set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]))  # shared limits: comparable paths
        title = f"env {e}: L = {lengths[e]:.2f} m"
        if coverage is not None:
            title += f", cov {100 * float(coverage[e]):.1f} %"
        axes[0, k].set_title(title, fontsize=9)
        stills.append(
            draw_frame(axes[1, k], "top", final[e], recording.q[-1, e], robot_cfg, triangles, bounds)
        )
        axes[1, k].set_title(f"final, t = {float(recording.t[-1]):.2f} s", fontsize=9)
    return _save(fig, path, stills=stills)


def binned_mean(x: np.ndarray, y: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, ...]:
    """Bin centres, means and standard errors of y in the x bins ``edges`` (B+1,); empty bins dropped."""
    idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
    keep = [b for b in range(len(edges) - 1) if (idx == b).any()]
    centre = np.array([(edges[b] + edges[b + 1]) / 2 for b in keep])
    mean = np.array([y[idx == b].mean() for b in keep])
    sem = np.array([y[idx == b].std() / math.sqrt((idx == b).sum()) for b in keep])
    return centre, mean, sem


def _dots_and_bins(ax, x: np.ndarray, cov: np.ndarray, edges: np.ndarray, colour: str, label: str) -> None:
    """One method's cloths as dots and their binned mean +- s.e. as a line."""
    ax.scatter(x, cov, s=6, alpha=0.3, color=colour)
    c, m, s = binned_mean(x, cov, edges)
    ax.errorbar(c, m, yerr=s, color=colour, lw=1.6, capsize=2, label=label)


MATERIAL_AXES = breakdown.MATERIAL_AXES[:3]
"""Per-cloth material fields of ``coverage_vs_material``: the density and the two compliances."""


def coverage_vs_material(results: dict[str, dict], path: str | Path, *, bins: int = 6) -> Path:
    """Per-cloth height-aware coverage against the cloth's density and stiffnesses, one series per method.

    For randomised materials (issue 19): does a method's coverage fall for light or stiff cloths?
    ``results`` maps a method name to its eval JSON (``per_cloth`` rows with the ``MATERIAL_AXES`` keys).
    """
    if not results:
        raise ValueError("results is empty; need {method: eval json}")
    fig = _figure(13, 4.2)
    axes = fig.subplots(1, len(MATERIAL_AXES), sharey=True)
    rows_all = [r for res in results.values() for r in res["per_cloth"]]
    for ax, (key, label, log) in zip(axes, MATERIAL_AXES, strict=True):
        every = np.array([r[key] for r in rows_all], dtype=float)
        lo, hi = every.min(), every.max() * (1 + 1e-9)
        edges = np.geomspace(lo, hi, bins + 1) if log else np.linspace(lo, hi, bins + 1)
        for k, (name, res) in enumerate(results.items()):
            x = np.array([r[key] for r in res["per_cloth"]], dtype=float)
            cov = 100 * np.array([r["coverage_height_aware"] for r in res["per_cloth"]], dtype=float)
            _dots_and_bins(ax, x, cov, edges, f"C{k}", f"{name} ({len(x)})")
        ax.axhline(80, color="0.5", lw=0.8, ls="--")
        ax.set(xlabel=label, xscale="log" if log else "linear")
        if log:  # ticks at 1, 2, 5 per decade: a range of under a decade has too few decade ticks
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("height-aware coverage [%]")
    axes[0].legend(fontsize=8)
    return _save(fig, path)


def coverage_vs_length(results: dict[str, dict], path: str | Path, *, bins: int = 8) -> Path:
    """Per-cloth coverage (height-aware, projected) against cloth length, one series per method.

    ``results`` maps a method name to its eval JSON (``per_cloth`` rows with ``length``,
    ``coverage_height_aware``, ``coverage_projected``). Dots are cloths, lines binned means +- s.e.
    """
    if not results:
        raise ValueError("results is empty; need {method: eval json}")
    fig = _figure(11, 4.2)
    axes = fig.subplots(1, 2, sharey=True)
    keys = (("coverage_height_aware", "height-aware"), ("coverage_projected", "projected"))
    every = np.array([r["length"] for res in results.values() for r in res["per_cloth"]], dtype=float)
    edges = np.linspace(every.min(), every.max() + 1e-9, bins + 1)  # shared, so methods line up
    for k, (name, res) in enumerate(results.items()):
        rows = res["per_cloth"]
        length = np.array([r["length"] for r in rows], dtype=float)
        for ax, (key, _) in zip(axes, keys, strict=True):
            cov = 100 * np.array([r[key] for r in rows], dtype=float)
            _dots_and_bins(ax, length, cov, edges, f"C{k}", f"{name} ({len(rows)})")
    for ax, (_, title) in zip(axes, keys, strict=True):
        ax.axhline(80, color="0.5", lw=0.8, ls="--")
        ax.set(title=f"{title} coverage", xlabel="cloth length [m]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage [%]")
    axes[0].legend(fontsize=8)
    return _save(fig, path)
