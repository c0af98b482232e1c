"""Rollout videos on the CPU with no display: both Pandas, the shaded cloth and the ground.

Why a hand-rolled 2-D renderer instead of ``Poly3DCollection``: mplot3d re-projects, re-sorts and
re-builds every artist on each draw and costs several times more per frame. Here every view is an
orthographic camera; the cloth's triangles are projected with NumPy, depth-sorted (painter's
algorithm), Lambert-shaded two-sided (the front and back faces get different colours, so the
mid-air inversion is visible) and handed to one reused ``PolyCollection``. Arm links are thick
round-capped lines (capsules) from the batched Panda FK of the recorded joint targets. Each arm is
drawn in front of or behind the whole cloth by its mean depth: exact for this scene, where the arms
stand on either side of the cloth (side view) or above it (top view).

Everything uses matplotlib's object API on an Agg canvas, so the global backend is never touched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Polygon
from tqdm import tqdm

from clothfling.atomic import atomic_output
from clothfling.config import RobotCfg
from clothfling.robot import panda
from clothfling.robot.scene import make_scene

VIEWS: dict[str, tuple[float, float]] = {"side": (-35.0, 12.0), "top": (0.0, 90.0)}
"""Camera (azimuth, elevation) [deg]: azimuth 0 looks along world +y, elevation 90 looks straight down."""

LINK_DIAMETER = (0.14, 0.11, 0.11, 0.10, 0.10, 0.09, 0.08, 0.07, 0.04)
"""Capsule diameter of each arm segment [m]: pedestal, joints 1..7 in turn, then the hand (flange->TCP)."""
ARM_COLOURS = ((0.85, 0.85, 0.88), (0.93, 0.93, 0.95))
FRONT, BACK = np.array([0.22, 0.45, 0.85]), np.array([0.92, 0.55, 0.20])
LIGHT_W = np.array([0.3, -0.5, 1.0]) / np.linalg.norm([0.3, -0.5, 1.0])
GROUND_HALF = (2.5, 2.0)  # [m] half extent of the drawn ground around (0.6, 0) in world x, y
GROUND_CENTRE_X = 0.6
PANEL_PX = (480, 368)  # one view's size [px]; multiples of 16 so ffmpeg never resizes


def camera(view: str) -> np.ndarray:
    """(3, 3) rows: screen right, screen up and the viewing direction (into the scene), in world."""
    if view not in VIEWS:
        raise ValueError(f"view = {view!r} is not allowed; choose one of {', '.join(VIEWS)}")
    az, el = (math.radians(a) for a in VIEWS[view])
    d = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), -math.sin(el)])
    right = np.array([math.cos(az), -math.sin(az), 0.0])
    return np.stack([right, np.cross(right, d), d])


def arm_points(q: torch.Tensor, robot_cfg: RobotCfg) -> np.ndarray:
    """(..., 2, 10, 3) [m] world capsule end points per arm: foot, base, joints 1..7, TCP.

    q (..., 14) [rad], arm 1 then arm 2; the base poses come from ``make_scene``.
    """
    scene = make_scene(robot_cfg)
    q2 = q.to(torch.float64).reshape(q.shape[:-1] + (2, 7))
    joint, tcp = panda.frames(q2, scene.base_w.to(torch.float64), scene.tool.to(torch.float64))
    base = scene.base_w[:, :3, 3].to(torch.float64).expand(q2.shape[:-1] + (3,))  # (..., 2, 3)
    foot = base * torch.tensor([1.0, 1.0, 0.0], dtype=torch.float64)
    pts = torch.cat([foot[..., None, :], base[..., None, :], joint[..., :3, 3], tcp[..., None, :3, 3]], -2)
    return pts.cpu().numpy()


def shade(tri_w: np.ndarray, cam: np.ndarray) -> np.ndarray:
    """(M, 3) RGB of triangles (M, 3, 3) [m] world: two-sided Lambert, front/back coloured apart."""
    n = np.cross(tri_w[:, 1] - tri_w[:, 0], tri_w[:, 2] - tri_w[:, 0])  # (M, 3)
    n /= np.linalg.norm(n, axis=1, keepdims=True).clip(1e-12)
    lambert = 0.45 + 0.55 * np.abs(n @ LIGHT_W)  # (M,)
    facing = (n @ -cam[2]) >= 0.0  # (M,) normal points toward the camera
    return np.where(facing[:, None], FRONT, BACK) * lambert[:, None]


def project(p_w: np.ndarray, cam: np.ndarray) -> np.ndarray:
    """(..., 3) world -> (..., 3) screen x, screen y [m] and depth [m] (larger is farther)."""
    return p_w @ cam.T


def _ground(cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ground quad (4, 2) and grid lines (L, 2, 2) every 0.25 m, in screen coordinates."""
    hx, hy = GROUND_HALF
    xs = np.arange(-hx, hx + 1e-9, 0.25) + GROUND_CENTRE_X
    ys = np.arange(-hy, hy + 1e-9, 0.25)
    x0, x1, y0, y1 = GROUND_CENTRE_X - hx, GROUND_CENTRE_X + hx, -hy, hy
    quad = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], dtype=float)
    lines = [[[x, y0, 0], [x, y1, 0]] for x in xs] + [[[x0, y, 0], [x1, y, 0]] for y in ys]
    return project(quad, cam)[:, :2], project(np.array(lines, dtype=float), cam)[..., :2]


