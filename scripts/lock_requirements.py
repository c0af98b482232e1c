"""Re-hash the exact pins of requirements-dev.txt and requirements-build.txt (issue 35 item 6).

    python scripts/lock_requirements.py [--pip-compile PATH] [--only dev|build]

A version is changed by editing its ``name==version`` line; this script then writes the hashes. It
reads each file's pins (hashes dropped), lets pip-compile (pip-tools 7.6.2, in a throwaway venv unless
``--pip-compile`` names one) resolve them under pip's own configuration (indexes, find-links) and write
a sha256 for every file of each pinned version on every index, all platforms, and rewrites the file:
its header comment kept, each pin spelled as before (pip-compile would lower-case names and write
torch's local label, ``2.13.0+cpu``). It refuses to write when the resolver adds a package or changes a
version (a new dependency is pinned by hand, knowingly) and when the two files pin a shared package
differently. About 8 minutes for requirements-dev.txt: every file's hash is read or computed.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FILES = {"dev": ROOT / "requirements-dev.txt", "build": ROOT / "requirements-build.txt"}
PIP_TOOLS = ("pip==26.3.1", "pip-tools==7.6.2")
# pip's configuration (pip config list) supplies the indexes and find-links; the lock does not name them.
COMPILE_FLAGS = (
    "--generate-hashes",
    "--allow-unsafe",
    "--no-annotate",
    "--no-header",
    "--strip-extras",
    "--no-emit-index-url",
    "--no-emit-find-links",
)
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+?)\s*\\?\s*$")


def canon(name: str) -> str:
    """PEP 503 name, so that ``GitPython`` and pip-compile's ``gitpython`` are one package."""
    return re.sub(r"[-_.]+", "-", name).lower()


def split_lock(text: str) -> tuple[str, list[str]]:
    """(header, pins): the leading comment block, and each ``name==version`` with its hashes dropped."""
    lines = text.splitlines()
    n_head = next((i for i, line in enumerate(lines) if line and not line.startswith("#")), len(lines))
    pins = []
    for line in lines[n_head:]:
        if line.startswith((" ", "#")) or not line:
            continue
        match = PIN.match(line)
        if match is None:
            raise SystemExit(f"lock: {line!r} is not a name==version pin")
        pins.append(f"{match[1]}=={match[2]}")
    return "\n".join(lines[:n_head]) + "\n", pins


def by_name(pins: list[str]) -> dict[str, str]:
    """Canonical name -> the pin line as written."""
    return {canon(pin.split("==")[0]): pin for pin in pins}


def same_version(asked: str, got: str) -> bool:
    """``==2.13.0`` is met by 2.13.0 and by a local build such as 2.13.0+cpu (PEP 440)."""
    return got == asked or got.split("+")[0] == asked


def respell(compiled: str, pins: list[str]) -> str:
    """pip-compile's output with each pin line spelled as in ``pins``; refuses added or changed pins."""
    asked = by_name(pins)
    out, seen = [], set()
    for line in compiled.splitlines():
        match = PIN.match(line)
        if match is None:
            out.append(line)
            continue
        key = canon(match[1])
        if key not in asked:
            raise SystemExit(f"lock: the resolver added {match[1]}=={match[2]}; pin it by hand and rerun")
        if not same_version(asked[key].split("==")[1], match[2]):
            raise SystemExit(f"lock: the resolver changed {asked[key]} to {match[2]}")
        out.append(asked[key] + " \\")
        seen.add(key)
    missing = sorted(set(asked) - seen)
    if missing:
        raise SystemExit(f"lock: pip-compile left out {', '.join(missing)}")
    return "\n".join(out) + "\n"


def check_shared(dev: list[str], build: list[str]) -> None:
    """A package in both files (setuptools, numpy) must have one version, or CI would install two."""
    d, b = by_name(dev), by_name(build)
    for key in sorted(set(d) & set(b)):
        if d[key].split("==")[1] != b[key].split("==")[1]:
            raise SystemExit(f"lock: {d[key]} in requirements-dev.txt but {b[key]} in requirements-build.txt")


def tool_venv(folder: Path) -> Path:
    """pip-compile in a fresh venv under ``folder`` (a lock tool never enters the project's env)."""
    venv.create(folder, with_pip=True)
    python = folder / "bin" / "python"
    for spec in PIP_TOOLS:
        subprocess.run([python, "-m", "pip", "install", "-q", spec], check=True)
    return folder / "bin" / "pip-compile"


def compile_pins(pip_compile: Path, pins: list[str], folder: Path) -> str:
    """pip-compile's hashed lock of exactly ``pins`` (one per line of a temporary .in file)."""
    src, dst = folder / "pins.in", folder / "pins.txt"
    src.write_text("\n".join(pins) + "\n")
    dst.unlink(missing_ok=True)
    cmd = [pip_compile, "--quiet", *COMPILE_FLAGS, "--output-file", dst, src]
    subprocess.run(cmd, check=True, cwd=folder)
    return dst.read_text()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pip-compile", type=Path, help="an existing pip-compile (pip-tools 7.6.2)")
    ap.add_argument("--only", choices=sorted(FILES), help="re-hash one file")
    args = ap.parse_args(argv)
    from clothfling.atomic import atomic_write_text  # the project's env; only the writes need it

    locks = {name: split_lock(path.read_text()) for name, path in FILES.items()}
    check_shared(locks["dev"][1], locks["build"][1])
    with tempfile.TemporaryDirectory(prefix="lock-") as tmp:
        pip_compile = args.pip_compile or tool_venv(Path(tmp) / "venv")
        for name in [args.only] if args.only else sorted(FILES):
            header, pins = locks[name]
            body = respell(compile_pins(pip_compile, pins, Path(tmp)), pins)
            atomic_write_text(FILES[name], header + body)
            print(f"{FILES[name].name}: {len(pins)} pins, {body.count('--hash=sha256:')} hashes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
