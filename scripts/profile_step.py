"""Where one 32-env ``quick`` FlingEnv.step spends its time: cloth stepping against everything else.

A tool for issue 14 item 2 (the DMP, IK, limits, probing, coverage and rewards stay under 10 % of a
step), not a test. For each action set (zero, then 0.5 * randn) it runs one step untraced, timing
``cloth.step`` and the step as a whole with both ``time.perf_counter`` (wall) and
``time.process_time`` (CPU of this process, all threads), then one step under cProfile for the top
entries. Wall shares move with the machine's load, so the non-cloth part is also given as CPU seconds:
it runs on one thread (``torch.set_num_threads(1)``, as the CLI does), so its CPU time hardly depends on
what else runs. The cloth's CPU time counts both of its threads (``sim.cpu_threads``).

``python scripts/profile_step.py [TOP]`` prints one JSON object: the load average, and per action set
the split and the TOP (default 15) cProfile entries by internal time, plus the cumulative time of the
stages (``_plan``, ``_run``, ``_terminal``).
"""

import contextlib
import cProfile
import json
import os
import pstats
import sys
import time

import torch

import clothfling
from clothfling.presets import env_preset
from clothfling.task.env import NUM_ACTIONS, FlingEnv

STAGES = ("_plan", "_run", "_terminal", "track", "time_scale", "placement_trajectory", "feasibility")


class _ClothClock:
    """Wraps ``env.cloth.step`` and sums its wall and CPU seconds."""

    def __init__(self, env: FlingEnv):
        self.wall = self.cpu = 0.0
        self.calls = 0
        inner = env.cloth.step

        def step(grasp_w: torch.Tensor) -> None:
            w, c = time.perf_counter(), time.process_time()
            inner(grasp_w)
            self.wall += time.perf_counter() - w
            self.cpu += time.process_time() - c
            self.calls += 1

        env.cloth.step = step

    def reset(self) -> None:
        self.wall = self.cpu = 0.0
        self.calls = 0


def _split(env: FlingEnv, clock: _ClothClock, actions: torch.Tensor) -> dict:
    """One untraced step: cloth and non-cloth seconds (wall and CPU) and shares."""
    clock.reset()
    w, c = time.perf_counter(), time.process_time()
    env.step(actions)
    wall, cpu = time.perf_counter() - w, time.process_time() - c
    rest_wall, rest_cpu = wall - clock.wall, cpu - clock.cpu
    return {
        "step_wall_s": round(wall, 3),
        "cloth_frames": clock.calls,
        "cloth_wall_s": round(clock.wall, 3),
        "cloth_cpu_s": round(clock.cpu, 3),
        "non_cloth_wall_s": round(rest_wall, 3),
        "non_cloth_cpu_s": round(rest_cpu, 3),
        "non_cloth_wall_share": round(rest_wall / wall, 4),
    }


def _profile(env: FlingEnv, actions: torch.Tensor, top: int) -> dict:
    """One step under cProfile, timed in process CPU seconds: the top entries by internal time and the
    stages' cumulative time. A CPU clock keeps other processes' load out of the entries; the cloth's
    worker threads' CPU shows up in the main thread's lock wait (``acquire``) while it waits for them."""
    prof = cProfile.Profile(time.process_time)
    prof.enable()
    env.step(actions)
    prof.disable()
    stats = pstats.Stats(prof).stats  # {(file, line, name): (cc, nc, tottime, cumtime, callers)}
    total = sum(v[2] for v in stats.values())
    rows = sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]
    entries = [
        {
            "fn": f"{os.path.basename(k[0])}:{k[1]}({k[2]})",
            "calls": v[1],
            "tottime_s": round(v[2], 4),
            "cumtime_s": round(v[3], 4),
        }
        for k, v in rows
    ]
    stages = {}
    for k, v in stats.items():
        if k[2] in STAGES and "clothfling" in k[0]:
            stages[f"{os.path.basename(k[0])}:{k[2]}"] = round(v[3], 4)
    return {"profiled_total_s": round(total, 3), "stages_cumtime_s": stages, "top_tottime": entries}


def main() -> None:
    torch.set_num_threads(1)  # as the CLI does on the CPU
    top = int(sys.argv[1]) if len(sys.argv) > 1 else 15
    cfg = env_preset("quick")
    out = {"src": clothfling.__file__, "loadavg_before": os.getloadavg(), "cpus": os.cpu_count()}
    out["cloth_threads"] = cfg.sim.cpu_threads
    # Warp's and numba's messages go to stderr, so stdout is the JSON alone; the runner steps the env
    # under inference mode, so this does too.
    with contextlib.redirect_stdout(sys.stderr), torch.inference_mode():
        env = FlingEnv(cfg)
        zero = torch.zeros(cfg.num_envs, NUM_ACTIONS)
        env.step(zero)  # warm-up: kernels compiled or loaded
        clock = _ClothClock(env)
        rand = 0.5 * torch.randn(cfg.num_envs, NUM_ACTIONS, generator=torch.Generator().manual_seed(0))
        for name, actions in (("zero", zero), ("random", rand)):
            split = _split(env, clock, actions)
            # On a quiet machine the cloth's threads each have a core and the rest runs on one thread.
            quiet_wall = split["non_cloth_cpu_s"] + split["cloth_cpu_s"] / max(1, cfg.sim.cpu_threads)
            split["non_cloth_share_quiet_estimate"] = round(split["non_cloth_cpu_s"] / quiet_wall, 4)
            out[name] = {"split": split, "profile": _profile(env, actions, top)}
    out["loadavg_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
