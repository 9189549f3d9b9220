"""A tiny labelled hand dataset in the custom layout (meta.json + 16-bit PNGs + train.txt), for the
training tests. Each frame: a few discs of constant depth (the "joints") on a palm disc; the
labels are the disc centres, so a model can learn them."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

K = 5
SIZE = (160, 120)  # W, H
FX = 120.0


def write_hand_dataset(root: Path, n: int = 24, seed: int = 0, split: str = "train") -> Path:
    root = Path(root)
    (root / "depth").mkdir(parents=True, exist_ok=True)
    meta = {
        "name": "tiny-hand", "kind": "hand", "depth_unit": "mm", "intrinsics": [FX, FX, SIZE[0] / 2, SIZE[1] / 2],
        "joint_names": [f"j{i}" for i in range(K)], "skeleton": [[0, i] for i in range(1, K)],
        "image_size": list(SIZE), "input_size": 64, "cube_xy": 100.0, "cube_depth": 150.0,
        "mean": 0.0, "std": 40.0,
    }
    (root / "meta.json").write_text(json.dumps(meta))
    rng = np.random.default_rng(seed)
    lines = []
    for i in range(n):
        depth = np.zeros(SIZE[::-1], np.uint16)
        d0 = rng.uniform(450, 550)
        u0, v0 = rng.uniform(60, 100), rng.uniform(45, 75)
        r = FX * 60 / d0  # a 60 mm palm
        cv2.circle(depth, (round(u0), round(v0)), round(r), int(d0), -1)
        ang = rng.uniform(0, 2 * np.pi) + np.linspace(0, 2 * np.pi, K - 1, endpoint=False)
        uvd = [(u0, v0, d0)]
        for a in ang:
            u, v, d = u0 + 0.8 * r * np.cos(a), v0 + 0.8 * r * np.sin(a), d0 - rng.uniform(10, 40)
            cv2.circle(depth, (round(u), round(v)), 3, int(d), -1)
            uvd.append((u, v, d))
        name = f"depth/{split}_{i:04d}.png"
        cv2.imwrite(str(root / name), depth)
        lines.append(name + " " + " ".join(f"{x:.3f}" for p in uvd for x in p))
    (root / f"{split}.txt").write_text("\n".join(lines) + "\n")
    return root


def tiny_overrides(root: Path, run_dir: Path, **extra: object) -> list[str]:
    """key=value overrides for a seconds-long CPU run on the tiny dataset."""
    values = {
        "data.dataset": "custom", "data.root": str(root), "data.batch_size": 4, "data.num_workers": 0,
        "data.val_fraction": 0.25, "data.label_priors": "true", "model.backbone": "resnet18",
        "model.pretrained": "false",
        "optim.epochs": 2, "optim.lr": 1e-3, "trainer.run_dir": str(run_dir), "trainer.accelerator": "cpu",
        "trainer.devices": 1, "trainer.progress_bar": "false", "trainer.tensorboard": "false",
        "trainer.log_every_n_steps": 1, "augment.rotation": 10,
    }
    values.update(extra)
    return [f"{k}={v}" for k, v in values.items()]
