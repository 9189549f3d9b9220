"""The custom-data journey of docs/custom_data.md, end to end, as a user runs it (`python -m a2j`):

synth --dataset custom -> data stats -> train (tiny) -> test -> predict -> export --format onnx ->
predict with the ONNX file -> live --source folder, every step on the checkpoint trained here.

The dataset's name ("synthetic custom hand") is one a2j does not know: every command must take
the camera, joints and crop from the checkpoint itself.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def a2j(*args: str, cwd: Path) -> str:
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "OMP_NUM_THREADS": "2"}
    proc = subprocess.run([sys.executable, "-m", "a2j", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, f"a2j {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}"
    assert "Traceback" not in proc.stderr
    return proc.stdout


def _table(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r[1:]] for r in rows[1:]])


@pytest.mark.slow  # trains, tests, exports and predicts end to end: about 80 s on 2 cores
def test_custom_data_journey(tmp_path: Path) -> None:
    a2j("synth", "--out", "data", "--dataset", "custom", "--frames", "8", "--test-frames", "4", "--quiet", cwd=tmp_path)
    meta_json = json.loads((tmp_path / "data" / "meta.json").read_text())

    a2j("data", "stats", "--dataset", "custom", "--split", "train", "--data-root", "data", "--json", "stats.json",
        "--no-progress", cwd=tmp_path)
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["std"] > 0

    a2j("train", "--config", "nyu", "data.dataset=custom", "data.root=data", "model.input_size=64",
        f"data.mean={stats['mean']}", f"data.std={stats['std']}", "data.batch_size=4", "data.num_workers=0",
        "data.val_fraction=0.25", "model.backbone=resnet18", "model.pretrained=false", "optim.epochs=1",
        "trainer.run_dir=run", "trainer.accelerator=cpu", "trainer.devices=1", "trainer.progress_bar=false",
        "trainer.tensorboard=false", cwd=tmp_path)
    ckpt = tmp_path / "run" / "best.safetensors"
    assert ckpt.is_file()

    # An unlabelled joint (nan in the label file) is left out of the test metrics, not an error: here the
    # last joint in every test frame, so its own mean is undefined (null in the JSON), the others not.
    labels = (tmp_path / "data" / "test.txt").read_text().splitlines()
    labels = [" ".join(line.split()[:-3] + ["nan"] * 3) for line in labels]
    (tmp_path / "data" / "test.txt").write_text("\n".join(labels) + "\n")

    out = a2j("test", "--dataset", "custom", "--data-root", "data", "--checkpoint", str(ckpt), "--out", "test.txt",
              "--json", "test.json", "--workers", "0", cwd=tmp_path)
    assert "mean error" in out.lower()
    metrics = json.loads((tmp_path / "test.json").read_text())
    assert metrics["num_frames"] == 4 and np.isfinite(metrics["mean_error_mm"])
    per_joint = list(metrics["per_joint_error_mm"].values())
    assert per_joint[-1] is None and all(np.isfinite(v) for v in per_joint[:-1])
    lines = (tmp_path / "test.txt").read_text().splitlines()
    assert lines[0].startswith("# ") and len(lines) == 1 + 4  # a2j test's header, one line per frame

    a2j("predict", str(ckpt), "data/depth", "--out", "pred", cwd=tmp_path)
    header, torch_uvd = _table(tmp_path / "pred" / "predictions.csv")
    # The custom joint names travel in the checkpoint to the result table.
    assert header[1:4] == [f"{meta_json['joint_names'][0]}_{c}" for c in "uvd"]
    assert len(torch_uvd) == 12 and np.isfinite(torch_uvd).all()
    # Camera coordinates use the intrinsics of meta.json (carried by the checkpoint): x = (u - cx) d / fx.
    first = json.loads(next((tmp_path / "pred").glob("*.json")).read_text())
    fx, fy, cx, cy = meta_json["intrinsics"]
    u, v, d = np.array(first["joints_uvd"]).T
    np.testing.assert_allclose(np.array(first["joints_xyz"])[:, 0], (u - cx) * d / fx, atol=0.01)
    np.testing.assert_allclose(np.array(first["joints_xyz"])[:, 1], (v - cy) * d / fy, atol=0.01)

    a2j("export", str(ckpt), "--format", "onnx", "--out", "model.onnx", cwd=tmp_path)
    a2j("predict", "model.onnx", "data/depth", "--out", "pred_onnx", "--no-overlay", cwd=tmp_path)
    header_onnx, onnx_uvd = _table(tmp_path / "pred_onnx" / "predictions.csv")
    assert header_onnx == header
    np.testing.assert_allclose(onnx_uvd, torch_uvd, atol=0.05)  # ONNX Runtime vs PyTorch, float32

    out = a2j("live", "model.onnx", "--source", "folder", "--path", "data/depth", "--max-frames", "3",
              "--save", "live", cwd=tmp_path)
    assert "3 frames" in out
    assert len(list((tmp_path / "live").glob("*.png"))) == 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
