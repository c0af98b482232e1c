"""What ``scripts/chaos.py`` checks after every kill and at the end.

After a kill: every file under an output folder is complete and valid by its kind (JSON parses, a
checkpoint loads with ``weights_only``, NPZ arrays read, PNG decodes, MP4 counts its frames, ONNX
passes the checker, CSV rows are whole, text ends in a newline, TensorBoard records pass their CRCs) or
is an atomic write's temporary file (``.<name>.<random>.tmp``, or a file in a temporary folder named
alike; never read as data). At the end: every file equals the uninterrupted run's, tensors with
``torch.equal``, NPZ arrays with ``np.array_equal`` (the zip members carry the time of writing), a
TorchScript file record by record (``_script_record``: its id and the order of its constant lines vary
from process to process), everything else byte for byte. TensorBoard event files are not compared:
each holds the wall time of every scalar and the writer's start time in its name.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import struct
import zipfile
from pathlib import Path

import numpy as np
import torch

from clothfling.atomic import within_temporary


class ChaosError(AssertionError):
    """A file that is neither complete nor absent, or a result that differs from the reference."""


def files(root: Path) -> list[Path]:
    """Every file under ``root``, sorted."""
    return sorted(p for p in root.rglob("*") if p.is_file())


def temporaries(root: Path) -> set[Path]:
    """Temporary files of atomic writes under ``root``, and the files in temporary folders (a kill
    inside a write leaves one)."""
    return {p for p in files(root) if within_temporary(p, root)}


def _is_events(path: Path) -> bool:
    return path.name.startswith("events.out.tfevents.")


def _events(path: Path) -> bool:
    """TFRecord framing (length, masked CRC-32C of the length, data, masked CRC of the data) checked for
    every complete record; True when the last record is cut short (an append-only log, which TensorBoard
    reads up to the cut). A complete record with a bad CRC is corrupt."""
    from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import masked_crc32c

    data, at = path.read_bytes(), 0
    while at < len(data):
        if at + 12 > len(data):
            return True
        head = data[at : at + 8]
        (n,) = struct.unpack("<Q", head)
        (crc,) = struct.unpack("<I", data[at + 8 : at + 12])
        if crc != masked_crc32c(head):
            raise ChaosError(f"{path}: record at byte {at} has a bad length CRC")
        if at + 16 + n > len(data):
            return True
        body = data[at + 12 : at + 12 + n]
        if struct.unpack("<I", data[at + 12 + n : at + 16 + n])[0] != masked_crc32c(body):
            raise ChaosError(f"{path}: record at byte {at} has a bad data CRC")
        at += 16 + n
    return False


def _csv(path: Path) -> None:
    """Whole rows of numbers under a header (metrics.csv appends one row per write; exports are atomic)."""
    text = path.read_text(encoding="utf-8")
    if not text.endswith("\n"):
        raise ChaosError(f"{path}: the last row is cut short")
    rows = list(csv.reader(io.StringIO(text)))
    for i, row in enumerate(rows[1:], 2):
        if len(row) != len(rows[0]):
            raise ChaosError(f"{path}: line {i} has {len(row)} fields, the header {len(rows[0])}")
        for cell in row:
            if cell:
                float(cell)


def _scripted(path: Path) -> bool:
    with zipfile.ZipFile(path) as z:
        return any(n.endswith("/constants.pkl") for n in z.namelist())


def _pt(path: Path) -> None:
    """A checkpoint loads with ``weights_only``; a TorchScript archive loads with ``torch.jit.load``."""
    if _scripted(path):
        torch.jit.load(str(path))
    else:
        torch.load(path, weights_only=True)


def _npz(path: Path) -> None:
    with np.load(path, allow_pickle=False) as z:
        for key in z.files:
            z[key]


def _png(path: Path) -> None:
    from PIL import Image

    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        im.load()


def _video(path: Path) -> None:
    import imageio.v2 as imageio

    with imageio.get_reader(path) as reader:
        if sum(1 for _ in reader) == 0:
            raise ChaosError(f"{path}: no frames")


def _onnx(path: Path) -> None:
    import onnx

    onnx.checker.check_model(onnx.load(str(path)))


def _text(path: Path) -> None:
    if not path.read_text(encoding="utf-8").endswith("\n"):
        raise ChaosError(f"{path}: text cut short (no final newline)")


def _gz(path: Path) -> None:
    for line in gzip.decompress(path.read_bytes()).decode("utf-8").splitlines():
        json.loads(line)


def _json(path: Path) -> None:
    json.loads(path.read_text(encoding="utf-8"))


def _lock(path: Path) -> None:
    held = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(held, dict) or not isinstance(held.get("pid"), int):
        raise ChaosError(f"{path}: a lock without a pid")


CHECKS = {
    ".json": _json,
    ".csv": _csv,
    ".pt": _pt,
    ".npz": _npz,
    ".png": _png,
    ".mp4": _video,
    ".gif": _video,
    ".onnx": _onnx,
    ".md": _text,
    ".txt": _text,
    ".gz": _gz,
}


def check_tree(root: Path) -> tuple[int, int]:
    """(files checked, TensorBoard files with a cut last record); raises ChaosError on the first file
    that is not complete and valid. Temporary files (and those in temporary folders) are skipped: no
    reader ever opens them."""
    checked = cut = 0
    for path in files(root):
        if within_temporary(path, root):
            continue
        try:
            if _is_events(path):
                cut += _events(path)
            elif path.name == ".lock":
                _lock(path)
            elif path.suffix in CHECKS:
                CHECKS[path.suffix](path)
            else:
                raise ChaosError(f"{path}: no check for this kind of file")
        except ChaosError:
            raise
        except Exception as err:  # whatever the reader raised: the file is not complete and valid
            raise ChaosError(f"{path}: {type(err).__name__}: {err}") from err
        checked += 1
    return checked, cut


def _equal(a, b, where: str) -> int:
    """Tensors compared in two loaded checkpoints (recursively); raises on any difference."""
    if torch.is_tensor(a):
        if not (torch.is_tensor(b) and a.dtype == b.dtype and torch.equal(a, b)):
            raise ChaosError(f"{where}: tensors differ")
        return 1
    if isinstance(a, dict):
        if not isinstance(b, dict) or a.keys() != b.keys():
            raise ChaosError(f"{where}: keys differ")
        return sum(_equal(a[k], b[k], f"{where}.{k}") for k in a)
    if isinstance(a, (list, tuple)):
        if type(a) is not type(b) or len(a) != len(b):
            raise ChaosError(f"{where}: lengths differ")
        return sum(_equal(x, y, f"{where}[{i}]") for i, (x, y) in enumerate(zip(a, b, strict=True)))
    if a != b:
        raise ChaosError(f"{where}: {a!r} != {b!r}")
    return 0


def _bytes_differing(a: bytes, b: bytes) -> int:
    return abs(len(a) - len(b)) + sum(x != y for x, y in zip(a, b, strict=False))


def _script_record(name: str, a: bytes, b: bytes) -> bool:
    """Two records of a TorchScript archive hold the same. Its ``.data/serialization_id`` is a hash of
    the records, so it is not compared; generated code declares a module's ``Final`` constants in the
    order of a Python set, which changes with the process's string hashing (``in_features`` before or
    after ``out_features``), so those lines are compared as a set. Everything else, byte for byte."""
    if a == b or name.endswith("/.data/serialization_id"):
        return True
    if not ("/code/" in name and name.endswith(".py")):
        return False
    lines_a, lines_b = a.splitlines(), b.splitlines()
    final_a, final_b = ([x for x in lines if b": Final[" in x] for lines in (lines_a, lines_b))
    rest_a, rest_b = ([x for x in lines if b": Final[" not in x] for lines in (lines_a, lines_b))
    return rest_a == rest_b and sorted(final_a) == sorted(final_b)


def _compare_script(a: Path, b: Path, rel: Path) -> int:
    """A TorchScript file against the reference's, record by record; the bytes compared."""
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        if za.namelist() != zb.namelist():
            raise ChaosError(f"{rel}: records {za.namelist()} vs {zb.namelist()}")
        for name in za.namelist():
            da, db = za.read(name), zb.read(name)
            if not _script_record(name, da, db):
                raise ChaosError(f"{rel}: record {name}: {_bytes_differing(da, db)} bytes differ")
        return a.stat().st_size


