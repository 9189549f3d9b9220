"""Another camera: a frame of another size than the model's training camera is cropped with its own
intrinsics when given, and said once (refused under --strict) when not."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from a2j import Predictor
from a2j.camera import Intrinsics
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def nyu(tmp_path_factory):
    torch.manual_seed(0)
    spec = get_spec("nyu")
    path = tmp_path_factory.mktemp("camera") / "nyu.safetensors"
    save_checkpoint(path, a2j_resnet18(num_joints=14, input_size=64), metadata_for(spec, "resnet18", input_size=64))
    frame = synth_frame(preset("nyu"), 3, "test", 0)
    return path, frame


def test_half_size_frame_with_its_intrinsics_gets_the_same_crop_halved(nyu):
    path, frame = nyu
    said: list[str] = []
    predictor = Predictor(path, device="cpu", warn=said.append)
    full = predictor.prepare(frame.depth, center=frame.center)[1]
    i = get_spec("nyu").intrinsics
    half = Intrinsics(i.fx / 2, i.fy / 2, i.cx / 2, i.cy / 2)
    center = frame.center * np.array([0.5, 0.5, 1.0])
    small = predictor.prepare(frame.depth[::2, ::2], intrinsics=half, center=center)[1]
    assert np.allclose([small.x0, small.y0, small.x1, small.y1],
                       np.array([full.x0, full.y0, full.x1, full.y1]) / 2, atol=0.5)
    assert said == []  # the frame's own camera: nothing to say


def test_another_size_without_intrinsics_is_said_once_or_refused(nyu, tmp_path, capsys):
    path, frame = nyu
    said: list[str] = []
    predictor = Predictor(path, device="cpu", warn=said.append)
    for _ in range(3):
        predictor.prepare(frame.depth[::2, ::2], center=frame.center * np.array([0.5, 0.5, 1.0]))
    assert len(said) == 1 and "320x240" in said[0] and "640x480" in said[0] and "--intrinsics" in said[0]
    strict = Predictor(path, device="cpu", strict_camera=True)
    with pytest.raises(ValueError, match="refused under --strict"):
        strict.prepare(frame.depth[::2, ::2], center=frame.center * np.array([0.5, 0.5, 1.0]))
    np.save(tmp_path / "small.npy", frame.depth[::2, ::2])
    assert main(["predict", str(path), str(tmp_path / "small.npy"), "--out", str(tmp_path / "r"), "--strict"]) == 2
    assert "training camera is 640x480" in capsys.readouterr().err
