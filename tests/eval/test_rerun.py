"""Rerun recording: the .rrd read back with the rerun SDK holds every frame's mesh, the TCPs, the rewards."""

import numpy as np
import pytest
import torch

from clothfling.cli import main
from clothfling.eval.evaluate import run_policy
from clothfling.eval.rerun import terminal_values, write_rrd
from clothfling.presets import train_preset

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

torch.set_num_threads(1)


def _columns(path, entity: str, column: str) -> tuple[list, list]:
    """(times [s], values) of one entity's component over all its chunks, time-ordered."""
    times, values = [], []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path != entity:
            continue
        rb = chunk.to_record_batch()
        if "time" in rb.schema.names:
            times += [v.value / 1e9 for v in rb.column("time")]
        values += rb.column(column).to_pylist()
    order = np.argsort(times) if times else np.arange(len(values))
    return [times[i] for i in order] if times else [], [values[i] for i in order]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    env = run_policy(train_preset("ci"), torch.tensor([0.45, 0.7], dtype=torch.float64), None, 6)
    path = write_rrd(env, tmp_path_factory.mktemp("rrd") / "play.rrd")
    return env, path


def test_rrd_holds_mesh_frames_tcps_ground_and_rewards(recorded):
    env, path = recorded
    rec = env.recording
    entities = {c.entity_path for c in RrdReader(path).stream().to_chunks()}
    for e in range(2):
        for part in ("cloth", "tcp", "tcp_path/arm1", "tcp_path/arm2", "ground"):
            assert f"/env_{e}/{part}" in entities
        t, verts = _columns(path, f"/env_{e}/cloth", "Mesh3D:vertex_positions")
        assert len(verts) == len(rec.t)  # one mesh per recorded frame
        np.testing.assert_allclose(t, rec.t.numpy(), atol=1e-9)
        for k in (0, len(verts) // 2, len(verts) - 1):
            np.testing.assert_allclose(np.array(verts[k]), rec.positions_w[k, e].float().numpy(), atol=1e-7)
        _, tris = _columns(path, f"/env_{e}/cloth", "Mesh3D:triangle_indices")
        assert np.array_equal(np.array(tris[0]), env.triangles.numpy())
        _, path_pts = _columns(path, f"/env_{e}/tcp_path/arm2", "LineStrips3D:strips")
        np.testing.assert_allclose(np.array(path_pts[0][0]), rec.tcp_w[:, e, 1].numpy(), atol=1e-6)
        for name, v in terminal_values(env).items():
            t, value = _columns(path, f"/env_{e}/{name}", "Scalars:scalars")
            assert value == [[pytest.approx(float(v[e]), rel=1e-6)]]
            assert t == [pytest.approx(float(rec.t[-1]))]
    assert {"reward/area", "reward/direction_weighted", "reward/total"} <= set(terminal_values(env))


def test_play_writes_the_rrd_beside_the_video(tmp_path, capsys):
    rrd = tmp_path / "play.rrd"
    argv = ["play", "--preset", "ci", "--lengths", "0.5", "--out", str(tmp_path / "p.gif"), "--fps", "10"]
    assert main([*argv, "--rrd", str(rrd)]) == 0
    assert rrd.is_file() and (tmp_path / "p.gif").is_file()
    assert str(rrd) in capsys.readouterr().out
    assert main([*argv, "--rrd", str(tmp_path / "p.txt")]) == 2
