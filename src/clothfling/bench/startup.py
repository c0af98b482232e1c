"""``clothfling bench`` section ``startup``: how long the CLI takes to answer ``--help``.

A user's first contact with the tool is its help; it used to take ~5-9 s (torch imported at the top of
the CLI). Timed as whole fresh processes (the import is the cost), the median of ``REPEATS`` runs each,
so one slow start from a cold page cache does not decide it.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

REPEATS = 5
COMMANDS = (("--help",), ("train", "--help"), ("eval", "--help"))


def _seconds(args: tuple[str, ...]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "clothfling.cli", *args], capture_output=True, check=True)
    return time.perf_counter() - start


def startup_section(opts) -> dict:
    """Median and max wall seconds of each help command, and of a bare interpreter for scale."""
    repeats = 2 if opts.quick else REPEATS
    rows = {}
    for args in COMMANDS:
        times = [_seconds(args) for _ in range(repeats)]
        rows[" ".join(args)] = {"median_s": statistics.median(times), "max_s": max(times)}
    bare = [_time_bare() for _ in range(repeats)]
    return {"repeats": repeats, "commands": rows, "python_alone_s": statistics.median(bare)}


def _time_bare() -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - start
