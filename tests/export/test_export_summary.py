"""``scripts/export_summary.py``: counts and worst ratios of a hand-made export report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from clothfling.robot.limits import LIMIT_KINDS

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "export_summary.py"


def _cloth(ratios: dict[str, float]) -> dict:
    use = {k: {"ok": ratios.get(k, 0.5) <= 1.0, "ratio": ratios.get(k, 0.5)} for k in LIMIT_KINDS}
    return {"limits": {"panda": use, "fr3": use}}


def test_the_summary_counts_each_limit_and_names_the_position_breaks(tmp_path):
    cloths = [_cloth({"qdd": 2.0}), _cloth({"q": 1.1, "qdd": 3.0}), _cloth({})]
    report = {"source": "x/policy.pt", "seed": 7, "n_cloths": 3, "placement_only": False}
    report["passed"] = {"panda": 1, "fr3": 1}
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "report.json").write_text(json.dumps(report | {"cloths": cloths}))
    out = tmp_path / "summary.json"
    subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), str(tmp_path / "run")], check=True)
    got = json.loads(out.read_text())["run"]
    assert got["passed_by_limit"] == {"q": 2, "qd": 3, "qdd": 1, "jerk": 3, "cart_speed": 3, "cart_acc": 3}
    assert got["q_broken"] == [1] and got["passed_all"] == 1
    assert got["ratio_max"]["qdd"] == 3.0 and got["ratio_median"]["qdd"] == 2.0
