"""Writes the files in this folder with the a2j of commit f45c65e (before the "model file" move).

Run from the repository root of that commit: ``python tests/data/legacy/make_legacy_files.py OUT``.
Kept for the record of how the files were made; the code after the move does not run it.

Every file is the kind a user of that version holds: `a2j train`'s ``last.ckpt`` and best ``.ckpt``
and its exported ``last.safetensors``, `a2j export` ONNX / TorchScript / OpenVINO IR, and an
`a2j data pack`. To keep them small, every tensor of two or more dimensions (convolution kernels,
and the optimiser's moments) is set to zero after training: the vectors (BatchNorm, biases) stay
trained, so the joints differ per joint and per anchor but not per frame; gzip then shrinks each
file to a few kB. ``expected.json`` holds what the writing version predicted with each file.
"""

from __future__ import annotations

import gzip
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, "tests")
from _train_data import tiny_overrides, write_hand_dataset  # noqa: E402


def zero_matrices(obj):
    if isinstance(obj, torch.Tensor):
        return torch.zeros_like(obj) if obj.dim() >= 2 else obj
    if isinstance(obj, dict):
        return {k: zero_matrices(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [zero_matrices(v) for v in obj]
    return obj


def a2j(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "a2j", *args], check=True)


def main(out: Path) -> None:
    from a2j.checkpoint import load_checkpoint, save_checkpoint
    from a2j.inference.predictor import Predictor

    out.mkdir(parents=True, exist_ok=True)
    work = out / "work"
    data = write_hand_dataset(work / "data", n=8, seed=3)
    run = work / "run"
    a2j("train", "--config", "nyu", *tiny_overrides(data, run, **{
        "model.input_size": 32, "data.batch_size": 2, "optim.epochs": 1,
        "trainer.checkpoint_every_n_steps": 1, "trainer.export": "true"}))
    files: dict[str, Path] = {}
    last = run / "checkpoints" / "last.ckpt"
    best = next((run / "checkpoints").glob("best-*.ckpt"))
    for name, src in (("last.ckpt", last), ("best.ckpt", best)):
        obj = torch.load(src, map_location="cpu", weights_only=True)
        torch.save(zero_matrices(obj), out / name)
        files[name] = out / name
    model, meta = load_checkpoint(out / "best.ckpt")
    files["model.safetensors"] = save_checkpoint(out / "model.safetensors", model, meta)
    shutil.copy(run / "config.json", out / "config.json")
    for fmt, name in (("onnx", "model.onnx"), ("torchscript", "model.pt")):
        a2j("export", str(files["model.safetensors"]), str(out / name), "--format", fmt, "--no-check")
        files[name] = out / name
    # `a2j export --format openvino` checks on rendered frames, which a 5-joint custom hand has not:
    # the same writer (save_ir) from the ONNX file, f32 as that export writes it.
    from a2j.runtime.openvino import export_openvino

    files["model.xml"] = export_openvino(files["model.onnx"], out / "model.xml")
    pack_overrides = [o for o in tiny_overrides(data, run, **{"model.input_size": 32})
                      if not o.startswith(("data.root=", "data.dataset="))]
    a2j("data", "pack", "--dataset", "custom", "--data-root", str(data), "--config", "nyu", "--out",
        str(out / "pack"), "--workers", "1", "--no-progress", *pack_overrides)

    frame = write_hand_dataset(work / "frame", n=1, seed=11, split="test") / "depth" / "test_0000.png"
    expected = {}
    for name in ("model.safetensors", "best.ckpt", "last.ckpt", "model.onnx", "model.pt", "model.xml"):
        depth = cv2.imread(str(frame), cv2.IMREAD_UNCHANGED).astype(np.float32)
        result = Predictor(files[name], device="cpu").predict_batch([depth], names=["f"])[0]
        expected[name] = {"joints_uvd": result.joints_uvd.tolist()}
    (out / "expected.json").write_text(json.dumps(expected, indent=1))
    for path in sorted(out.iterdir()):
        if path.is_file() and path.suffix not in (".gz", ".json", ".py", ".md"):
            with open(path, "rb") as src, gzip.GzipFile(str(path) + ".gz", "wb", mtime=0) as dst:
                shutil.copyfileobj(src, dst)
            path.unlink()
    shutil.rmtree(work)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
