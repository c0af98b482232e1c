"""``clothfling bench``: throughput and physics-quality figures as JSON (never timed assertions).

Sections are pluggable: ``SECTIONS`` maps a name to ``fn(opts) -> dict``; later layers (motion, env)
register theirs with ``register``. ``cloth`` is the engine issue's scene on both backends side by
side; ``fidelity`` is issue 6's scripted motion suite, reporting coverage and its diagnostics.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal

from clothfling import progress
from clothfling.atomic import atomic_write_text
from clothfling.bench.fidelity import (
    convergence_section,
    convergence_summary,
    fidelity_section,
    fidelity_summary,
)
from clothfling.bench.host import host_info
from clothfling.bench.peers import ROWS as PEER_ROWS
from clothfling.bench.peers import peers_section
from clothfling.bench.scenes import HANG_Z, TIME_SCALES, motion_suite
from clothfling.bench.startup import startup_section
from clothfling.bench.swing import swing_scene
from clothfling.config import (
    ClothCfg,
    ConfigError,
    SimCfg,
    check_choice,
    check_device,
    check_range,
)
from clothfling.presets import PRESETS


@dataclass(frozen=True)
class BenchOpts:
    """What to measure and where."""

    device: str = "cpu"
    """Device of the xpbd backend (VBD runs on the same device)."""
    envs: int = 8
    """Envs of the side-by-side scene."""
    big_envs: int = 64
    """Envs of the xpbd-alone run."""
    swing_s: float = 1.0
    """Swing phase [s] (1 Hz, 15 cm in x and z)."""
    settle_s: float = 1.0
    """Release-and-settle phase [s]."""
    skip_vbd: bool = False
    """Run the xpbd backend only."""
    vbd_material: Literal["springs", "neo-hookean"] = "springs"
    """VBD constitutive model (``sim.vbd``)."""
    vbd_iterations: int = 5
    """VBD iterations per substep."""
    vbd_substeps: int = 8
    """VBD substeps per frame."""
    vbd_contact_ke: float = 1.0e4
    """VBD contact penalty stiffness [N/m] (``SimCfg.vbd_contact_ke``)."""
    motions: tuple[str, ...] = ()
    """Fidelity suite motions to run (empty: all six)."""
    time_scales: tuple[float, ...] = TIME_SCALES
    """Fidelity ensemble's execution-time factors; must contain 1.0 (the nominal run)."""
    sections: tuple[str, ...] = ("cloth", "fidelity")
    """Sections to run, in order."""
    vbd_reference: tuple[str, ...] = ()
    """Fidelity JSON files of earlier runs whose VBD results stand in for running VBD again (the VBD
    backend does not change when xpbd does); their suite settings must match this run's."""
    workers: int = 1
    """Processes for the fidelity suite (each runs whole motions; Warp CPU kernels are 1-thread)."""
    difficulty_objective: Literal["coverage", "reward"] = "coverage"
    """What the ``difficulty`` searches maximise: height-aware coverage, or the paper's r_T (Eq. 16,
    with the safety penalty), which is what the policy is trained on."""
    difficulty_weight_blocks: int = 0
    """Blocks of RBF weights per axis the ``difficulty`` searches also vary (0: straight start-to-goal
    lines, the zero-weight placements)."""
    frontier_weight_blocks: int = 4
    """Blocks of RBF weights per axis the ``frontier`` searches vary (``bench.frontier``)."""
    frontier_preset: str = "fling"
    """Preset whose env (DMP box, limits) the ``frontier`` searches run in."""
    frontier_state: Path | None = None
    """File where the ``frontier`` saves each finished CEM generation; a re-run resumes from it."""
    frontier_init: Path | None = None
    """A trained run folder: the ``frontier`` searches around its policy's action on each length
    (in its env, not ``frontier_preset``'s), so the frontier starts where the policy is."""
    frontier_targets: tuple[float, ...] | None = None
    """Corner-x targets [m] of the ``frontier``'s coverage searches (None: ``bench.frontier.TARGETS``)."""
    frontier_fling_targets: tuple[float, ...] = (0.0,)
    """Corner-x targets [m] of its fling searches: each wants the fling flag first, then coverage at
    that corner-x (0: anywhere)."""
    frontier_generations: int = 8
    frontier_population: int = 16
    """Generations, and candidates per generation of each (target, length) search."""
    frontier_search: Literal["cem", "cmaes"] = "cem"
    """The ``frontier``'s search: cross-entropy (cem) or CMA-ES (cmaes, the ``cmaes`` library)."""
    frontier_seed: int = 0
    """Seed of the ``frontier``'s search draws (two seeds say how much of a frontier is luck)."""
    frontier_air: Literal["off", "drag-lift"] | None = None
    frontier_limits: Literal["time-scale", "velocity", "off"] | None = None
    """The ``frontier``'s physics, overriding its preset's ``cloth.air`` and ``env.limits`` (None: keep)."""
    probe_air: Literal["off", "drag-lift"] | None = None
    """The ``probe_material`` section's ``cloth.air`` (None: the ``variety`` preset's, drag-lift): the
    probe regression in the paper's physics (off) or in the one the lay-down ablation was made in."""
    peers: tuple[str, ...] = ()
    """Rows of the ``peers`` section to run (empty: all of ``bench.peers.ROWS``)."""
    quick: bool = False
    """Tiny sizes for a smoke run: 2 envs, 0.1 s phases, two suite motions on one length."""

    def __post_init__(self) -> None:
        check_device("bench.device", self.device)
        check_range("bench.envs", self.envs, 1, 1 << 20)
        check_range("bench.big_envs", self.big_envs, 1, 1 << 20)
        check_range("bench.swing_s", self.swing_s, 0.0, 60.0, lo_open=True)
        check_range("bench.settle_s", self.settle_s, 0.0, 60.0)
        for name in self.sections:
            check_choice("bench.sections", name, tuple(SECTIONS))
        check_range("bench.workers", self.workers, 1, 256)
        check_range("bench.vbd_iterations", self.vbd_iterations, 1, 1000)
        check_range("bench.vbd_contact_ke", self.vbd_contact_ke, 0.0, 1e9, lo_open=True)
        check_range("bench.vbd_substeps", self.vbd_substeps, 1, 1000)
        names = [m.name for m in motion_suite()]
        for name in self.motions:
            check_choice("bench.motions", name, tuple(names))
        if 1.0 not in self.time_scales or any(not 0.5 <= s <= 2.0 for s in self.time_scales):
            raise ConfigError(f"bench.time_scales = {self.time_scales}: each in [0.5, 2], and 1.0 among them")
        check_choice("bench.vbd_material", self.vbd_material, ("springs", "neo-hookean"))
        check_choice("bench.difficulty_objective", self.difficulty_objective, ("coverage", "reward"))
        check_range("bench.difficulty_weight_blocks", self.difficulty_weight_blocks, 0, 25)
        check_range("bench.frontier_weight_blocks", self.frontier_weight_blocks, 0, 25)
        check_choice("bench.frontier_preset", self.frontier_preset, PRESETS)
        check_range("bench.frontier_generations", self.frontier_generations, 1, 1000)
        check_range("bench.frontier_population", self.frontier_population, 4, 4096)
        check_choice("bench.frontier_search", self.frontier_search, ("cem", "cmaes"))
        check_range("bench.frontier_seed", self.frontier_seed, 0, 2**31 - 1)
        for row in self.peers:
            check_choice("bench.peers", row, tuple(PEER_ROWS))
        for x in (*(self.frontier_targets or ()), *self.frontier_fling_targets):
            check_range("bench.frontier_targets", x, 0.0, 1.5)

    def backends(self) -> list[str]:
        """The cloth backends to compare."""
        return ["xpbd"] if self.skip_vbd else ["xpbd", "vbd"]

    def sim(self, backend: str) -> SimCfg:
        """The default ``SimCfg`` of ``backend`` with this run's device and VBD settings."""
        return SimCfg(
            backend=backend,
            device=self.device,
            vbd_material=self.vbd_material,
            vbd_iterations=self.vbd_iterations,
            vbd_substeps=self.vbd_substeps,
            vbd_contact_ke=self.vbd_contact_ke,
        )

    def resolved(self) -> BenchOpts:
        """The options a ``quick`` run actually uses."""
        if not self.quick:
            return self
        return replace(
            self, envs=min(self.envs, 2), big_envs=min(self.big_envs, 4), swing_s=0.1, settle_s=0.1
        )


