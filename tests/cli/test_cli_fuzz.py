"""The fuzzed CLI: at least 500 random command lines over every subcommand, flag, value type and path kind.

Each must exit 0 or 2, print no traceback and at most one error line, and touch nothing outside its
own folder. The subcommands, their flags and types, and the nested config fields come from the real
CLI (``SUBCOMMANDS``' signatures, ``overrides.leaves``), so a new flag is fuzzed without a change here;
since 500 random lines leave some flags out, every flag and config field also gets two lines of its own.
Commands run in-process with the heavy work faked (``support.cli_fuzz.install_fakes``); what a user's
command line meets before the work (parsing, config building, every check) is real.
``CLOTHFLING_FUZZ_EXAMPLES=N`` runs N cases instead (more cases explore further; CI runs 500), and
``CLOTHFLING_FUZZ_LOG=FILE`` appends every case to FILE.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import inspect
import io
import os
import shutil
import sys
import tempfile
import types
import typing
from pathlib import Path

import pytest
import torch
import tyro
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clothfling.cli import SUBCOMMANDS, main
from clothfling.cli import overrides as ov
from support import cli_fuzz as fz

EXAMPLES = int(os.environ.get("CLOTHFLING_FUZZ_EXAMPLES", "500"))
LOG = os.environ.get("CLOTHFLING_FUZZ_LOG")  # a file to append each case's line, exit code and stderr to
REPO = Path(__file__).resolve().parents[2]


@dataclasses.dataclass(frozen=True)
class PathArg:
    """A path token, made in the example's folder just before the command runs."""

    kind: str
    suffix: str
    variant: int


# -- value tokens by type -------------------------------------------------------------------------------

