#!/usr/bin/env bash
# Episodes/s of two checkouts side by side: A on core 0 and B on core 1 at once, one cloth thread each,
# then the cores swapped; ROUNDS times. On a shared VM consecutive runs drift by up to ~20 %, and two
# processes that run at the same time drift together, so B/A is steadier than alternating runs.
# usage: scripts/episodes_paired.sh A_TREE B_TREE [ROUNDS [A_OVERRIDES [B_OVERRIDES]]]
#   trees: git worktrees (see episodes_per_s.py); overrides: its JSON, default '{"cpu_threads": 1}',
#   e.g. '{"cpu_threads": 1, "limits": "off"}' for the same placements as a tree without env.limits.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
a=$1 b=$2 rounds=${3:-2}
oa=${4:-'{"cpu_threads": 1}'} ob=${5:-'{"cpu_threads": 1}'}
out=$(mktemp -d)
for _ in $(seq "$rounds"); do
  for cores in "0 1" "1 0"; do
    read -r ca cb <<< "$cores"
    PYTHONPATH=$a/src taskset -c "$ca" python "$here/episodes_per_s.py" "$oa" --repeat 3 2>/dev/null | tail -1 > "$out/a.json" &
    PYTHONPATH=$b/src taskset -c "$cb" python "$here/episodes_per_s.py" "$ob" --repeat 3 2>/dev/null | tail -1 > "$out/b.json" &
    wait
    python3 - "$out" "$ca" "$cb" <<'PY'
import json, sys
d, ca, cb = sys.argv[1:]
a, b = (json.load(open(f"{d}/{k}.json")) for k in "ab")
za, ra = a["zero"]["episodes_per_s"], a["random"]["episodes_per_s"]
zb, rb = b["zero"]["episodes_per_s"], b["random"]["episodes_per_s"]
print(f"A core {ca}: {za} / {ra}  B core {cb}: {zb} / {rb}  B/A zero {zb / za:.3f} random {rb / ra:.3f}")
PY
  done
done
rm -r "$out"
