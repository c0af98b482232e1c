#!/usr/bin/env bash
# The final numbers of docs/benchmarks.md's "Peers" and "How far from the machine's limit": run on a
# quiet machine (nothing else running), with the peer engines installed (pip install -e '.[peers]').
#
#   bash scripts/peers_bench.sh [OUT_DIR]     (default docs/data)
#
# Writes OUT_DIR/bench_peers.json (clothfling bench --sections peers: every row at 1 and 8 envs, the
# full swing scene; ~1 h on 2 cores, most of it Newton VBD and Style3D) and OUT_DIR/roofline.json
# (scripts/roofline.py: the 16-env numba frame against the cores' ceilings), then prints the docs'
# Markdown of both (scripts/peers_table.py) to paste where docs/benchmarks.md's marker comments stand.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-docs/data}"
mkdir -p "$out"
python - <<'PY'
import importlib.util, sys
missing = [p for p in ("mujoco", "genesis") if importlib.util.find_spec(p) is None]
if missing:
    print(f"peers_bench.sh: {missing} not installed; their rows will be skipped "
          "(pip install -e '.[peers]' to run them)", file=sys.stderr)
PY
uptime
clothfling bench --sections peers --json "$out/bench_peers.json" --no-progress
python scripts/roofline.py --json "$out/roofline.json"
uptime
python scripts/peers_table.py "$out/bench_peers.json"
echo
python scripts/peers_table.py --roofline "$out/roofline.json"
