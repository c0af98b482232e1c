"""``clothfling bench`` section ``landing``: a released cloth's landing under solver refinement.

The swing scene's 0.7 m cloth (``bench.swing``: 1 s of 1 Hz swing, then released at 0.9 m) is
followed for ``LANDING_S`` after the release on each solver setting of ``LANDING_RUNS``, sampling the
coverage, overlap, mean height and peak speed every 0.25 s. It answers which backend's landing is
physically right: a landed cloth on a table with friction must keep losing energy, and a solver
whose outcome moves with its step count is not converged there.
"""

from __future__ import annotations

import torch

from clothfling.bench.fidelity import suite_metrics
from clothfling.bench.scenes import grasp_from_mid, hang, swing_mid, swing_schedule
from clothfling.config import ClothCfg, SimCfg
from clothfling.sim import make_cloth

SWING_S = 1.0
"""The swing scene's default swing before the release [s]."""
LANDING_S = 2.0
"""Followed time after the release [s]."""
SAMPLE_EVERY = 30
"""Frames between samples (0.25 s at 120 Hz)."""
LANDING_RUNS: dict[str, dict] = {
    "xpbd_16x1": {"backend": "xpbd", "substeps": 16, "iterations": 1},
    "xpbd_64x1": {"backend": "xpbd", "substeps": 64, "iterations": 1},
    "xpbd_16x4": {"backend": "xpbd", "substeps": 16, "iterations": 4},
    "vbd_8x5": {"backend": "vbd", "vbd_iterations": 5, "vbd_contact_ke": 1.0e3},
    "vbd_8x15": {"backend": "vbd", "vbd_iterations": 15, "vbd_contact_ke": 1.0e3},
    "vbd_8x5_ke1e4": {"backend": "vbd", "vbd_iterations": 5, "vbd_contact_ke": 1.0e4},
    "vbd_8x15_ke1e4": {"backend": "vbd", "vbd_iterations": 15, "vbd_contact_ke": 1.0e4},
}
"""Solver settings, each spelled out (``SimCfg`` fields: substeps x iterations per 1/120 s frame), and
VBD's contact stiffness [N/m] where it is not the default."""


def _make(run: dict, cloth_cfg: ClothCfg, device: str, lengths: torch.Tensor, grasp: torch.Tensor):
    """The backend of one ``LANDING_RUNS`` entry."""
    return make_cloth(cloth_cfg, SimCfg(device=device, **run), lengths, grasp)


def landing_run(run: dict, device: str, landing_s: float) -> list[dict]:
    """Samples after the release of one solver setting."""
    cloth_cfg = ClothCfg()
    lengths = torch.full((1,), cloth_cfg.length_max)
    dt = SimCfg().frame_dt
    grasp0 = grasp_from_mid(swing_mid(0.0, 1), cloth_cfg.width).to(device)
    cloth = _make(run, cloth_cfg, device, lengths, grasp0)
    hang(cloth, grasp0, dt)
    active = cloth.active_mask()[0]
    samples = []
    for k, target, release in swing_schedule(1, cloth_cfg.width, SWING_S, landing_s, dt):
        if release:
            cloth.set_grasped(torch.zeros(1, 2, dtype=torch.bool, device=device))
        cloth.step(target.to(device))
        after = k + 1 - round(SWING_S / dt)  # frames since the release
        if after > 0 and after % SAMPLE_EVERY == 0:
            m = suite_metrics(cloth, lengths, cloth_cfg.width)
            z = cloth.positions()[0, active, 2]  # (N,) [m]
            speed = cloth.velocities()[0, active].norm(dim=-1)  # (N,) [m/s]
            samples.append(
                {
                    "t_after_release": after * dt,
                    "coverage": float(m["coverage"][0]),
                    "coverage_projected": float(m["coverage_projected"][0]),
                    "overlap_ratio": float(m["overlap_ratio"][0]),
                    "mean_height": float(z.mean()),
                    "max_speed": float(speed.max()),
                    "mean_speed": float(speed.mean()),
                }
            )
    return samples


def landing_section(opts) -> dict:
    """Every ``LANDING_RUNS`` setting (xpbd only with ``skip_vbd``; 0.25 s with ``quick``)."""
    landing_s = 0.25 if opts.quick else LANDING_S
    runs = {n: r for n, r in LANDING_RUNS.items() if not (opts.skip_vbd and r["backend"] == "vbd")}
    return {
        "landing_s": landing_s,
        "runs": {
            name: {**run, "samples": landing_run(run, opts.device, landing_s)} for name, run in runs.items()
        },
    }


def landing_summary(res: dict) -> list[str]:
    """One line per solver setting: the last sample."""
    lines = []
    for name, r in res["runs"].items():
        s = r["samples"][-1]
        lines.append(
            f"landing {name:14s} t+{s['t_after_release']:.2f} s: coverage {s['coverage']:.3f} "
            f"projected {s['coverage_projected']:.3f} overlap {s['overlap_ratio']:.3f} "
            f"max speed {s['max_speed']:.2f} m/s"
        )
    return lines
