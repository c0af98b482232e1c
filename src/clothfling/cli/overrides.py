"""Every TrainCfg field as a nested flag (``--env.cloth.drag 0``, ``--ppo.learning-rate 3e-4``) and
``--config FILE``, for train, config and reproduce.

tyro parses each subcommand's own (shortcut) flags; the dotted config flags are taken out of the
command line first, since building a parser over the ~100 nested fields would cost every command its
start-up. Their values are turned into JSON values by the field's type and merged into the resolved
config through ``clothfling.config.io.with_overrides``, so a flag is checked exactly like a field of a
saved config.json, and a bad one gets the same one-line error naming the dotted field. Help lists each
field with its type, its value in the chosen preset and its docstring.
"""

from __future__ import annotations

import ast
import contextvars
import dataclasses
import functools
import inspect
import textwrap
import typing
from pathlib import Path
from typing import Any

from clothfling.config import ConfigError, TrainCfg

OVERRIDABLE = ("train", "config", "reproduce")
"""Subcommands that build a TrainCfg and so take the nested config flags and ``--config FILE``."""


@dataclasses.dataclass(frozen=True)
class Overrides:
    """What the command line asked of the config beyond the shortcut flags."""

    file: Path | None = None
    fields: dict = dataclasses.field(default_factory=dict)  # nested, as in config.json


PENDING: contextvars.ContextVar[Overrides | None] = contextvars.ContextVar("overrides", default=None)
"""The running command's ``Overrides`` (set by ``clothfling.cli.main`` before tyro calls the subcommand)."""


def pending() -> Overrides:
    """The running command's ``Overrides``; none outside the CLI (a subcommand called from Python)."""
    return PENDING.get() or Overrides()


@functools.cache
def _field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal under it), read from the class's source."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:], strict=False):
        is_doc = isinstance(after, ast.Expr) and isinstance(getattr(after, "value", None), ast.Constant)
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and is_doc:
            docs[node.target.id] = " ".join(str(after.value.value).split())
    return docs


@functools.cache
def leaves(cls: type = TrainCfg, prefix: str = "") -> tuple[tuple[str, Any, str], ...]:
    """(dotted name, type, docstring) of every non-dataclass field under ``cls``, in declaration order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out.extend(leaves(hint, f"{prefix}{f.name}."))
        else:
            out.append((f"{prefix}{f.name}", hint, _field_docs(cls).get(f.name, "")))
    return tuple(out)


def _flag_name(token: str) -> tuple[str, str | None]:
    """``--env.cloth.drag=0`` -> ("env.cloth.drag", "0"); dashes in a name are its underscores."""
    name, eq, value = token[2:].partition("=")
    return name.replace("-", "_"), (value if eq else None)


def _scalar(flag: str, text: str, hint: Any) -> Any:
    """One flag value as the JSON value of a scalar field (the strict reader then checks it)."""
    if hint is bool:
        low = text.lower()
        if low in ("true", "1", "yes"):
            return True
        if low in ("false", "0", "no"):
            return False
        raise ConfigError(f"{flag} = {text!r} has the wrong type; expected true or false")
    if hint in (int, float):
        try:
            return int(text) if hint is int else float(text)
        except ValueError:
            raise ConfigError(f"{flag} = {text!r} has the wrong type; expected {hint.__name__}") from None
    return text  # str and Literal: the reader checks the choice


def _value(flag: str, texts: list[str], hint: Any) -> Any:
    """The JSON value of a flag's values: a list for a tuple field, else exactly one value."""
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        elems = [args[0]] * len(texts) if args[-1] is Ellipsis else list(args)[: len(texts)]
        return [_scalar(flag, t, h) for t, h in zip(texts, elems, strict=False)] + texts[len(elems) :]
    if len(texts) != 1:
        raise ConfigError(f"{flag} takes one value; got {len(texts)}")
    return _scalar(flag, texts[0], hint)


def _put(tree: dict, dotted: str, value: Any) -> None:
    *path, last = dotted.split(".")
    for key in path:
        tree = tree.setdefault(key, {})
    tree[last] = value


def split(args: list[str], shortcuts: set[str]) -> tuple[list[str], Overrides]:
    """The command line without its config flags, and those flags as ``Overrides``.

    A config flag is ``--config FILE`` or ``--<dotted field>`` whose first part is not one of the
    subcommand's own (shortcut) flags; its values run to the next ``--`` token.
    """
    known = {name: hint for name, hint, _ in leaves()}
    rest, fields, file, i = [], {}, None, 0
    while i < len(args):
        token = args[i]
        name, inline = _flag_name(token) if token.startswith("--") else ("", None)
        if name != "config" and (name not in known or name.split(".")[0] in shortcuts):
            if name.split(".")[0] in ("env", "ppo") and name not in known:
                raise ConfigError(f"unknown config field --{name}; see the subcommand's --help")
            rest.append(token)
            i += 1
            continue
        values = [] if inline is None else [inline]
        i += 1
        while inline is None and i < len(args) and not args[i].startswith("--"):
            values.append(args[i])
            i += 1
        if name == "config":
            if len(values) != 1:
                raise ConfigError("--config takes one file (a run's config.json or a JSON of overrides)")
            file = Path(values[0])
        else:
            _put(fields, name, _value(f"--{name}", values, known[name]))
    return rest, Overrides(file, fields)


def apply(cfg: TrainCfg, over: Overrides) -> TrainCfg:
    """``cfg`` with the ``--config FILE`` and then the config flags applied."""
    from clothfling.config.io import config_file, with_overrides

    if over.file is not None:
        try:
            text = over.file.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"--config {over.file}: cannot read it ({err.__class__.__name__})") from None
        cfg = config_file(text, cfg, f"--config {over.file}")
    return with_overrides(cfg, over.fields, "command line") if over.fields else cfg


def _type_text(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return "{" + ",".join(map(str, args)) + "}"
    if origin is tuple:
        return f"{_type_text(args[0])} ..." if args[-1] is Ellipsis else " ".join(map(_type_text, args))
    return getattr(hint, "__name__", str(hint)).upper()


def help_text(cfg: TrainCfg, shortcuts: set[str]) -> str:
    """The config flags' help: each field's flag, type, value in ``cfg`` and docstring."""
    lines = [
        "",
        "config fields (any of them as --FIELD VALUE; nested with dots; applied after --config FILE,",
        "a run's config.json or a JSON of overrides; values shown are the chosen preset's):",
    ]
    for name, hint, doc in leaves():
        if name.split(".")[0] in shortcuts:
            continue
        value = functools.reduce(getattr, name.split("."), cfg)
        lines.append(f"  --{name.replace('_', '-')} {_type_text(hint)}  (= {value!r})")
        if doc:
            lines.extend(textwrap.wrap(doc, 96, initial_indent="      ", subsequent_indent="      "))
    return "\n".join(lines)
