"""Files that users already hold keep loading: one tiny file of each kind, written by the a2j of
commit f45c65e (tests/data/legacy/make_legacy_files.py says how), read by today's code.

Each model file must give the joints that the writing version gave on the same frame
(``expected.json``); ``last.ckpt`` must resume training; the pack must stream the items that the
unpacked frames give."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from _train_data import tiny_overrides, write_hand_dataset
from a2j import Predictor
from a2j.cli import main

LEGACY = Path(__file__).parent / "data" / "legacy"
MODELS = ["model.safetensors", "best.ckpt", "last.ckpt", "model.onnx", "model.pt", "model.xml"]

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _unpack(name: str, out: Path) -> Path:
    with gzip.open(LEGACY / f"{name}.gz", "rb") as src, open(out / name, "wb") as dst:
        shutil.copyfileobj(src, dst)
    return out / name


@pytest.fixture(scope="module")
def legacy(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("legacy")
    for name in [*MODELS, "model.bin"]:
        _unpack(name, out)
    return out


@pytest.fixture(scope="module")
def frame(tmp_path_factory) -> np.ndarray:
    root = write_hand_dataset(tmp_path_factory.mktemp("frame"), n=1, seed=11, split="test")
    return cv2.imread(str(root / "depth" / "test_0000.png"), cv2.IMREAD_UNCHANGED).astype(np.float32)


@pytest.mark.parametrize("name", MODELS)
def test_old_model_file_gives_the_joints_it_gave(legacy, frame, name) -> None:
    if name == "model.xml":
        pytest.importorskip("openvino")
    want = np.array(json.loads((LEGACY / "expected.json").read_text())[name]["joints_uvd"])
    got = Predictor(legacy / name, device="cpu").predict_batch([frame], names=["f"])[0].joints_uvd
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-4)


def test_old_safetensors_keeps_its_metadata(legacy) -> None:
    p = Predictor(legacy / "model.safetensors", device="cpu")
    assert p.spec.name == "tiny-hand" and p.spec.num_joints == 5 and p.spec.input_size == 32
    assert p.mode == "authors" and p.metadata["model"]["backbone"] == "resnet18"


@pytest.mark.slow
def test_old_last_ckpt_resumes(tmp_path) -> None:
    data = write_hand_dataset(tmp_path / "data", n=8, seed=3)
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(LEGACY / "config.json", run / "config.json")
    _unpack("last.ckpt", run / "checkpoints")
    before = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["global_step"]
    assert main(["train", "--resume", str(run), f"data.root={data}", "optim.epochs=2"]) == 0
    after = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert before == 3 and after["global_step"] == 6


def test_old_pack_streams_the_unpacked_items(tmp_path) -> None:
    from a2j.training.datamodule import A2JDataModule
    from a2j.training.loading import load_config

    data = write_hand_dataset(tmp_path / "data", n=8, seed=3)
    pack = tmp_path / "pack"
    shutil.copytree(LEGACY / "pack", pack)
    overrides = tiny_overrides(data, tmp_path / "run", **{"model.input_size": 32, "augment.enabled": "false"})
    plain = A2JDataModule(load_config("nyu", overrides))
    packed = A2JDataModule(load_config("nyu", [*overrides, f"data.packed={pack}"]))
    want = plain._dataset(plain.val_indices, False)
    got = list(packed.packed.loader("val", train=False))
    images = torch.cat([b["image"] for b in got])
    assert len(images) == len(want) == 2
    for i in range(len(want)):
        assert torch.equal(images[i], want[i]["image"])
