"""a2j predict's writer thread: every frame written as the main thread would, in full, and a failed
write stops the run with its own error (not later, not lost)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from a2j import Predictor
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.inference.outputs import FrameWriter, overlay_image
from a2j.models import a2j_resnet18


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    spec = get_spec("nyu")
    path = tmp_path_factory.mktemp("ckpt") / "nyu.safetensors"
    save_checkpoint(path, a2j_resnet18(num_joints=spec.num_joints, input_size=64),
                    metadata_for(spec, "resnet18", input_size=64))
    predictor = Predictor(path, device="cpu")
    frames = [synth_frame(preset("nyu"), 0, "test", i) for i in range(5)]
    return predictor, [(f.depth, predictor.predict(f.depth, center=f.center, name=f"f{i}")) for i, f in
                       enumerate(frames)]


def test_every_frame_is_written_whole_with_a_small_queue(results, tmp_path):
    predictor, done = results
    spec = predictor.spec
    with FrameWriter(tmp_path, spec, 0, pending=2) as writer:
        for depth, result in done:
            writer.submit(result.name, result.to_dict(spec.joint_names), depth, result)
    for depth, result in done:
        assert json.loads((tmp_path / f"{result.name}.json").read_text())["joints_uvd"] == \
            result.joints_uvd.round(4).tolist()
        # the overlay as drawn on the main thread (PNG is lossless)
        png = cv2.imread(str(tmp_path / f"{result.name}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(png, overlay_image(depth, result, spec, 0))


def test_a_failed_write_is_raised_and_stops_the_run(results, tmp_path):
    predictor, done = results
    spec = predictor.spec
    target = tmp_path / "not-a-folder"
    target.write_text("a file where the output folder should be")
    with pytest.raises(OSError):
        with FrameWriter(target, spec, 0, overlay=False, pending=1) as writer:
            for depth, result in done:
                writer.submit(result.name, result.to_dict(spec.joint_names), depth, result)
    assert target.read_text() == "a file where the output folder should be"
