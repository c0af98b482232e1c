"""The limit report: each trajectory's worst use of every Panda and FR3 limit, with margins and places.

A limit's ratio is |value| / limit at its worst sample (joint position: |q - mid| / half-range, 1 at the
nearer bound); margin is limit - |value| in the limit's unit, and margin_pct = 100 (1 - ratio). A
trajectory breaks a table when any ratio exceeds 1; the message names arm, joint, time, limit and excess.
"""

from __future__ import annotations

from clothfling.robot import panda
from clothfling.robot.limits import LIMIT_KINDS, Worst

UNITS = {
    "q": "rad",
    "qd": "rad/s",
    "qdd": "rad/s^2",
    "jerk": "rad/s^3",
    "cart_speed": "m/s",
    "cart_acc": "m/s^2",
}
TOL = 1e-9
"""Ratios up to 1 + TOL pass (rounding at a limit that is met exactly)."""


def worst_json(w: Worst, kind: str, t: list[float] | None) -> dict:
    """One limit's worst sample (batch of one) as JSON: ratio, margin, value, limit, place and time."""
    joint = int(w.joint[0])
    sample = int(w.sample[0])
    return {
        "ok": float(w.ratio[0]) <= 1.0 + TOL,
        "ratio": float(w.ratio[0]),
        "margin": float(w.margin[0]),
        "margin_pct": 100.0 * (1.0 - float(w.ratio[0])),
        "value": float(w.value[0]),
        "limit": float(w.limit[0]),
        "unit": UNITS[kind],
        "arm": int(w.arm[0]) + 1,
        "joint": joint + 1 if joint >= 0 else None,
        "t_s": None if t is None else t[sample],
        "first_over_t_s": None if t is None or int(w.first_over[0]) < 0 else t[int(w.first_over[0])],
    }


def table_json(model: str) -> dict:
    """A limit table as JSON (joint lists arm-independent, 7 entries each)."""
    lim = panda.limits(model=model)
    return {
        "q_min": lim.q_min.tolist(),
        "q_max": lim.q_max.tolist(),
        "qd_max": lim.qd_max.tolist(),
        "qdd_max": lim.qdd_max.tolist(),
        "jerk_max": lim.jerk_max.tolist(),
        "cart_speed_max": lim.cart_speed_max,
        "cart_acc_max": lim.cart_acc_max,
    }


def violations(limits: dict[str, dict], model: str, name: str) -> list[str]:
    """One line per broken limit of ``model`` in a trajectory's report entry ``limits``."""
    out = []
    for kind in LIMIT_KINDS:
        w = limits[model][kind]
        if w["ok"]:
            continue
        where = f"arm {w['arm']}" + (f" joint {w['joint']}" if w["joint"] else " TCP")
        over = abs(w["value"]) - abs(w["limit"]) if kind != "q" else -w["margin"]
        out.append(
            f"{name}: {model} {kind} limit broken at {where}, t = {w['t_s']:.3f} s: "
            f"{w['value']:.4g} {w['unit']} against {w['limit']:.4g} {w['unit']} "
            f"({over:.4g} {w['unit']} over, ratio {w['ratio']:.3f}; first over the limit at "
            f"t = {w['first_over_t_s']:.3f} s)"
        )
    return out


def summary_line(name: str, entry: dict) -> str:
    """One line per cloth: length, duration, then per table pass/fail and the worst ratios."""
    parts = [f"{name}: length {entry['length_m']:.3f} m, {entry['duration_s']:.2f} s"]
    for model, table in entry["limits"].items():
        ok = "ok" if all(w["ok"] for w in table.values()) else "BROKEN"
        ratios = " ".join(f"{k} {table[k]['ratio']:.2f}" for k in LIMIT_KINDS)
        parts.append(f"{model} {ok} ({ratios})")
    return "; ".join(parts)


__all__ = ["TOL", "UNITS", "summary_line", "table_json", "violations", "worst_json"]