@dataclass
class ViewArtists:
    """The reused artists of one view in one axes; ``update`` redraws a frame without new artists."""

    ax: Axes
    cam: np.ndarray  # (3, 3)
    triangles: np.ndarray  # (M, 3) int
    cloth: PolyCollection
    arms: list[tuple[LineCollection, LineCollection]]  # per arm: (outline, fill)

    def set_scale(self) -> None:
        """Capsule line widths in points from the axes' drawn scale (call after the first draw)."""
        x0, x1 = self.ax.get_xlim()
        px_per_m = self.ax.get_window_extent().width / (x1 - x0)
        pt = np.asarray(LINK_DIAMETER) * px_per_m * 72.0 / self.ax.get_figure(root=True).dpi
        for outline, fill in self.arms:
            outline.set_linewidths(pt + 1.0)
            fill.set_linewidths(pt)

    def update(self, cloth_w: np.ndarray, arms_w: np.ndarray) -> None:
        """Draw cloth_w (N, 3) [m] and arms_w (2, 10, 3) [m] world."""
        tri_w = cloth_w[self.triangles]  # (M, 3, 3)
        area2 = np.linalg.norm(np.cross(tri_w[:, 1] - tri_w[:, 0], tri_w[:, 2] - tri_w[:, 0]), axis=1)
        tri_w = tri_w[area2 > 1e-10]  # padding rows collapse to zero-area triangles
        tri_s = project(tri_w, self.cam)  # (M', 3, 3)
        order = np.argsort(-tri_s[..., 2].mean(1))  # far first
        self.cloth.set_verts(tri_s[order, :, :2])
        self.cloth.set_facecolor(shade(tri_w[order], self.cam))
        cloth_depth = tri_s[..., 2].mean() if len(tri_s) else 0.0
        for (outline, fill), pts in zip(self.arms, project(arms_w, self.cam), strict=True):
            seg = np.stack([pts[:-1, :2], pts[1:, :2]], 1)  # (9, 2, 2)
            z = 3 if pts[:, 2].mean() < cloth_depth else 1
            for k, art in enumerate((outline, fill)):
                art.set_segments(seg)
                art.set_zorder(z + 0.1 * k)


def make_view(ax: Axes, view: str, triangles: torch.Tensor, bounds: np.ndarray) -> ViewArtists:
    """Set up ``ax`` for ``view``: ground, grid, and fixed limits around bounds (2, 2) [lo, hi] (screen)."""
    cam = camera(view)
    quad, grid = _ground(cam)
    ax.add_artist(_polygon(quad))
    ax.add_collection(LineCollection(grid, colors="0.72", linewidths=0.5, zorder=0.5), autolim=False)
    cloth = PolyCollection([], edgecolors="none", linewidths=0, zorder=2, antialiased=False)
    ax.add_collection(cloth, autolim=False)
    arms = []
    for colour in ARM_COLOURS:
        outline = LineCollection([], colors="0.25", capstyle="round", joinstyle="round")
        fill = LineCollection([], colors=[colour], capstyle="round", joinstyle="round")
        ax.add_collection(outline, autolim=False)
        ax.add_collection(fill, autolim=False)
        arms.append((outline, fill))
    # Autoscale to bounds only (artists are added with autolim off); "datalim" then widens one axis to
    # the box's shape at draw time, so one metre is as long in x as in y under any layout engine.
    ax.update_datalim(bounds)
    ax.margins(0.04)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_facecolor("white")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(view, fontsize=9)
    return ViewArtists(ax, cam, triangles.cpu().numpy(), cloth, arms)


def _polygon(quad: np.ndarray) -> Polygon:
    """The ground quad (4, 2) [m] screen, drawn under everything."""
    return Polygon(quad, closed=True, facecolor="0.9", edgecolor="0.6", zorder=0)


def view_bounds(view: str, points_w: np.ndarray) -> np.ndarray:
    """(2, 2) screen-space bounding box of points_w (..., 3) [m] world plus the ground near z = 0."""
    s = project(points_w.reshape(-1, 3), camera(view))[:, :2]
    lo, hi = s.min(0), s.max(0)
    if view != "top":  # keep a strip of floor under everything in oblique views
        lo[1] = min(lo[1], project(np.array([GROUND_CENTRE_X, 0.0, 0.0]), camera(view))[1] - 0.1)
    return np.stack([lo, hi])


