"""Release hygiene (issue 34 item 5): the sdist and wheel build, and the wheel alone, installed in a fresh
venv, gives a working ``clothfling`` (its help, and an eval on the ``ci`` preset).

Offline by design: the build runs without isolation on this venv's setuptools, and the fresh venv gets
the dependencies through a path file pointing at this venv's site-packages (directories named in a
``.pth`` are not scanned for ``.pth`` files, so this venv's editable clothfling is not among them): the
clothfling it imports is the wheel's, which the test checks.
"""

import os
import site
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import pytest

import clothfling
from clothfling.eval.results import read_results

ROOT = Path(__file__).resolve().parents[2]


def _run(args, env=None) -> subprocess.CompletedProcess:
    """Run without PYTHONPATH: the fresh venv must import the wheel's clothfling, not a source tree."""
    env = {k: v for k, v in (env or os.environ).items() if k != "PYTHONPATH"}
    done = subprocess.run(args, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, (args, done.stdout[-2000:], done.stderr[-2000:])
    return done


def test_version_is_written_once():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in meta and meta["dynamic"] == ["version"]
    assert f"## {clothfling.__version__} " in (ROOT / "CHANGELOG.md").read_text()


def test_wheel_installs_alone_and_runs(tmp_path):
    pytest.importorskip("build")
    dist = tmp_path / "dist"
    _run(
        [
            sys.executable,
            "-m",
            "build",
            "--no-isolation",
            "--sdist",
            "--wheel",
            "--outdir",
            str(dist),
            str(ROOT),
        ]
    )
    wheel = next(dist.glob(f"clothfling-{clothfling.__version__}-py3-none-any.whl"))
    assert next(dist.glob(f"clothfling-{clothfling.__version__}.tar.gz"))
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    purelib = Path(
        _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    )
    (purelib / "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "-q",
            "--no-deps",
            "--no-index",
            str(wheel),
        ]
    )
    where = _run(
        [str(py), "-c", "import clothfling; print(clothfling.__file__, clothfling.__version__)"]
    ).stdout
    assert where.startswith(str(purelib)) and clothfling.__version__ in where
    cli = env_dir / "bin" / "clothfling"
    assert "train" in _run([str(cli), "--help"]).stdout
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(_run([str(cli), "config", "--preset", "ci"]).stdout)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    done = _run([str(cli), "eval", str(run), "--untrained", "--cloths", "2", "--no-progress"], env=env)
    assert "compiling the cloth kernels, first run only" in done.stderr  # an empty numba cache
    assert "CUDA driver" not in done.stderr  # Warp's native no-driver line only with --verbose
    result = read_results(run / "eval_untrained.json")  # the per-cloth rows sit beside it, gzipped
    assert result["n_cloths"] == 2 and len(result["per_cloth"]) == 2
