"""Progress bars of the long commands (eval, report, export, bench): on when stderr is a terminal,
off with a command's ``--no-progress`` (``set_enabled``), so logs and pipes get no bar noise."""

from __future__ import annotations

import sys

from tqdm import tqdm

_STATE = {"enabled": True}


def set_enabled(on: bool) -> None:
    """Whether later bars show (the CLI's ``--no-progress`` turns them off)."""
    _STATE["enabled"] = on


def bar(total: int, desc: str, unit: str) -> tqdm:
    """A bar to ``update`` by hand; shown only when enabled and stderr is a terminal."""
    show = _STATE["enabled"] and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit=unit, disable=not show, leave=False)
