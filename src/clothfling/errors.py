"""The errors the CLI turns into one line, kept free of heavy imports so ``clothfling --help`` is fast.

``ConfigError`` (``clothfling.config``) is a bad value; these two are a bad run folder or checkpoint,
and a training run stopped by a signal.
"""

from __future__ import annotations

import signal
from pathlib import Path


class CheckpointError(RuntimeError):
    """A missing, corrupt, unsafe or mismatched checkpoint or run folder; the message is one line."""


class TrainingInterrupted(Exception):
    """SIGTERM or Ctrl-C stopped training; ``checkpoint`` holds the last finished iteration (or None)."""

    def __init__(self, signum: int, checkpoint: Path | None, out: Path):
        self.signum, self.checkpoint, self.out = signum, checkpoint, out
        name = signal.Signals(signum).name
        saved = f"final checkpoint {checkpoint}" if checkpoint else "no iteration had finished"
        super().__init__(f"{name}: training stopped; {saved}; continue with --resume {out}")


class RankLost(RuntimeError):
    """A distributed run stopped because another rank died, stalled or went out of sync; one line."""
