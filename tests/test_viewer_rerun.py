"""The Rerun viewer, headless: `a2j predict … --rerun FILE.rrd` writes a recording that Rerun's own
reader (rerun.chunk.RrdReader) reads back with the documented entities; the 3D skeleton equals the
pinhole back-projection of the 2D joints (x = (u - cx) d / fx, y = (v - cy) d / fy, in mm)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.models import a2j_resnet18

rerun_chunk = pytest.importorskip("rerun.chunk")
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _read(path) -> dict[str, list]:
    """entity path -> list of (column name -> values) record batches, via Rerun's reader."""
    out: dict[str, list] = {}
    for chunk in rerun_chunk.RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        out.setdefault(chunk.entity_path, []).append(
            {n: batch.column(n).to_pylist() for n in batch.schema.names if n != "log_time"})
    return out


def test_predict_writes_a_recording_rerun_reads_back(tmp_path) -> None:
    spec = get_spec("nyu")
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, input_size=64)
    ckpt = save_checkpoint(tmp_path / "nyu.safetensors", model, metadata_for(spec, "resnet18", input_size=64))
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(2):
        np.save(frames / f"f{i}.npy", synth_frame(preset("nyu"), 0, "test", i).depth)
    rrd = tmp_path / "view.rrd"
    assert main(["predict", str(ckpt), str(frames), "--out", str(tmp_path / "out"), "--no-overlay",
                 "--rerun", str(rrd), "--joint", "palm"]) == 0
    entities = _read(rrd)
    for name in ("/world", "/world/camera", "/world/camera/depth", "/world/camera/skeleton",
                 "/world/camera/anchors", "/world/skeleton", "/world/points"):
        assert name in entities, sorted(entities)
    frames_logged = sorted(f for b in entities["/world/skeleton"] for f in b["frame"])
    assert frames_logged == [0, 1]

    record = json.loads((tmp_path / "out" / "f0.json").read_text())
    uvd = np.array(record["joints_uvd"])
    intr = spec.intrinsics
    expected = np.column_stack([(uvd[:, 0] - intr.cx) * uvd[:, 2] / intr.fx,
                                (uvd[:, 1] - intr.cy) * uvd[:, 2] / intr.fy, uvd[:, 2]])  # NYU depth is mm
    batch = next(b for b in entities["/world/skeleton"] if 0 in b["frame"])
    row = batch["frame"].index(0)
    logged = np.array(batch["Points3D:positions"][row])
    np.testing.assert_allclose(logged[12], expected[12], atol=0.05)  # joint 12: "wrist"
    np.testing.assert_allclose(logged, expected, atol=0.05)
    # the 2D skeleton is the image joints, the points lie around the hand (within the cube in depth)
    batch2d = next(b for b in entities["/world/camera/skeleton"] if 0 in b["frame"])
    np.testing.assert_allclose(np.array(batch2d["Points2D:positions"][batch2d["frame"].index(0)]), uvd[:, :2],
                               atol=1e-3)
    points = np.array(next(b for b in entities["/world/points"] if 0 in b["frame"])["Points3D:positions"][0])
    assert len(points) > 100
    assert np.all(np.abs(points[:, 2] - record["crop"]["center_depth"]) < spec.cube_depth + 1e-3)


def test_missing_rerun_is_one_line(tmp_path, monkeypatch) -> None:
    import builtins

    from a2j.inference.viewer import RerunViewer

    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(OSError, match=r"pip install 'a2j\[viewer\]'"):
        RerunViewer(get_spec("nyu"), path=tmp_path / "x.rrd")
