"""How ``clothfling`` answers bad input: one line on stderr naming the flag, field or file, exit code 2.

Three sources are turned into that one line: tyro's parse errors (which it would draw as a multi-line
box), our own ``ConfigError`` / ``CheckpointError``, and ``OSError`` from writing results (a full disk,
a folder that is not writable). Output paths are checked before any work starts, so a bad ``--out``
costs nothing and leaves the disk as it was. Library noise (Warp's banner and module-load lines,
RSL-RL's network printout) is hidden unless ``--verbose``.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import sys
import warnings
from pathlib import Path

from clothfling.config import ConfigError, ConfigWarning

VERBOSE_FLAG = "--verbose"


class UsageError(ConfigError):
    """A command line tyro rejected; the message is already one line."""


def quiet_libraries(verbose: bool) -> None:
    """Warp's init banner, module-load lines and no-CUDA-driver line, RSL-RL's printout, and torch's
    deprecation and exporter chatter, only with ``--verbose``.

    Must run before Warp is first initialised (``wp.init`` in the cloth backend or coverage).
    """
    import warp as wp

    wp.config.quiet = not verbose  # Warp < 1.19
    if hasattr(wp, "LOG_ERROR"):  # Warp >= 1.19: the banner is INFO, "no CUDA driver" a WARNING
        wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_ERROR
    if verbose:
        os.environ["CLOTHFLING_VERBOSE"] = "1"
    else:
        os.environ.pop("CLOTHFLING_VERBOSE", None)
        for category in (FutureWarning, DeprecationWarning):  # torch's and onnx's, not the user's to fix
            warnings.filterwarnings("ignore", category=category)
        os.environ.setdefault("TORCH_LOGS", "-onnx")  # "torchvision is not installed" (read at torch import)
        with _native_stderr_hidden():  # the "no CUDA driver" line is a C fprintf, past the log level
            wp.init()


@contextlib.contextmanager
def _native_stderr_hidden():
    """File descriptor 2 to /dev/null for the block (native code writes there, not to sys.stderr)."""
    sys.stderr.flush()
    saved, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def compile_notice(device: str) -> None:
    """One line before a first run's kernel compile, which would otherwise look like a hang."""
    from clothfling.sim.xpbd.numba.backend import kernels_on_disk

    if device == "cpu" and not kernels_on_disk():
        print("clothfling: compiling the cloth kernels, first run only (about a minute) ...", file=sys.stderr)


def split_verbose(argv: list[str]) -> tuple[list[str], bool]:
    """``--verbose`` may appear anywhere; it is ours, not a subcommand's."""
    return [a for a in argv if a != VERBOSE_FLAG], VERBOSE_FLAG in argv


_LINE_BREAKERS = {c: f"\\x{c:02x}" for c in (*range(32), *range(127, 160)) if c != 9} | {
    0x2028: "\\u2028",
    0x2029: "\\u2029",
}


def one_line(message: str) -> str:
    """``message`` with every control character escaped (``\\x0a`` for a newline): a value the user typed
    (a file name with a newline, an ANSI escape) can neither break the one-line error nor drive the
    terminal."""
    return message.translate(_LINE_BREAKERS)


def printable_file_names() -> None:
    """A file name that is not UTF-8 (Python holds its bytes as surrogate escapes) goes to stdout as its
    own bytes, as ``ls`` prints it, instead of a UnicodeEncodeError after the work is done (a strict
    stdout: en_US.UTF-8 and most desktop locales); a stdout in another encoding gets backslash escapes."""
    out = sys.stdout
    if hasattr(out, "reconfigure") and out.errors == "strict":
        utf8 = (out.encoding or "").lower().replace("-", "") == "utf8"
        out.reconfigure(errors="surrogateescape" if utf8 else "backslashreplace")


def _flag(arg) -> str:
    try:
        return str(arg.display_name())
    except Exception:  # tyro internals: keep a usable message whatever its version
        return "argument"


def _event_line(event) -> str | None:
    """One line for a tyro parse-error event, or None to let tyro print its own box."""
    from tyro import _errors as te

    if isinstance(event, te.InvalidChoice):
        allowed = ", ".join(str(c) for c in event.choices)
        return f"{_flag(event.argument)} = {event.value!r} is not allowed; choose one of {allowed}"
    if isinstance(event, te.InstantiationFailure):
        name = _flag(event.argument) if event.argument is not None else "argument"
        got = re.search(r"from \[(.*?)\]", event.message)
        want = re.search(r"no type matching (.+?) could be instantiated", event.message)
        if got and want:
            return f"{name} = {got.group(1)} has the wrong type; allowed {want.group(1)}"
        first = event.message.strip().splitlines()[0] if event.message.strip() else "invalid value"
        number = re.match(
            r"(invalid literal for int\(\) with base \d+|could not convert string to float): (.*)",
            first,
        )
        if number:  # Python's wording, not the user's: say which type the flag takes
            kind = "int" if number.group(1).startswith("invalid") else "float"
            return f"{name} = {number.group(2)} has the wrong type; expected {kind}"
        return f"{name}: {first}"
    if isinstance(event, te.UnrecognizedArgs):
        return f"unrecognized arguments {' '.join(event.tokens)}; see {event.prog} --help"
    if isinstance(event, te.MissingSubcommand):
        names = ", ".join(event.subcommand_spec.parser_from_name)
        return f"a subcommand is needed; choose one of {names}"
    if isinstance(event, te.MissingArgs):
        names = ", ".join(_flag(a.arg) for a in event.missing_arguments)
        return f"missing required argument {names}; see {event.prog} --help"
    if isinstance(event, te.BadValue):
        return f"{_flag(event.argument)}: bad or missing value; see {event.prog} --help"
    return None


@contextlib.contextmanager
def one_line_parse_errors():
    """Turn tyro's parse errors into ``UsageError`` (tyro's private hook; its box if the hook is gone)."""
    try:
        from tyro import _errors as te

        hook = te.on_parse_error
    except (ImportError, AttributeError):
        yield
        return

    def handle(event) -> None:
        line = _event_line(event)
        if line is not None:
            raise UsageError(line)

    with hook(handle):
        yield


@contextlib.contextmanager
def config_warnings_as_lines():
    """Each ``ConfigWarning`` once, as one ``clothfling: warning:`` line on stderr like the CLI's other
    warnings (not Python's two-line file:line form); any other warning is shown as it was."""
    shown, seen = warnings.showwarning, set()

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if not issubclass(category, ConfigWarning):
            shown(message, category, filename, lineno, file, line)
        elif str(message) not in seen:
            seen.add(str(message))
            print(f"clothfling: warning: {one_line(str(message))}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def os_error_line(err: OSError) -> str:
    """``<file>: <reason> [ERRNO]`` for a failed read or write."""
    name = errno.errorcode.get(err.errno or 0, "")
    where = err.filename if err.filename is not None else "a file"
    return f"cannot write or read {where}: {err.strerror or err} [{name}]".replace(" []", "")


def check_output(path: Path, flag: str, suffixes: tuple[str, ...] = ()) -> None:
    """Refuse an output file that is a folder, sits under a file, or has a suffix its writer cannot make.

    Checked before any work: a bad path is answered at once and nothing is written.
    """
    if suffixes and path.suffix.lower() not in suffixes:
        raise ConfigError(f"{flag} {path} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise ConfigError(f"{flag} {path} is a folder; pass a file path")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(
                    f"{flag} {path} is under {parent}, which is a file; pass a path in a folder"
                )
            if not os.access(parent, os.W_OK):
                raise ConfigError(f"{flag} {path}: folder {parent} is not writable")
            break
