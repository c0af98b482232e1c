"""The one ``clothfling`` command. Each subcommand is a small function; heavy imports stay inside.

``run`` holds config, train, eval, bench, reproduce and report; ``robot`` holds play, plot-motion, export,
export-policy and replay; ``errors`` turns bad input into one line on stderr and exit code 2.
"""

from __future__ import annotations

import sys

import tyro

from clothfling.cli import errors as errs
from clothfling.cli.robot import export, export_policy, play, plot_motion, replay
from clothfling.cli.run import bench, config, evaluate, report, reproduce, train
from clothfling.config import ConfigError
from clothfling.rl.checkpoint import CheckpointError

SUBCOMMANDS = {
    "config": config,
    "train": train,
    "eval": evaluate,
    "reproduce": reproduce,
    "report": report,
    "play": play,
    "plot-motion": plot_motion,
    "bench": bench,
    "export": export,
    "export-policy": export_policy,
    "replay": replay,
}


def _fail(message: str) -> int:
    print(f"clothfling: error: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Entry point: dispatch to a subcommand. Bad input exits 2 with one line naming the flag, field or
    file; SIGTERM / Ctrl-C during training save a final checkpoint and exit 128 + the signal number."""
    from clothfling.rl.train import TrainingInterrupted

    argv, verbose = errs.split_verbose(list(sys.argv[1:] if argv is None else argv))
    errs.quiet_libraries(verbose)
    try:
        with errs.one_line_parse_errors():
            tyro.extras.subcommand_cli_from_dict(
                SUBCOMMANDS, args=argv, prog="clothfling", description=DESCRIPTION
            )
    except TrainingInterrupted as err:
        print(f"clothfling: {err}", file=sys.stderr)
        return 128 + err.signum
    except (ConfigError, CheckpointError) as err:
        return _fail(str(err))
    except OSError as err:
        if verbose:
            raise
        return _fail(errs.os_error_line(err))
    return 0


DESCRIPTION = (
    "Dynamic bimanual cloth flinging: train, evaluate, reproduce, render, benchmark. "
    "--verbose (anywhere) shows Warp's and RSL-RL's start-up output and full tracebacks of I/O errors."
)


__all__ = ["SUBCOMMANDS", "main"]
