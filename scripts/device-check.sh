#!/usr/bin/env bash
# Device check of the block-per-env cloth kernel (issue 14, items 3-4), under 8 minutes on one GPU:
#   1. the CUDA tests (pytest -m gpu),
#   2. `clothfling bench --sections gpu gpu_env` at 256, 1,024, 4,096 and 16,384 envs: env-frames/s of
#      the cloth step (env-thread and block kernel, per-frame and episode graph) and of whole FlingEnv
#      episodes on the block kernel,
#   3. a torchrun smoke run of distributed training (issue 36): 1 rank, and 2 ranks where 2 GPUs are
#      lent (NCCL; gloo ranks on the CPU otherwise), ci preset, 3 iterations, 60 s each,
#   4. summary.json: the best block env-frames/s per size against the goal (>= 1e6 at >= 4,096 envs).
# Writes everything under $OUT (default results/device). Every step has its own time limit, so a slow
# size loses only its own numbers; the budget below sums to < 8 min with compile time included.
# Without CUDA it runs the same steps on the CPU at tiny sizes (--quick), a check of the script itself.
#
# usage: scripts/device-check.sh [--cpu]      (--cpu: force the CPU fallback)
set -uo pipefail

cd "$(dirname "$0")/.."
OUT="${OUT:-results/device}"
mkdir -p "$OUT"
if [ -f .venv/bin/activate ] && [ -z "${VIRTUAL_ENV:-}" ]; then
    . .venv/bin/activate
fi
export WARP_CACHE_PATH="${WARP_CACHE_PATH:-$PWD/.warp_cache}"  # the same cache as the tests

if [ "${1:-}" != "--cpu" ] && python -c "import warp as wp, sys; wp.config.quiet = True; wp.init(); sys.exit(0 if wp.is_cuda_available() else 1)" >/dev/null 2>&1; then
    DEVICE=cuda
    SIZES=(256 1024 4096 16384)
    LIMITS=(50 50 90 110)   # [s] per size: both kernels' steps + FlingEnv episodes (compiled by the tests)
    QUICK=()
    TEST_LIMIT=150          # [s] compiles the CUDA kernels (block_dim 32 / 64 / 128) into WARP_CACHE_PATH
else
    DEVICE=cpu
    SIZES=(2)
    LIMITS=(400)
    QUICK=(--quick)
    TEST_LIMIT=60
fi
echo "device-check: device $DEVICE, sizes ${SIZES[*]}, writing $OUT"
start=$(date +%s)

# -- 0. what ran where (Warp prints its banner on stdout, so the JSON goes straight to the file)
python - "$OUT/env.json" <<'EOF' > "$OUT/env.log" 2>&1 || echo "device-check: env info failed (see $OUT/env.log)"
import json, platform, subprocess, sys
import torch, warp as wp
wp.config.quiet = True
wp.init()
info = {"warp": wp.__version__, "torch": torch.__version__, "python": platform.python_version(),
        "cuda_devices": [str(d) for d in wp.get_cuda_devices()] if wp.is_cuda_available() else []}
try:
    info["nvidia_smi"] = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True, timeout=20).stdout
except (OSError, subprocess.SubprocessError):
    info["nvidia_smi"] = None