def _check_envs(recording, envs: Sequence[int]) -> list[int]:
    e = recording.positions_w.shape[1]
    envs = [int(i) for i in envs]
    if not envs or any(not 0 <= i < e for i in envs):
        raise ValueError(f"envs must be indices in [0, {e}); got {envs}")
    return envs


def _figure(rows: int, cols: int) -> tuple[Figure, np.ndarray]:
    """An Agg figure of rows x cols panels of PANEL_PX pixels each (dpi 80)."""
    dpi = 80
    fig = Figure(figsize=(cols * PANEL_PX[0] / dpi, rows * PANEL_PX[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    fig.subplots_adjust(left=0.03, right=0.99, bottom=0.01, top=0.94, wspace=0.02, hspace=0.08)
    return fig, axes


def _writer(path: Path, fps: float):
    """An imageio writer for .mp4 (ffmpeg, H.264) or .gif (Pillow), chosen by the path's suffix."""
    import imageio.v2 as imageio

    if path.suffix.lower() == ".mp4":
        return imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=16)
    return imageio.get_writer(path, mode="I", duration=1000.0 / fps, loop=0)


def render_rollout(
    recording,
    robot_cfg: RobotCfg,
    path: str | Path,
    *,
    envs: Sequence[int] = (0,),
    fps: float = 30,
    views: Sequence[str] = ("side", "top"),
    triangles: torch.Tensor,
    progress: bool = True,
) -> Path:
    """Write one video frame per recorded frame: a row per env in ``envs``, a column per view.

    ``recording`` is ``FlingEnv.recording``; ``triangles`` (M, 3) is
    ``grid_triangles(N // cols, cols)``. For real-time playback pick ``record_every`` so that
    ``fps * record_every * frame_dt == 1`` (e.g. 30 fps, every 4th frame at 120 Hz).
    """
    path = Path(path)
    if path.suffix.lower() not in (".mp4", ".gif"):
        raise ValueError(f"video path must end in .mp4 or .gif; got {path.name!r}")
    envs = _check_envs(recording, envs)
    for v in views:
        camera(v)  # a bad view name fails here, before a file is opened
    cloth = recording.positions_w[:, envs].cpu().numpy().astype(float)  # (F, e, N, 3)
    arms = arm_points(recording.q[:, envs], robot_cfg)  # (F, e, 2, 10, 3)
    t = recording.t.cpu().numpy()
    scene_pts = np.concatenate([cloth.reshape(-1, 3), arms.reshape(-1, 3)])  # all frames: fixed camera
    fig, axes = _figure(len(envs), len(views))
    artists = [
        [make_view(axes[r, c], v, triangles, view_bounds(v, scene_pts)) for c, v in enumerate(views)]
        for r in range(len(envs))
    ]
    fig.canvas.draw()
    for a in (a for row in artists for a in row):
        a.set_scale()
    label = axes[0, 0].text(0.02, 0.97, "", transform=axes[0, 0].transAxes, va="top", fontsize=10, zorder=5)
    for r, e in enumerate(envs):
        axes[r, 0].set_ylabel(f"env {e}", fontsize=9)
    with atomic_output(path) as tmp, _writer(tmp, fps) as writer:  # no half video under ``path``
        for f in tqdm(range(len(t)), desc=f"render {path.name}", unit="frame", disable=not progress):
            for r, row in enumerate(artists):
                for a in row:
                    a.update(cloth[f, r], arms[f, r])
            label.set_text(f"t = {t[f]:.2f} s")
            fig.canvas.draw()
            writer.append_data(np.asarray(fig.canvas.buffer_rgba())[..., :3])
    return path


def draw_frame(
    ax: Axes,
    view: str,
    cloth_w: torch.Tensor,
    q: torch.Tensor,
    robot_cfg: RobotCfg,
    triangles: torch.Tensor,
    bounds: np.ndarray | None = None,
) -> ViewArtists:
    """One still of cloth_w (N, 3) [m] and both arms at q (14,) [rad] in ``ax`` (for figures).

    bounds (2, 2) default to this frame's own extent. Call ``set_scale`` on the result once the
    figure's layout is final (after a canvas draw), so the capsules get their true widths.
    """
    cloth = cloth_w.cpu().numpy().astype(float)
    arms = arm_points(q, robot_cfg)  # (2, 10, 3)
    if bounds is None:
        bounds = view_bounds(view, np.concatenate([cloth, arms.reshape(-1, 3)]))
    art = make_view(ax, view, triangles, bounds)
    art.update(cloth, arms)
    return art