def cloth_section(opts: BenchOpts) -> dict:
    """Both backends on the same scene, the xpbd/vbd speed ratio, and xpbd alone at ``big_envs``."""
    backends = {name: swing_scene(name, opts.envs, opts) for name in opts.backends()}
    out: dict = {
        "scene": {"length": 0.7, "hang_z": HANG_Z, "swing_s": opts.swing_s, "settle_s": opts.settle_s}
    }
    out["backends"] = backends
    if "vbd" in backends:
        ratio = backends["vbd"]["s_per_sim_s_per_env"] / backends["xpbd"]["s_per_sim_s_per_env"]
        out["speedup_xpbd_vs_vbd"] = ratio
    out["xpbd_big"] = swing_scene("xpbd", opts.big_envs, opts)
    return out


FEATURES = {
    "bare": {"air_density": 0.0, "self_contact": False},
    "air": {"self_contact": False},
    "air+self_contact": {},
}
"""Fidelity features switched on one by one (ClothCfg overrides) for the ``features`` section."""


def features_section(opts: BenchOpts) -> dict:
    """Cost of each fidelity feature: the swing scene on xpbd with air / self-contact off and on."""
    runs = {
        name: swing_scene("xpbd", opts.envs, opts, replace(ClothCfg(), **kw)) for name, kw in FEATURES.items()
    }
    base = runs["bare"]["s_per_sim_s_per_env"]
    return {"runs": runs, "cost_vs_bare": {n: r["s_per_sim_s_per_env"] / base for n, r in runs.items()}}