_argv_text = (
    st.binary(max_size=10)
    .filter(lambda b: b"\0" not in b)
    .map(
        lambda b: b.decode("utf-8", "surrogateescape")  # what Python's argv holds for any bytes
    )
)
JUNK = st.one_of(
    st.sampled_from(["", " ", "-", "--", "-1", "None", "nan", "true", "ü", "\u202e", "1e999", "x" * 300]),
    st.text(st.characters(exclude_categories=("Cs",), exclude_characters="\0"), max_size=12),
    _argv_text,
)
INTS = st.one_of(
    st.sampled_from(["0", "1", "-1", "2", "3", "8", "100", "1048576", "1048577", "2147483647", "2147483648"]),
    st.sampled_from(["9223372036854775808", "-9223372036854775809", "1e3", "0x10", "1_000", " 3", "٣", "+5"]),
    st.integers(-(2**70), 2**70).map(str),
)
FLOATS = st.one_of(
    st.sampled_from(["nan", "-nan", "inf", "-inf", "-0", "0", "0.0", "1e308", "1e309", "-1e308", "5e-324"]),
    st.sampled_from(["1e-320", "0.5", "1", "2", "100", "101", "1e3", "NaN", "Infinity", "1_0.5", "0x1p3"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)
DEVICES = st.sampled_from(
    ["cpu", "cuda", "cuda:0", "cuda:99", "mps", "meta", "cpu:0", "CPU", "xla", "cuda:-1"]
)
PATHS = st.builds(
    PathArg, st.sampled_from(fz.KINDS), st.sampled_from(fz.SUFFIXES), st.integers(0, len(fz.JSON_TEXTS) - 1)
)


def _unwrap(hint) -> tuple[typing.Any, bool]:
    """(type, positional?) of a parameter's annotation."""
    if typing.get_origin(hint) is typing.Annotated:
        base, *marks = typing.get_args(hint)
        return base, any(m is tyro.conf.Positional for m in marks)
    return hint, False


CLEAN_PATHS = st.builds(
    PathArg,
    st.sampled_from(["run", "checkpoint", "policy", "npz-rest", "missing", "relative", "folder"]),
    st.sampled_from(["", ".json", ".pt", ".npz", ".mp4", ".png", ".onnx", ".rrd"]),
    st.just(0),
)
CLEAN = {int: st.sampled_from(["1", "2", "4"]), float: st.sampled_from(["0", "0.5", "1"]), Path: CLEAN_PATHS}


def _scalar(hint, clean: bool) -> st.SearchStrategy:
    """One token for a value of type ``hint``: in a clean line a plausible value (so that lines get past
    the checks to the work); else well-typed values in and out of range, and junk."""
    if typing.get_origin(hint) is typing.Literal:
        good = st.sampled_from([str(c) for c in typing.get_args(hint)])
    elif hint is bool:
        good = st.sampled_from(["true", "false", "True", "0", "1", "yes", "maybe"])
    elif clean and hint in CLEAN:
        return CLEAN[hint]
    elif hint is int:
        good = INTS
    elif hint is float:
        good = st.one_of(FLOATS, INTS)
    elif hint is Path:
        good = PATHS
    elif hint is str:
        good = (
            st.just("cpu")
            if clean
            else st.one_of(DEVICES, PATHS.map(lambda p: dataclasses.replace(p, kind="missing")))
        )
    else:
        raise AssertionError(f"the fuzz has no values for {hint!r}; add them")
    return good if clean else st.one_of(good, good, good, JUNK)


def values(hint, clean: bool = False) -> st.SearchStrategy[list]:
    """The tokens after a flag (or in a positional slot) of type ``hint``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return st.one_of(st.just(["None"]), *[values(a, clean) for a in inner])
    if origin is tuple:
        if args[-1] is Ellipsis:
            return st.lists(_scalar(args[0], clean), min_size=int(clean), max_size=4)
        n = len(args)
        return st.lists(
            _scalar(args[0], clean), min_size=n if clean else n - 1, max_size=n if clean else n + 1
        )
    one = st.lists(_scalar(hint, clean), min_size=1, max_size=1)
    return st.one_of(st.just([]), one) if hint is bool else one  # a bool flag takes no value on the CLI


@dataclasses.dataclass(frozen=True)
class Param:
    flag: str
    hint: typing.Any
    positional: bool


def params(name: str) -> tuple[Param, ...]:
    """A subcommand's parameters as the CLI shows them (``--snake-case`` flags, positional slots)."""
    fn = SUBCOMMANDS[name]
    hints = typing.get_type_hints(fn, include_extras=True)
    out = []
    for p in inspect.signature(fn).parameters:
        hint, positional = _unwrap(hints[p])
        out.append(Param("--" + p.replace("_", "-"), hint, positional))
    return tuple(out)


def _flag_tokens(param: Param, vals: list, inline: bool) -> list:
    if inline and len(vals) == 1 and isinstance(vals[0], str):
        return [f"{param.flag}={vals[0]}"]
    return [param.flag, *vals]


@st.composite
def command_lines(draw) -> list:
    """A subcommand, a few of its flags with values, positionals, config fields and some noise."""
    name = draw(st.sampled_from(sorted(SUBCOMMANDS)))
    clean = draw(st.booleans())  # half the lines plausible, so that many reach the work
    own = params(name)
    flags = draw(st.lists(st.sampled_from([p for p in own if not p.positional]), max_size=3 if clean else 5))
    line: list = []
    for p in flags:
        line += _flag_tokens(p, draw(values(p.hint, clean)), draw(st.booleans()))
    if name in ov.OVERRIDABLE:
        leaves = [(f, h) for f, h, _ in ov.leaves() if f.split(".")[0] not in {p.flag[2:] for p in own}]
        for field, hint in draw(st.lists(st.sampled_from(leaves), max_size=1 if clean else 3)):
            flag = "--" + (field.replace("_", "-") if draw(st.booleans()) else field)
            line += _flag_tokens(Param(flag, hint, False), draw(values(hint, clean)), draw(st.booleans()))
        if draw(st.integers(0, 4)) == 0:
            line += ["--config", draw(PATHS)]
    for p in own:
        if p.positional and draw(st.integers(0, 9)) > 0:
            line += draw(values(p.hint, clean))
    noise = st.sampled_from([["--bogus"], ["--env.bogus", "1"], ["stray"], ["--help"], ["-h"], ["--seed"]])
    if not clean and draw(st.integers(0, 9)) == 0:
        line += draw(noise)
    return [name, *line]


# -- running one -----------------------------------------------------------------------------------------


@dataclasses.dataclass
class Outcome:
    code: object
    out: str
    err: str
    crash: str | None
    outside: list[str]
    reached: frozenset[str] = frozenset()


def _streams() -> tuple[io.TextIOWrapper, io.TextIOWrapper]:
    """stdout and stderr as a UTF-8 desktop session has them: strict stdout, backslashreplace stderr."""
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="strict", write_through=True)
    err = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="backslashreplace", write_through=True)
    return out, err


