"""Eval results at rest: the summary as ``eval.json``, the per-cloth rows gzipped beside it.

A 500-cloth eval is 0.8 MB of JSON, nine tenths of it the ``per_cloth`` rows; the repository holds
dozens. The rows go to ``<stem>.cloths.jsonl.gz`` (one JSON object per line, gzip with no timestamp so
the same result gives the same bytes), five times smaller and exact: JSON floats round-trip bit for bit.
``read_results`` gives back the one dict ``evaluate`` returned, from either layout (older files hold
the rows inline), so nothing that reads results knows the difference.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

from clothfling.atomic import atomic_write_bytes, atomic_write_text

ROWS_KEY = "per_cloth"
ROWS_FILE_KEY = "per_cloth_file"


def rows_path(json_path: Path) -> Path:
    """Where the per-cloth rows of ``json_path`` go: ``eval.json`` -> ``eval.cloths.jsonl.gz``."""
    return json_path.with_name(f"{json_path.stem}.cloths.jsonl.gz")


def rows_bytes(rows: list[dict]) -> bytes:
    """The rows as gzipped JSON lines, byte-identical for identical rows (``mtime=0``)."""
    text = "".join(json.dumps(r, allow_nan=False) + "\n" for r in rows)
    return gzip.compress(text.encode(), compresslevel=9, mtime=0)


def save_results(result: dict, json_path: Path) -> None:
    """Write the eval data atomically: rows first, then the summary that names them (so a reader that
    finds the summary finds its rows complete)."""
    rows = rows_path(json_path)
    atomic_write_bytes(rows, rows_bytes(result[ROWS_KEY]))
    summary = {k: v for k, v in result.items() if k != ROWS_KEY} | {ROWS_FILE_KEY: rows.name}
    atomic_write_text(json_path, json.dumps(summary, indent=2))


def write_results(result: dict, json_path: Path) -> None:
    """``save_results`` and a Markdown page of Tables I and II beside them."""
    from clothfling.eval.report import eval_markdown

    save_results(result, json_path)
    atomic_write_text(json_path.with_suffix(".md"), eval_markdown(result))


def read_results(json_path: Path) -> dict:
    """The eval dict written by ``write_results`` (or an older file with its rows inline).

    Raises ValueError (bad JSON, gzip or UTF-8, a truncated file) or OSError (missing, unreadable)."""
    result = json.loads(json_path.read_text(encoding="utf-8"))
    name = result.pop(ROWS_FILE_KEY, None) if isinstance(result, dict) else None
    if name is None:
        return result
    if not isinstance(name, str) or Path(name).name != name:
        raise ValueError(f"{json_path}: {ROWS_FILE_KEY} = {name!r}; allowed a file name beside it")
    try:
        text = gzip.decompress((json_path.parent / name).read_bytes()).decode("utf-8")
    except (EOFError, gzip.BadGzipFile) as err:
        raise ValueError(f"{json_path.parent / name} is truncated or not gzip ({err})") from err
    return result | {ROWS_KEY: [json.loads(line) for line in text.splitlines()]}


__all__ = ["read_results", "rows_path", "save_results", "write_results"]
