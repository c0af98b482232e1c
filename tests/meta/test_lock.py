"""The hash locks cannot drift: every pin carries sha256 hashes, the two files agree, CI checks them.

pip itself refuses a missing or wrong hash in CI (docs/reliability.md); these tests catch in seconds,
without an index, a lock file edited by hand, a CI install line that lost ``--require-hashes`` or its
``--no-build-isolation``, and a re-lock that would silently add or change a pin.
"""

from __future__ import annotations

import re
import shlex
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import lock_requirements as lock  # noqa: E402

HASH = re.compile(r"^\s+--hash=sha256:[0-9a-f]{64}( \\)?$")


def pip_installs() -> list[list[str]]:
    """The argv after ``pip install`` of each install line of .ci/run."""
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    return [shlex.split(line.split("pip install", 1)[1]) for line in lines if " pip install " in line]


@pytest.mark.parametrize("name", sorted(lock.FILES))
def test_every_pin_has_hashes(name):
    text = lock.FILES[name].read_text()
    header, pins = lock.split_lock(text)
    assert "lock_requirements.py" in header  # says how to regenerate it
    blocks = re.split(r"\n(?=[A-Za-z0-9])", text[len(header) :])
    assert len(blocks) == len(pins) > 0
    for block in blocks:
        pin, *hashes = [line for line in block.splitlines() if line and not line.startswith("#")]
        assert hashes and all(HASH.match(h) for h in hashes), pin
        assert hashes[-1].endswith(tuple("0123456789abcdef")), f"{pin}: the last hash ends its block"


def test_shared_pins_agree_and_torch_stays_cpu():
    dev = lock.split_lock(lock.FILES["dev"].read_text())[1]
    build = lock.split_lock(lock.FILES["build"].read_text())[1]
    lock.check_shared(dev, build)
    assert {"numpy", "setuptools"} <= set(lock.by_name(dev)) & set(lock.by_name(build))
    assert lock.by_name(dev)["torch"] == "torch==2.13.0"
    with pytest.raises(SystemExit, match="numpy==2.4.6 in requirements-dev.txt but numpy==2.4.5"):
        lock.check_shared(["numpy==2.4.6"], ["numpy==2.4.5"])


def test_ci_installs_only_hashed_files_and_never_builds_isolated():
    installs = pip_installs()
    assert len(installs) == 3
    assert all("--require-hashes" in argv for argv in installs[:2])
    assert [a[a.index("-r") + 1] for a in installs[:2]] == ["requirements-build.txt", "requirements-dev.txt"]
    assert "--no-build-isolation" in installs[1]  # movement_primitives' sdist
    assert installs[2][-2:] == ["-e", "."] and {"--no-deps", "--no-build-isolation"} <= set(installs[2])
    assert not any("--upgrade" in a or "-U" in a for a in installs)


def test_respell_keeps_spelling_and_refuses_drift():
    compiled = "gitpython==3.2.1 \\\n    --hash=sha256:" + "a" * 64 + "\ntorch==2.13.0+cpu \\\n    --hash=x\n"
    out = lock.respell(compiled, ["torch==2.13.0", "GitPython==3.2.1"])
    assert out.splitlines()[0] == "GitPython==3.2.1 \\" and out.splitlines()[2] == "torch==2.13.0 \\"
    with pytest.raises(SystemExit, match="added gitpython==3.2.1"):
        lock.respell(compiled, ["torch==2.13.0"])
    with pytest.raises(SystemExit, match="changed GitPython==3.2.0 to 3.2.1"):
        lock.respell(compiled, ["torch==2.13.0", "GitPython==3.2.0"])
    with pytest.raises(SystemExit, match="left out numpy"):
        lock.respell(compiled, ["torch==2.13.0", "GitPython==3.2.1", "numpy==2.4.6"])
    assert not lock.same_version("2.13.0", "2.13.1+cpu")