try:
    info["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
except OSError:
    info["git_commit"] = None
with open(sys.argv[1], "w") as f:
    json.dump(info, f, indent=2)
EOF

# -- 1. the CUDA tests (skip themselves without CUDA)
timeout "$TEST_LIMIT" python -m pytest -q -m gpu --junitxml="$OUT/pytest-gpu.xml" tests/ \
    > "$OUT/pytest-gpu.log" 2>&1
echo "$?" > "$OUT/pytest-gpu.rc"
echo "device-check: gpu tests rc $(cat "$OUT/pytest-gpu.rc") ($(tail -n 1 "$OUT/pytest-gpu.log"))"

# -- 2. the bench at each size (JSON is written after each section, so a timeout keeps `gpu`)
for i in "${!SIZES[@]}"; do
    n=${SIZES[$i]}
    timeout "${LIMITS[$i]}" clothfling bench --device "$DEVICE" --sections gpu gpu_env --big-envs "$n" \
        "${QUICK[@]}" --json "$OUT/bench-gpu-$n.json" > "$OUT/bench-gpu-$n.log" 2>&1
    rc=$?
    echo "$rc" > "$OUT/bench-gpu-$n.rc"
    echo "device-check: $n envs rc $rc after $(( $(date +%s) - start )) s"
    grep -E "env-frames/s" "$OUT/bench-gpu-$n.log" | sed 's/^/    /'
done

# -- 3. torchrun smoke: the distributed path on this machine's devices
NGPU=$(python -c "import torch; print(torch.cuda.device_count())" 2>/dev/null || echo 0)
for n in 1 2; do
    if [ "$DEVICE" = cuda ] && [ "$n" -gt "$NGPU" ]; then continue; fi
    rm -rf "$OUT/torchrun-$n"
    timeout 60 python -m torch.distributed.run --standalone --nproc_per_node="$n" -m clothfling.cli train \
        --preset ci --device "$DEVICE" --iterations 3 --no-progress --out "$OUT/torchrun-$n/run" \
        > "$OUT/torchrun-$n.log" 2>&1
    echo "$?" > "$OUT/torchrun-$n.rc"
    echo "device-check: torchrun $n rank(s) rc $(cat "$OUT/torchrun-$n.rc")"
done

# -- 4. summary
python - "$OUT" "$DEVICE" "$(( $(date +%s) - start ))" "${SIZES[@]}" <<'EOF' || echo "device-check: summary failed"
import json, sys
from pathlib import Path

out, device, wall, sizes = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), [int(s) for s in sys.argv[4:]]
summary = {"device": device, "wall_s": wall, "goal_env_frames_per_s": 1.0e6, "sizes": {}}
for n in sizes:
    path, entry = out / f"bench-gpu-{n}.json", {"rc": int((out / f"bench-gpu-{n}.rc").read_text())}
    if path.exists():
        res = json.loads(path.read_text())
        runs = res.get("gpu", {}).get("runs", [])
        block = [r for r in runs if r["kernel"] == "block"]
        thread = [r for r in runs if r["kernel"] == "env-thread"]
        if block:
            best = max(block, key=lambda r: max(r["env_frames_per_s"], r.get("episode_env_frames_per_s", 0.0)))
            entry["block_best_block_dim"] = best.get("block_dim")
            entry["block_step_env_frames_per_s"] = best["env_frames_per_s"]
            entry["block_episode_graph_env_frames_per_s"] = best.get("episode_env_frames_per_s")
        if thread:
            entry["env_thread_step_env_frames_per_s"] = thread[0]["env_frames_per_s"]
        if "gpu_env" in res:
            entry["flingenv_episodes_per_s"] = res["gpu_env"]["episodes_per_s"]
            entry["flingenv_env_frames_per_s"] = res["gpu_env"]["env_frames_per_s"]
    summary["sizes"][str(n)] = entry
big = [e for n, e in summary["sizes"].items() if int(n) >= 4096 and "block_step_env_frames_per_s" in e]
summary["goal_met"] = bool(big) and all(
    max(e["block_step_env_frames_per_s"], e.get("block_episode_graph_env_frames_per_s") or 0.0) >= 1.0e6
    for e in big
)
summary["pytest_gpu_rc"] = int((out / "pytest-gpu.rc").read_text())
summary["torchrun_rc"] = {p.stem.split("-")[1]: int(p.read_text()) for p in sorted(out.glob("torchrun-*.rc"))}
(out / "summary.json").write_text(json.dumps(summary, indent=2))
print(json.dumps(summary, indent=2))
EOF
echo "device-check: done in $(( $(date +%s) - start )) s"