def _text(stream: io.TextIOWrapper) -> str:
    return stream.buffer.getvalue().decode("utf-8", "surrogateescape")


def run_line(argv: list[str], folder: Path) -> Outcome:
    """``clothfling ARGV`` in-process, cwd and HOME in ``folder``."""
    out, err = _streams()
    crash, code = None, None
    fz.REACHED.clear()
    with fz.watching(folder) as outside, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as done:
            code = done.code
        except BaseException as exc:  # the point: anything else is a traceback for the user
            import traceback

            crash = "".join(traceback.format_exception(exc))
    return Outcome(code, _text(out), _text(err), crash, list(outside), frozenset(fz.REACHED))


def problems(o: Outcome) -> list[str]:
    """Everything wrong with an outcome (none: exit 0 or 2, no traceback, <= 1 error line, no write
    outside the folder). Lines ``clothfling: <notice>`` that are not errors (a compile notice) are allowed."""
    bad = []
    if o.crash:
        bad.append(f"traceback:\n{o.crash}")
    if o.code not in (0, None, 2):
        bad.append(f"exit code {o.code!r}")
    if "Traceback" in o.out + o.err:
        bad.append("a traceback was printed")
    lines = [x for x in o.err.splitlines() if x.strip()]
    errors = [
        x for x in lines if not (x.startswith("clothfling: ") and not x.startswith("clothfling: error:"))
    ]
    if len(errors) > 1:
        bad.append(f"{len(errors)} error lines")
    if o.code == 2 and not (len(errors) == 1 and errors[0].startswith("clothfling: error: ")):
        bad.append("exit 2 without one 'clothfling: error:' line")
    if o.outside:
        bad.append(f"touched outside its folder: {o.outside[:3]}")
    return bad


# -- the property --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A one-iteration ci run (2 envs) and its policy.pt: the good run folder the run path kinds copy."""
    from clothfling.presets import train_preset
    from clothfling.rl.checkpoint import save_policy
    from clothfling.rl.train import train

    torch.set_num_threads(1)
    cfg = train_preset("ci")
    cfg = dataclasses.replace(cfg, iterations=1, env=dataclasses.replace(cfg.env, num_envs=2))
    out = tmp_path_factory.mktemp("fuzz-good") / "run"
    train(cfg, out, progress=False)
    save_policy(out / "model_0.pt", out / "policy.pt")
    return out


def _materialise(line: list, folder: Path, run: Path) -> list[str]:
    return [
        fz.make_path(t.kind, t.suffix, t.variant, folder, run) if isinstance(t, PathArg) else t for t in line
    ]


def _listing(path: Path) -> set[str]:
    """The names in ``path``, less hypothesis's own cache folder (made on a first run, not by the CLI)."""
    return {p.name for p in path.iterdir()} - {".hypothesis"}


