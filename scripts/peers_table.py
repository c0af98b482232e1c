"""The Markdown tables of docs/benchmarks.md's "Peers" and "How far from the machine's limit".

    python scripts/peers_table.py docs/data/bench_peers.json       (the peers table)
    python scripts/peers_table.py --roofline docs/data/roofline.json   (the roofline paragraph and table)

Prints Markdown to paste where the docs' marker comments stand; the figures come only from the JSON
(``clothfling.bench.peers.tables``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from clothfling.bench.peers.tables import peers_table, roofline_table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json", type=Path, help="bench_peers.json, or roofline.json with --roofline")
    ap.add_argument("--roofline", action="store_true", help="the JSON is scripts/roofline.py's")
    args = ap.parse_args()
    res = json.loads(args.json.read_text())
    print(roofline_table(res) if args.roofline else peers_table(res))


if __name__ == "__main__":
    main()
