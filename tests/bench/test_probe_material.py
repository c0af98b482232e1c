"""The probe-to-material regression: its ridge fit against numpy's, and its physics as asked."""

import numpy as np
import pytest
import torch

from clothfling.bench.materials import PROBES, probe_env, probe_material_section, ridge_r2
from clothfling.bench.runner import BenchOpts


def test_ridge_r2_matches_an_independent_normal_equation_fit():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(80, 5, generator=g, dtype=torch.float64)
    y = x @ torch.randn(5, 2, generator=g, dtype=torch.float64) + 0.1 * torch.randn(80, 2, generator=g)
    fit, test = slice(0, 60), slice(60, 80)
    xf, xt, yf, yt = (a.numpy() for a in (x[fit], x[test], y[fit], y[test]))
    mu, sd = xf.mean(0), xf.std(0, ddof=1)
    zf = np.c_[(xf - mu) / sd, np.ones(60)]
    zt = np.c_[(xt - mu) / sd, np.ones(20)]
    reg = 0.01 * 60 * np.diag([1.0] * 5 + [0.0])  # the bias is not penalised
    w = np.linalg.solve(zf.T @ zf + reg, zf.T @ yf)
    want = 1 - ((zt @ w - yt) ** 2).sum(0) / ((yt - yt.mean(0)) ** 2).sum(0)
    got = ridge_r2(x[fit], y[fit], x[test], y[test], ridge=0.01).numpy()
    np.testing.assert_allclose(got, want, rtol=1e-9)


@pytest.mark.parametrize("air", [None, "off", "drag-lift"])
def test_the_probe_env_flies_in_the_air_asked_for(air):
    env = probe_env(PROBES["paper"], "cpu", air)
    assert env.cloth.air == (air or "drag-lift")  # None: the variety preset's own
    assert env.material.mode == "random"


def test_the_section_records_its_air_and_scores_every_target():
    out = probe_material_section(BenchOpts(quick=True, probe_air="off"))
    assert out["air"] == "off"
    for name in PROBES:
        r2 = out[name]["r2"]
        assert set(r2) == set(out["targets"]) and all(np.isfinite(v) and v <= 1.0 for v in r2.values())