def _task_sections() -> dict[str, Callable[[BenchOpts], dict]]:
    from clothfling.bench.ceiling import speed_ceiling_section
    from clothfling.bench.difficulty import difficulty_section
    from clothfling.bench.distributed import distributed_section
    from clothfling.bench.frontier import frontier_section
    from clothfling.bench.landing import landing_section
    from clothfling.bench.materials import materials_section, probe_material_section
    from clothfling.bench.task import env_section, motion_section

    return {
        "motion": motion_section,
        "env": env_section,
        "difficulty": difficulty_section,
        "frontier": frontier_section,
        "speed_ceiling": speed_ceiling_section,
        "landing": landing_section,
        "materials": materials_section,
        "probe_material": probe_material_section,
        "distributed": distributed_section,
        **_gpu_sections(),
    }


def _gpu_sections() -> dict[str, Callable[[BenchOpts], dict]]:
    from clothfling.bench.gpu import block_parity_section, gpu_env_section, gpu_section

    return {"gpu": gpu_section, "gpu_env": gpu_env_section, "block_parity": block_parity_section}


SECTIONS: dict[str, Callable[[BenchOpts], dict]] = {
    "cloth": cloth_section,
    "fidelity": fidelity_section,
    "convergence": convergence_section,
    "features": features_section,
    "startup": startup_section,
    "peers": peers_section,
    **_task_sections(),
}


def register(name: str, fn: Callable[[BenchOpts], dict]) -> None:
    """Add a bench section (the motion and env layers call this)."""
    SECTIONS[name] = fn