def _run_in_own_folder(line: list, base: Path, trained: Path, monkeypatch) -> tuple[list[str], Outcome]:
    """Run one line in a fresh folder under ``base`` (its cwd and HOME), then remove the folder."""
    folder = Path(tempfile.mkdtemp(dir=base))
    (folder / "home").mkdir()
    argv = _materialise(line, folder, trained)
    with monkeypatch.context() as mp:
        mp.chdir(folder)
        mp.setenv("HOME", str(folder / "home"))
        outcome = run_line(argv, folder)
    fz.chmod_back(folder)
    shutil.rmtree(folder)
    return argv, outcome


def every_flag() -> list[tuple[str, Param]]:
    """(subcommand, flag) for every flag of every subcommand and every nested config field (each under
    one of the subcommands that take them, in turn)."""
    out = [(name, p) for name in sorted(SUBCOMMANDS) for p in params(name) if not p.positional]
    takers = sorted(ov.OVERRIDABLE)
    for i, (field, hint, _) in enumerate(ov.leaves()):
        name = next(n for n in takers[i % len(takers) :] + takers if field.split(".")[0] not in _own(n))
        out.append((name, Param("--" + field, hint, False)))
    return out


def _own(name: str) -> set[str]:
    return {p.flag[2:] for p in params(name)}


def test_random_command_lines_exit_cleanly(trained, tmp_path, monkeypatch):
    base = Path(tempfile.mkdtemp(dir=tmp_path))
    fz.install_fakes(monkeypatch)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)  # the interpreter's .pyc cache, not the CLI's
    run_line(["config", "--preset", "ci"], base)  # Warp's and torch's one-time start-up
    seen: collections.Counter = collections.Counter()
    worked: collections.Counter = collections.Counter()  # lines that got past every check to the work
    repo_before = _listing(REPO)

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(command_lines())
    def check(line):
        argv, outcome = _run_in_own_folder(line, base, trained, monkeypatch)
        seen[(argv[0], outcome.code)] += 1
        worked[argv[0]] += bool(outcome.reached)
        if LOG:
            with open(LOG, "a", encoding="utf-8", errors="backslashreplace") as f:
                f.write(f"{outcome.code} {argv!r}\n    {outcome.err.strip()[-300:]!r}\n")
        bad = problems(outcome)
        assert not bad, (
            f"clothfling {' '.join(map(repr, argv))}:\n" + "\n".join(bad) + f"\nstderr: {outcome.err}"
        )

    check()
    assert _listing(base) == set(), "an example left something beside its folder"
    assert _listing(REPO) == repo_before, "a command made something in the repository"
    total = sum(seen.values())
    summary = ", ".join(f"{k[0]}:{k[1]}={v}" for k, v in sorted(seen.items(), key=str))
    print(f"\nfuzzed {total} command lines ({summary}); reached the work: {dict(worked)}", file=sys.stderr)
    assert total >= EXAMPLES
    assert len({k[0] for k in seen}) == len(SUBCOMMANDS)


