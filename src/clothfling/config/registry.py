"""Named choices a user picks by name (presets, methods): a builder and one line each, in one place.

A name's builder and its description sit side by side, so the CLI's choices and help, ``clothfling
config --list`` and the docs tables are read off the same entry and cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from clothfling.config.checks import check_choice


@dataclass(frozen=True)
class Entry:
    """One named choice: how to build its config, and one line that says what it is for."""

    build: Callable[..., Any]
    description: str


def pick(field: str, name: str, registry: Mapping[str, Entry]) -> Entry:
    """The entry ``name`` of ``registry``; a ConfigError naming ``field`` and the allowed names if none."""
    check_choice(field, name, tuple(registry))
    return registry[name]


def help_text(registry: Mapping[str, Entry]) -> str:
    """Every name with its description, for a flag's ``--help``."""
    return "; ".join(f"{name} ({entry.description})" for name, entry in registry.items())


def listing(title: str, registry: Mapping[str, Entry]) -> list[str]:
    """``title:`` then one indented line per name and description, the names padded to one column."""
    width = max(map(len, registry)) + 1
    return [f"{title}:", *(f"  {name:{width}s} {entry.description}" for name, entry in registry.items())]
