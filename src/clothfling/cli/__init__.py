"""The one ``clothfling`` command. Each subcommand is a small function; heavy imports stay inside.

``run`` holds config, train, eval, bench, reproduce and report; ``robot`` holds play, plot-motion, export,
export-policy and replay; ``errors`` turns bad input into one line on stderr and exit code 2.
"""

from __future__ import annotations

import inspect
import os
import sys

import tyro

from clothfling.cli import errors as errs
from clothfling.cli import overrides as ov
from clothfling.cli.robot import export, export_policy, play, plot_motion, replay
from clothfling.cli.run import bench, config, evaluate, report, reproduce, train
from clothfling.config import ConfigError
from clothfling.errors import CheckpointError, RankLost, TrainingInterrupted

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
    print(f"clothfling: error: {errs.one_line(message)}", file=sys.stderr)
    return 2


def _wants_help(args: list[str]) -> bool:
    return "-h" in args or "--help" in args


def _flag_value(args: list[str], flag: str, default: str) -> str:
    """The value of ``flag`` in ``args`` (``--flag V`` or ``--flag=V``), else ``default``."""
    for i, token in enumerate(args):
        if token == flag and i + 1 < len(args):
            return args[i + 1]
        if token.startswith(flag + "="):
            return token.split("=", 1)[1]
    return default


def _print_config_help(sub: str, args: list[str], shortcuts: set[str]) -> None:
    """After tyro's help of a config-building subcommand: its config fields, at the chosen preset."""
    from clothfling.presets import train_preset

    preset = _flag_value(args, "--preset", "quick")
    method = _flag_value(args, "--method", "full")
    try:
        cfg = train_preset(preset, method)
    except (ConfigError, ValueError):
        cfg = train_preset("quick", "full")
    print(ov.help_text(cfg, shortcuts))


def _dispatch(argv: list[str]) -> None:
    """Take the config flags out of a config-building subcommand's line, then let tyro parse the rest."""
    sub = argv[0] if argv else ""
    shortcuts = set(inspect.signature(SUBCOMMANDS[sub]).parameters) if sub in ov.OVERRIDABLE else None
    over = ov.Overrides()
    if shortcuts is not None:
        rest, over = ov.split(argv[1:], shortcuts)
        argv = [sub, *rest]
    token = ov.PENDING.set(over)  # this command's alone: none is left for the next main() in-process
    try:
        with errs.one_line_parse_errors():
            tyro.extras.subcommand_cli_from_dict(
                SUBCOMMANDS,
                args=argv,
                prog="clothfling",
                description=DESCRIPTION,
                config=(tyro.conf.FlagCreatePairsOff,),  # --no-progress, not also --no-no-progress
            )
    except SystemExit as done:
        if done.code in (0, None) and shortcuts is not None and _wants_help(argv):
            _print_config_help(sub, argv, shortcuts)
        raise
    finally:
        ov.PENDING.reset(token)


def main(argv: list[str] | None = None) -> int:
    """Entry point: dispatch to a subcommand. Bad input exits 2 with one line naming the flag, field or
    file; SIGTERM / Ctrl-C during training save a final checkpoint and exit 128 + the signal number."""
    argv, verbose = errs.split_verbose(list(sys.argv[1:] if argv is None else argv))
    errs.printable_file_names()
    if not _wants_help(argv):
        errs.quiet_libraries(verbose)  # imports Warp: not for a --help
    try:
        with errs.config_warnings_as_lines():
            _dispatch(argv)
    except TrainingInterrupted as err:
        print(f"clothfling: {err}", file=sys.stderr)
        return 128 + err.signum
    except (ConfigError, CheckpointError) as err:
        return _fail(str(err))
    except RankLost as err:  # distributed training: the last checkpoint on disk is whole
        line = f"rank {os.environ.get('RANK', '0')}: {errs.one_line(str(err))}; resume with --resume"
        print(f"clothfling: error: {line}", file=sys.stderr)
        return 1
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