def compare_trees(ref: Path, out: Path) -> dict[str, int]:
    """Every file of ``out`` against ``ref`` (same relative paths): counts of files, tensors and arrays
    compared and of bytes that differ (0, or this raises). ``out`` must hold no temporary file and no
    lock: the last command cleared what the kills left."""
    left = [p for p in files(out) if within_temporary(p, out) or p.name == ".lock"]
    if left:
        raise ChaosError(f"left behind after the last run: {', '.join(map(str, left))}")
    names = {p.relative_to(ref) for p in files(ref) if not _is_events(p)}
    got = {p.relative_to(out) for p in files(out) if not _is_events(p)}
    if names != got:
        raise ChaosError(
            f"files differ: only in the reference {sorted(names - got)}, only here {sorted(got - names)}"
        )
    counts = {"files": 0, "tensors": 0, "arrays": 0, "bytes_compared": 0, "bytes_differing": 0}
    for rel in sorted(names):
        a, b = ref / rel, out / rel
        counts["files"] += 1
        if rel.suffix == ".npz":
            with np.load(a) as za, np.load(b) as zb:
                if za.files != zb.files:
                    raise ChaosError(f"{rel}: arrays {za.files} vs {zb.files}")
                for key in za.files:
                    if za[key].dtype != zb[key].dtype or not np.array_equal(za[key], zb[key]):
                        raise ChaosError(f"{rel}: array {key} differs")
                    counts["arrays"] += 1
            continue
        if rel.suffix == ".pt" and not _scripted(a):  # a checkpoint: every leaf, tensors bit for bit
            counts["tensors"] += _equal(
                torch.load(a, weights_only=True), torch.load(b, weights_only=True), str(rel)
            )
            continue
        if rel.suffix == ".pt":  # TorchScript: its records (weights, pickles, code)
            counts["bytes_compared"] += _compare_script(a, b, rel)
            continue
        da, db = a.read_bytes(), b.read_bytes()
        counts["bytes_compared"] += len(da)
        counts["bytes_differing"] += _bytes_differing(da, db)
        if da != db:
            raise ChaosError(f"{rel}: {_bytes_differing(da, db)} bytes differ")
    return counts
