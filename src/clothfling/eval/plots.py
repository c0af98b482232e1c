"""Figures. ``plot_motion`` draws a placement like the paper's Fig. 3 top row (absolute x-z path).

Uses matplotlib's object API with the Agg canvas, so it never touches the global backend or a display.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from clothfling.atomic import atomic_write_bytes


def _np(a) -> np.ndarray:
    """Tensor or array -> float numpy array on the host."""
    return np.asarray(a.detach().cpu() if hasattr(a, "detach") else a, dtype=float)


def plot_motion(t, xz, q=None, path: str | Path = "motion.png") -> Path:
    """Write a PNG of one rollout: the absolute x-z path coloured by time, and both arms' joints if q.

    t (T,) [s]; xz (T, 2) [m] absolute frame, world x-z; q (T, 14) [rad] arm 1 joints 0-6, arm 2 joints 7-13.
    """
    t, xz = _np(t), _np(xz)
    if t.ndim != 1 or xz.shape != (t.shape[0], 2):
        raise ValueError(f"need t (T,) and xz (T, 2); got {t.shape} and {xz.shape}")
    qn = None if q is None else _np(q)
    if qn is not None and qn.shape != (t.shape[0], 14):
        raise ValueError(f"q must be (T, 14) = ({t.shape[0]}, 14); got {qn.shape}")
    fig = Figure(figsize=(12 if qn is not None else 5, 4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3 if qn is not None else 1, squeeze=False)[0]
    ax = axes[0]
    ax.plot(xz[:, 0], xz[:, 1], color="0.7", lw=1)
    sc = ax.scatter(xz[:, 0], xz[:, 1], c=t, s=6, cmap="viridis")
    ax.plot(*xz[0], "o", color="k", label="start")
    ax.plot(*xz[-1], "x", color="r", label="end")
    ax.set(xlabel="x [m]", ylabel="z [m]", title="absolute frame, x-z", aspect="equal")
    ax.legend(loc="best", fontsize=8)
    fig.colorbar(sc, ax=ax, label="t [s]")
    if qn is not None:
        for k, axq in enumerate(axes[1:]):
            for j in range(7):
                axq.plot(t, qn[:, 7 * k + j], lw=1, label=f"q{j + 1}")
            axq.set(xlabel="t [s]", ylabel="joint angle [rad]", title=f"arm {k + 1}")
            axq.legend(loc="best", fontsize=7, ncol=2)
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=100)
    atomic_write_bytes(path, buf.getvalue())
    return path
