"""Atomic file writes: a temporary file in the same folder, fsync, then ``os.replace``.

A killed process leaves either the old file or the new one, never half of one; used for checkpoints,
configs, eval results, reports and bench JSON. A failed write (a full disk, a folder that is not
writable) removes its temporary file and leaves the old file as it was, so no data is ever lost.

``failpoint`` is a test hook: with ``CLOTHFLING_FAULT=<point>@<n>`` in the environment the process
SIGKILLs itself the n-th time it passes ``<point>``, which lets tests kill a run at an exact moment
(mid-rollout, mid-update, mid-checkpoint-write) instead of hoping a timer lands there.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import signal
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import torch

FAULT_ENV = "CLOTHFLING_FAULT"
_passes: Counter[str] = Counter()


def failpoint(point: str) -> None:
    """Signal this process at the n-th pass of ``point`` when ``$CLOTHFLING_FAULT`` is ``point@n[:SIG]``.

    SIG defaults to SIGKILL; SIGTERM or SIGINT test the graceful stop at the same exact moment.
    """
    spec = os.environ.get(FAULT_ENV)
    if not spec:
        return
    where, _, sig = spec.partition(":")
    name, _, nth = where.partition("@")
    if name != point:
        return
    _passes[point] += 1
    if _passes[point] == int(nth or 1):
        os.kill(os.getpid(), getattr(signal, sig or "SIGKILL"))


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable (POSIX: a directory entry lives in the directory's data)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # not supported here (e.g. some network filesystems): the rename is still atomic
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _make_parents(path: Path) -> Path | None:
    """Create ``path``'s missing parent folders; return the topmost one made (to remove on failure)."""
    first = next((p for p in [*reversed(path.parents)] if not p.exists()), None)
    path.parent.mkdir(parents=True, exist_ok=True)
    return first


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder.

    On any failure the temporary file and any folder made for it are removed and the OSError names
    ``path``: the disk is left as it was.
    """
    made = _make_parents(path)
    try:
        _write_replace(path, data)
    except OSError as err:
        _undo(made)
        raise OSError(err.errno, err.strerror, str(path)) from err
    except BaseException:
        _undo(made)
        raise
    _fsync_dir(path.parent)


def _undo(made: Path | None) -> None:
    if made is not None:
        shutil.rmtree(made, ignore_errors=True)


def _write_replace(path: Path, data: bytes) -> None:
    """The temporary file, written and fsynced, renamed over ``path``; removed if anything fails."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            half = len(data) // 2
            f.write(data[:half])
            f.flush()
            failpoint("write")  # a kill here leaves half a temporary file and the old target intact
            f.write(data[half:])
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def is_temporary(path: Path) -> bool:
    """A temporary file of an atomic write, ``.<name>.<random>.tmp`` (or ``....tmp.<suffix>`` from
    ``atomic_output``), or a temporary folder named alike (``temporary_folder``): left only by a write
    that a kill cut short, never data. Files inside such a folder are temporary too (``within_temporary``)."""
    name = path.name
    return name.startswith(".") and (name.endswith(".tmp") or ".tmp." in name)


def within_temporary(path: Path, root: Path) -> bool:
    """``path`` or one of its folders below ``root`` is temporary (a killed write's leftover)."""
    rel = path.relative_to(root)
    return any(is_temporary(p) for p in (rel, *rel.parents))


def remove_temporaries(folder: Path, names: tuple[str, ...] | None = None) -> None:
    """Delete the temporary files and folders that killed writes left in ``folder`` (a writer does this
    on start). ``names``: only those of writes of these file names (``.<name>.<random>.tmp...``), for a
    folder the writer does not own, where another program's ``.x.tmp`` must stay."""
    if not folder.is_dir():
        return
    for path in folder.iterdir():
        if not is_temporary(path):
            continue
        if names is not None and not any(path.name.startswith(f".{n}.") for n in names):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        elif path.is_file():
            path.unlink(missing_ok=True)


def temporary_folder(path: Path) -> tempfile.TemporaryDirectory:
    """A folder beside ``path`` for a library that writes several files in place (torch's ONNX exporter
    puts the weights in a ``.data`` file beside the model), named as a temporary of ``path``, so that
    what a kill leaves in it is known for a leftover and removed by ``remove_temporaries``."""
    return tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")


@contextlib.contextmanager
def atomic_output(path: Path):
    """A temporary path beside ``path`` for a library that writes files itself (a video encoder); it
    keeps ``path``'s suffix, by which such libraries pick the format. Renamed over ``path`` when the
    block succeeds, removed when it fails: a kill mid-encode leaves no half video under ``path``."""
    made = _make_parents(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        _undo(made)
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_torch_save(path: Path, obj: Any) -> None:
    """``torch.save`` through a temporary file, so a checkpoint is never half written."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())