def test_every_flag_and_config_field_exits_cleanly(trained, tmp_path, monkeypatch):
    """The random lines name a few flags each, so 500 of them leave some out (82 of the 97 flags and 31
    of the 123 config fields, measured). Here each gets two lines of its own, with a plausible value and
    with hypothesis's simplest draw of any value (0, nan, a missing path, an empty list, ...), held to the
    same property."""
    base = Path(tempfile.mkdtemp(dir=tmp_path))
    fz.install_fakes(monkeypatch)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    flags = every_flag()
    done = []

    @settings(
        max_examples=1,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(st.data())
    def check(data):
        done.clear()
        for name, p in flags:
            for clean in (True, False):
                line = [name, *_flag_tokens(p, data.draw(values(p.hint, clean)), inline=False)]
                argv, outcome = _run_in_own_folder(line, base, trained, monkeypatch)
                if LOG:
                    with open(LOG, "a", encoding="utf-8", errors="backslashreplace") as f:
                        f.write(f"{outcome.code} {argv!r}\n    {outcome.err.strip()[-300:]!r}\n")
                bad = problems(outcome)
                assert not bad, (
                    f"clothfling {' '.join(map(repr, argv))}:\n" + "\n".join(bad) + f"\n{outcome.err}"
                )
                done.append(argv)

    check()
    assert len(done) == 2 * len(flags) and _listing(base) == set()
    print(
        f"\nevery flag: {len(done)} command lines over {len(flags)} flags and config fields", file=sys.stderr
    )


# -- what the fuzz found, kept as cases -----------------------------------------------------------------

REGRESSIONS = [
    # a control character in a value (here a file name with a newline) split the error over two lines
    ("newline-in-path", ["eval", "run\nx"], 2, r"checkpoint path run\\x0ax does not exist"),
    ("escape-in-path", ["eval", "\x1b[2J"], 2, r"checkpoint path \\x1b\[2J does not exist"),
    # replay on a file that is not an NPZ: numpy's pickle fallback raised ValueError (a traceback)
    ("replay-text-file", ["replay", PathArg("file-json", ".npz", 0)], 2, "is not a readable NPZ"),
    ("replay-garbage", ["replay", PathArg("file-garbage", "", 0)], 2, "is not a readable NPZ"),
    ("replay-pickled-q", ["replay", PathArg("npz-pickle", ".npz", 0)], 2, "is not a readable NPZ"),
    ("replay-npy", ["replay", PathArg("npy", ".npz", 0)], 2, "is not a readable NPZ"),
    ("replay-rest", ["replay", PathArg("npz-rest", ".npz", 0)], 0, ""),
    # Python's "invalid literal for int() with base 10" named the flag but not the type it takes
    ("int-flag-text", ["bench", "--envs", "x"], 2, r"--envs = 'x' has the wrong type; expected int$"),
    ("float-flag-text", ["plot-motion", "--scale", "one"], 2, r"--scale = 'one' .*; expected float"),
    # a type with spaces in it was cut at the first space
    ("tuple-flag-text", ["bench", "--time-scales", "1", "a"], 2, r"allowed \S+\[FLOAT \[FLOAT \.+\]\]\}"),
    # a file name that is not UTF-8, printed to a strict UTF-8 stdout after the work: UnicodeEncodeError
    ("non-utf8-out", ["plot-motion", "--out", PathArg("nonutf8-missing", ".png", 0)], 0, ""),
    ("non-utf8-run", ["train", "--preset", "ci", "--out", PathArg("nonutf8-missing", "", 0)], 0, ""),
]


@pytest.mark.parametrize("cid,line,code,expect", REGRESSIONS, ids=[r[0] for r in REGRESSIONS])
def test_found_cases_stay_fixed(cid, line, code, expect, trained, tmp_path, monkeypatch):
    import re

    fz.install_fakes(monkeypatch)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    monkeypatch.chdir(tmp_path)
    outcome = run_line(_materialise(line, tmp_path, trained), tmp_path)
    assert problems(outcome) == [], outcome.err
    assert outcome.code in ((0, None) if code == 0 else (code,)), outcome.err
    assert re.search(expect, outcome.err), outcome.err
    if cid.startswith("non-utf8"):
        assert "caf\udce9\udcff" in outcome.out  # the name's own bytes


def test_config_flags_do_not_outlive_their_command(capsys):
    """The nested flags of one in-process ``main()`` were left pending for the next command, which then
    built its config with them (a later ``play`` or ``config`` without the flag still had it)."""
    import json

    assert main(["config", "--preset", "ci", "--env.cloth.drag", "0.75"]) == 0
    assert json.loads(capsys.readouterr().out)["env"]["cloth"]["drag"] == 0.75
    assert ov.pending() == ov.Overrides()
    assert main(["config", "--preset", "ci"]) == 0
    assert json.loads(capsys.readouterr().out)["env"]["cloth"]["drag"] != 0.75
