"""Rank 0's run-folder side effects: metrics.csv (whole rows, trimmed on resume), TensorBoard, atomic
checkpoints and the divergence report (``divergence.json``, repeat offenders named on stderr).

A kill can cut the CSV's last row short or leave a temporary file; a resume drops rows past its
checkpoint (they are recomputed bit-identically) and removes the leftovers, so the folder always
matches its last checkpoint.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
from pathlib import Path

import torch
from tqdm import tqdm

from clothfling.atomic import atomic_torch_save, atomic_write_text, remove_temporaries
from clothfling.config import ConfigError, check_choice

METRICS_NAME = "metrics.csv"
DIVERGENCE_NAME = "divergence.json"
REPEAT_DIVERGENCE = 3
"""An env whose simulation diverged this many times is reported by id (a cloth the solver cannot hold)."""


def read_rows(path: Path) -> tuple[list[str] | None, list[dict]]:
    """(header, complete rows) of a metrics CSV; a row cut short by a kill is dropped, not an error."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        rows = []
        for r in reader:
            try:
                int(r["iteration"])
            except (TypeError, ValueError, KeyError):
                continue
            if None in r.values() or None in r:
                continue
            rows.append(r)
        return reader.fieldnames, rows


def rewrite_metrics(path: Path, upto: int) -> None:
    """Keep CSV rows of iterations < ``upto`` (a killed run's rows past its checkpoint are recomputed)."""
    if not path.is_file():
        return
    fields, rows = read_rows(path)
    keep = [r for r in rows if int(r["iteration"]) < upto]
    if fields is None or (len(keep) == len(rows) and path.read_text().endswith("\n")):
        return
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(keep)
    atomic_write_text(path, buf.getvalue())


class MetricsCsv:
    """Append-only CSV with a fixed header taken from the first row."""

    def __init__(self, path: Path):
        self.path = path
        self.fields: list[str] | None = None
        if path.is_file():
            with path.open() as f:
                self.fields = next(csv.reader(f), None)

    def write(self, row: dict[str, float]) -> None:
        new = self.fields is None
        if new:
            self.fields = list(row)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=self.fields, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow(row)
        with self.path.open("a", newline="") as f:
            f.write(buf.getvalue())  # one write: a kill leaves whole rows or a cut last row, never mixed


LOGGERS = ("tensorboard", "wandb")
"""Where training scalars go besides metrics.csv: TensorBoard events, or those and Weights & Biases."""


def make_writer(log_dir: Path, start: int, logger: str):
    """A TensorBoard ``SummaryWriter`` for ``log_dir``, or RSL-RL's W&B writer (one of them, TensorBoard
    too); a missing ``wandb`` package is a one-line ConfigError before any iteration runs."""
    check_choice("--logger", logger, LOGGERS)
    if logger == "wandb":
        from rsl_rl.utils.wandb_log_writer import WandbLogWriter, wandb

        if wandb is None:
            raise ConfigError("--logger wandb needs the wandb package: pip install wandb")
        return WandbLogWriter(str(log_dir), os.environ.get("WANDB_PROJECT", "clothfling"))
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(log_dir), purge_step=start)


class RunLog:
    """Rank 0's side effects: CSV row, TensorBoard scalars, atomic checkpoints, divergence report."""

    def __init__(self, out: Path, start: int, logger: str = "tensorboard"):
        remove_temporaries(out)  # of writes that a kill cut short
        rewrite_metrics(out / METRICS_NAME, start)
        self.out = out
        self.metrics = MetricsCsv(out / METRICS_NAME)
        self.writer = make_writer(out / "tb", start, logger)
        self.saved_it = start - 1

    def row(self, it: int, row: dict[str, float]) -> None:
        self.metrics.write(row)
        for key, value in row.items():
            if key != "iteration" and math.isfinite(value):
                self.writer.add_scalar(key, value, it)

    def timing(self, it: int, seconds: dict[str, float]) -> None:
        """Wall seconds of an iteration's parts, to TensorBoard only (``perf/...``): metrics.csv holds what
        a resume reproduces bit for bit, and wall time is not that."""
        for key, value in seconds.items():
            self.writer.add_scalar(f"perf/{key}", value, it)

    def save(self, state: dict, lengths: torch.Tensor) -> Path:
        it = state["iter"]
        path = self.out / f"model_{it}.pt"
        divergence = state["clothfling"]["divergence"]
        if divergence.any():
            atomic_write_text(self.out / DIVERGENCE_NAME, divergence_json(it, divergence, lengths))
        atomic_torch_save(path, state)
        self.saved_it = it
        return path

    def close(self) -> None:
        self.writer.close()
        if hasattr(self.writer, "stop"):  # RSL-RL's W&B writer: finish the W&B run
            self.writer.stop()


def divergence_json(it: int, counts: torch.Tensor, lengths: torch.Tensor) -> str:
    """Per-env divergence counts up to iteration ``it``; the repeat offenders by id and cloth length."""
    ids = counts.nonzero().flatten().tolist()
    repeated = [i for i in ids if counts[i] >= REPEAT_DIVERGENCE]
    return json.dumps(
        {
            "iteration": it,
            "threshold": REPEAT_DIVERGENCE,
            "counts": {str(i): int(counts[i]) for i in ids},
            "repeated": [{"env": i, "count": int(counts[i]), "length": float(lengths[i])} for i in repeated],
        },
        indent=2,
    )


def report_repeats(before: torch.Tensor, after: torch.Tensor, lengths: torch.Tensor) -> None:
    """One warning line per env that has just diverged for the REPEAT_DIVERGENCE-th time."""
    new = ((before < REPEAT_DIVERGENCE) & (after >= REPEAT_DIVERGENCE)).nonzero().flatten().tolist()
    for i in new:
        tqdm.write(
            f"clothfling: warning: env {i} (cloth length {float(lengths[i]):.3f} m) diverged "
            f"{int(after[i])} times; see {DIVERGENCE_NAME}",
            file=sys.stderr,
        )
