"""The README cannot drift: its main command runs as written, with only ``--preset ci`` and ``--out``.

This is in the CI suite on purpose (no ``slow`` marker): a README whose main command breaks or stops
writing what it promises fails CI. ``--preset ci`` keeps the training to seconds; everything else
(methods, ``--cloths``, the report, the figures and the video) is the README's own.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

from clothfling.cli import main

README = Path(__file__).resolve().parents[2] / "README.md"
OUTPUTS = (
    "REPORT.md",
    "results.json",
    "fig2_learning.png",
    "fig3_rollout.png",
    "fig4_envs.png",
    "rollout.mp4",
)


def readme_commands() -> tuple[list[str], str]:
    """The ``clothfling`` argv of the README's main command, and its test command."""
    blocks = re.findall(r"```bash\n(.*?)\n```", README.read_text(), flags=re.S)
    mains = [b for b in blocks if "&& clothfling " in b]
    tests = [b for b in blocks if "&& python -m pytest" in b]
    assert len(mains) == 1 and len(tests) == 1, "README needs exactly one main and one test command"
    main_cmd = mains[0].split("&& clothfling ", 1)[1]
    return shlex.split(main_cmd), tests[0].split(
        "&& ",
    )[-1]


def with_ci(argv: list[str], out: Path) -> list[str]:
    """``argv`` with ``--preset`` set to ci and ``--out`` set to ``out``; nothing else changes."""
    res = list(argv)
    for flag, value in (("--preset", "ci"), ("--out", str(out))):
        assert flag in res, f"the README's main command has no {flag}"
        res[res.index(flag) + 1] = value
    return res


def test_readme_test_command_is_what_ci_runs():
    _, test_cmd = readme_commands()
    ci = (README.parent / ".ci" / "run").read_text()
    assert test_cmd in ci.splitlines(), f"{test_cmd!r} is not a line of .ci/run"


def test_readme_main_command_runs_and_writes_what_it_promises(tmp_path):
    argv, _ = readme_commands()
    out = tmp_path / "results"
    assert main(with_ci(argv, out)) == 0
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
    results = json.loads((out / "results.json").read_text())
    cloths = int(argv[argv.index("--cloths") + 1])
    methods = argv[argv.index("--methods") + 1 :]
    methods = methods[: next((i for i, a in enumerate(methods) if a.startswith("--")), len(methods))]
    assert sorted(results) == sorted(methods)
    for m in methods:
        assert results[m]["n_cloths"] == cloths
        cov = results[m]["coverage"]["height_aware"]["mean"]
        assert 0.0 <= cov <= 1.2, cov
    report = (out / "REPORT.md").read_text()
    assert "Table I" in report and "Table II" in report
