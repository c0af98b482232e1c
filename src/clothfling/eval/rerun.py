"""A rollout as a Rerun recording (.rrd): scrub the fling in the Rerun viewer (``rerun PATH``).

Per env ``e`` (entity ``env_<e>``, shifted by ``ENV_SPACING`` along world y so that the cloths do not
overlap): the ground as a static quad, the cloth mesh at every recorded frame, both TCPs per frame and
their whole paths, and the episode's reward terms (raw and weighted), total and coverage as scalars
at the episode's last frame (they are terminal rewards). Timeline ``time`` [s] from the placement's
start. World frame, metres. ``rerun-sdk`` is an optional extra (``pip install clothfling[rerun]``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clothfling.atomic import atomic_write_bytes
from clothfling.config import ConfigError

ENV_SPACING = 2.0
"""World-y offset between envs in the recording [m]."""
GROUND_HALF = (1.2, 0.9)
"""Half extent of each env's ground quad in x and y [m], around (0.4, 0) (the landing zone)."""
TCP_COLOURS = ((230, 90, 40), (40, 120, 230))


def require_rerun():
    """The rerun module, or a one-line error saying how to get it."""
    try:
        import rerun as rr
    except ImportError as err:
        raise ConfigError("--rrd needs the rerun SDK: pip install 'clothfling[rerun]' (rerun-sdk)") from err
    return rr


def _ground(rr, rec, e: int) -> None:
    hx, hy = GROUND_HALF
    v = np.array([[0.4 - hx, -hy, 0], [0.4 + hx, -hy, 0], [0.4 + hx, hy, 0], [0.4 - hx, hy, 0]], np.float32)
    rec.log(
        f"env_{e}/ground",
        rr.Mesh3D(
            vertex_positions=v, triangle_indices=[[0, 1, 2], [0, 2, 3]], vertex_colors=[[90, 90, 90]] * 4
        ),
        static=True,
    )


def _episode(rr, rec, e: int, env) -> None:
    """Static parts, then the cloth and TCPs per recorded frame, then the terminal scalars of env e."""
    r = env.recording
    rec.log(f"env_{e}", rr.Transform3D(translation=[0.0, ENV_SPACING * e, 0.0]), static=True)
    _ground(rr, rec, e)
    tcp = r.tcp_w[:, e].double().cpu().numpy()  # (F, 2, 3) [m]
    for arm in range(2):
        rec.log(
            f"env_{e}/tcp_path/arm{arm + 1}",
            rr.LineStrips3D([tcp[:, arm]], colors=[TCP_COLOURS[arm]]),
            static=True,
        )
    tris = env.triangles.cpu().numpy().astype(np.uint32)  # (F3, 3)
    pos = r.positions_w[:, e].float().cpu().numpy()  # (F, N, 3) [m]
    for f, t in enumerate(r.t.tolist()):
        rec.set_time("time", duration=t)
        rec.log(f"env_{e}/cloth", rr.Mesh3D(vertex_positions=pos[f], triangle_indices=tris))
        rec.log(f"env_{e}/tcp", rr.Points3D(tcp[f], colors=TCP_COLOURS, radii=0.01))
    for name, v in terminal_values(env).items():
        rec.log(f"env_{e}/{name}", rr.Scalars(float(v[e])))


def terminal_values(env) -> dict:
    """Scalar entity (under env_<e>/) -> (E,) values: reward terms raw and weighted, total, coverage."""
    last = env.last
    values = {f"reward/{k}": v for k, v in last.terms.items()}
    values |= {f"reward/{k}_weighted": v for k, v in last.weighted.items()}
    return values | {"reward/total": last.total, "coverage/height_aware": last.coverage_height_aware}


def write_rrd(env, path: Path, application_id: str = "clothfling") -> Path:
    """Write the last recorded episode of ``env`` (``FlingEnv`` with ``record_every > 0``) to ``path``.

    The recording is built in memory and written atomically, so a killed run leaves no half file.
    """
    rr = require_rerun()
    if env.recording is None or env.last is None:
        raise ValueError("env has no recorded episode: set env.record_every > 0 before step()")
    rec = rr.RecordingStream(application_id, recording_id=path.stem)
    memory = rec.memory_recording()
    for e in range(env.num_envs):
        _episode(rr, rec, e, env)
    rec.flush()
    atomic_write_bytes(path, memory.drain_as_bytes())
    return path


__all__ = ["ENV_SPACING", "require_rerun", "terminal_values", "write_rrd"]