def summary(results: dict) -> str:
    """A few human-readable lines."""
    from clothfling.bench.materials import materials_summary

    lines = []
    cloth = results.get("cloth")
    if cloth:
        for name, r in cloth["backends"].items():
            lines.append(
                f"{name:5s} {r['envs']:5d} envs  {r['s_per_sim_s_per_env']:.4f} s/sim-s/env  "
                f"{r['env_frames_per_s']:.0f} env-frames/s  stretch {r['max_stretch_pinned']:.3f}  "
                f"h {r['final_mean_height']:.3f} m  flat {r['flat_fraction']:.2f}  "
                f"compile {r['compile_s']:.1f} s"
            )
        big = cloth["xpbd_big"]
        lines.append(f"xpbd  {big['envs']:5d} envs  {big['env_frames_per_s']:.0f} env-frames/s")
        if "speedup_xpbd_vs_vbd" in cloth:
            lines.append(f"speed-up xpbd vs vbd: {cloth['speedup_xpbd_vs_vbd']:.1f}x")
    if results.get("peers"):
        from clothfling.bench.peers import peers_summary

        lines += peers_summary(results["peers"])
    if results.get("distributed"):
        from clothfling.bench.distributed import distributed_summary

        lines += distributed_summary(results["distributed"])
    for args, r in results.get("startup", {}).get("commands", {}).items():
        lines.append(f"clothfling {args}: {r['median_s']:.2f} s (median), {r['max_s']:.2f} s (max)")
    if results.get("fidelity"):
        lines += fidelity_summary(results["fidelity"])
    if results.get("convergence"):
        lines += convergence_summary(results["convergence"])
    if results.get("landing"):
        from clothfling.bench.landing import landing_summary

        lines += landing_summary(results["landing"])
    for name, r in results.get("features", {}).get("runs", {}).items():
        lines.append(f"xpbd {name:17s} {r['s_per_sim_s_per_env']:.4f} s/sim-s/env")
    for r in results.get("motion", {}).get("runs", []):
        lines.append(
            f"motion {r['envs']:5d} envs x {r['steps']} steps: "
            f"DMP {r['dmp_ms']:.0f} ms, IK {r['ik_ms']:.0f} ms"
        )
    diff = results.get("difficulty")
    if diff:
        lines.append(
            f"difficulty ({diff['objective']}): best fixed action coverage {diff['best_fixed_mean']:.3f} "
            f"(spread {diff['best_fixed_spread']:.3f}, r_T {diff['best_fixed_reward_mean']:.2f}), "
            f"length-aware {diff['length_aware_mean']:.3f} (r_T {diff['length_aware_reward_mean']:.2f})"
        )
        near = diff["near_suite"]
        lines.append(
            f"difficulty near the suite lengths: fixed coverage {near['fixed_coverage']:.3f} (r_T "
            f"{near['fixed_reward']:.2f}), length-aware {near['length_aware_coverage']:.3f} "
            f"(r_T {near['length_aware_reward']:.2f})"
        )
    for per in results.get("frontier", {}).get("lengths", []):
        pts = [
            f"{b:.2f}: {v:.2f}"
            for b, v in zip(results["frontier"]["bins"], per["rescored"], strict=True)
            if v
        ]
        lines.append(
            f"frontier L = {per['length']:.3f} m, re-scored coverage at corner-x >= " + ", ".join(pts)
        )
    ceil = results.get("speed_ceiling")
    if ceil:
        top = ceil["max_m_per_s"]
        lines.append(
            f"speed ceiling ({ceil['model']}, {ceil['preset']} box): fastest forward TCP within the joint "
            f"velocity limits {top['level']:.2f} m/s level, {top['free_vz']:.2f} with v_z free"
        )
    lines += materials_summary(results)
    env = results.get("env")
    if env:
        lines.append(
            f"env {env['envs']} envs: {env['episodes_per_s']:.2f} episodes/s, {env['env_frames_per_s']:.0f} "
            f"env-frames/s, cloth {env['cloth_share'] * 100:.1f} % / "
            f"motion {env['motion_share'] * 100:.1f} % of wall"
        )
    return "\n".join(lines)


def run(opts: BenchOpts, json_path: str | None = None) -> dict:
    """Run the chosen sections, write JSON atomically if asked, print a summary; return the results.

    Warp's start-up output is the CLI's to silence (``cli.errors.quiet_libraries``, ``--verbose``)."""
    opts = opts.resolved()
    # the host and the defaults every section starts from: what and where a JSON measured
    results: dict = {"host": host_info()}
    results["defaults"] = {"sim": asdict(opts.sim("xpbd")), "cloth": asdict(ClothCfg())}
    shown = progress.bar(len(opts.sections), "bench", "section")
    for name in opts.sections:  # write after every section, so a long run keeps what it finished
        shown.set_postfix_str(name)
        results[name] = SECTIONS[name](opts)
        shown.update()
        if json_path:
            atomic_write_text(Path(json_path), json.dumps(results, indent=2))
            if name == "frontier":
                from clothfling.bench.frontier import plot_frontier

                png = plot_frontier(results[name], Path(json_path).with_suffix(".frontier.png"))
                print(f"clothfling: wrote {png}")
        shown.write(summary({name: results[name]}))
    shown.close()
    return results
