"""The one ``clothfling`` command. Each subcommand is a small function; heavy imports stay inside."""

from __future__ import annotations

import dataclasses
import json
import sys
from typing import Literal

import tyro

from clothfling.config import ConfigError

PresetName = Literal["ci", "quick", "paper"]


def config(preset: PresetName = "quick") -> None:
    """Print the resolved FlingEnv config of a preset as JSON."""
    from clothfling.presets import env_preset

    print(json.dumps(dataclasses.asdict(env_preset(preset)), indent=2))


def bench(
    json: str | None = None,
    device: str = "cpu",
    envs: int = 8,
    big_envs: int = 64,
    skip_vbd: bool = False,
    quick: bool = False,
    sections: tuple[str, ...] = ("cloth", "fidelity"),
) -> None:
    """Benchmark the cloth backends side by side (xpbd vs Newton VBD) and the scripted motion suite.

    Writes JSON to ``--json PATH`` (atomically) and prints a summary. ``--quick`` is a smoke run.
    """
    from clothfling.bench import BenchOpts, run

    opts = BenchOpts(
        device=device, envs=envs, big_envs=big_envs, skip_vbd=skip_vbd, quick=quick, sections=sections
    )
    run(opts, json_path=json)


SUBCOMMANDS = {"config": config, "bench": bench}


def main(argv: list[str] | None = None) -> int:
    """Entry point: dispatch to a subcommand; configuration errors exit 2 with the field named."""
    try:
        tyro.extras.subcommand_cli_from_dict(SUBCOMMANDS, args=argv, prog="clothfling")
    except ConfigError as err:
        print(f"clothfling: error: {err}", file=sys.stderr)
        return 2
    return 0


__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
