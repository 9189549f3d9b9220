"""`a2j.Predictor` end to end on synthetic frames with tiny (R-18, 64×64) untrained models."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from a2j import Predictor
from a2j.camera import uvd_to_xyz
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.models import a2j_resnet18

S = 64


def _frame(dataset: str, index: int):
    """Test frame ``index`` of the synthetic ``dataset`` (a2j.data.synth, seed 0): depth, true centre/box."""
    return synth_frame(preset(dataset), 0, "test", index)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _checkpoint(path, dataset, *, peaked_anchor=None):
    """A tiny model saved for ``dataset``; ``peaked_anchor`` a puts all proposal weight on in-cell anchor a."""
    spec = get_spec(dataset)
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, depth=not spec.is_2d, input_size=S)
    if peaked_anchor is not None:
        out = model.proposal_head.output
        with torch.no_grad():
            out.weight.zero_()
            out.bias.fill_(-30.0)
            k = spec.num_joints
            out.bias[peaked_anchor * k : (peaked_anchor + 1) * k] = 0.0  # channel c = a·K + j
    return save_checkpoint(path, model, metadata_for(spec, "resnet18", input_size=S))


@pytest.fixture(scope="module")
def nyu(tmp_path_factory):
    return Predictor(_checkpoint(tmp_path_factory.mktemp("ckpt") / "nyu.safetensors", "nyu"))


def test_hand_crop_follows_given_center_and_maps_back(nyu):
    spec = nyu.spec
    f = _frame("nyu", 1)
    depth, center = f.depth, f.center
    result = nyu.predict(depth, center=center)
    fx, fy = spec.intrinsics.fx, abs(spec.intrinsics.fy)
    crop = result.crop
    # hand-computed cube box: u ± cube_xy·fx/d, v ± cube_xy·|fy|/d
    np.testing.assert_allclose([crop.x0, crop.x1], center[0] + np.array([-1, 1]) * spec.cube_xy * fx / center[2])
    np.testing.assert_allclose([crop.y0, crop.y1], center[1] + np.array([-1, 1]) * spec.cube_xy * fy / center[2])
    assert crop.center_depth == pytest.approx(center[2])
    # joints: crop pixels -> image pixels linearly, depth target + centre depth
    jc = result.joints_crop.astype(np.float64)
    np.testing.assert_allclose(result.joints_uvd[:, 0], crop.x0 + jc[:, 0] * (crop.x1 - crop.x0) / S, atol=1e-6)
    np.testing.assert_allclose(result.joints_uvd[:, 1], crop.y0 + jc[:, 1] * (crop.y1 - crop.y0) / S, atol=1e-6)
    np.testing.assert_allclose(result.joints_uvd[:, 2], center[2] + jc[:, 2], atol=1e-6)
    # an untrained model still returns joints inside its crop
    assert np.all((result.joints_uvd[:, 0] > crop.x0) & (result.joints_uvd[:, 0] < crop.x1))
    assert np.all((result.joints_uvd[:, 1] > crop.y0) & (result.joints_uvd[:, 1] < crop.y1))
    # camera coordinates by the pinhole model with NYU's y-up fy
    u, v, d = result.joints_uvd.T
    intr = spec.intrinsics
    np.testing.assert_allclose(result.joints_xyz, np.stack([(u - intr.cx) * d / intr.fx,
                                                            (v - intr.cy) * d / intr.fy, d], -1))


def test_automatic_center_finds_the_hand(nyu):
    f = _frame("nyu", 2)
    result = nyu.predict(f.depth)
    # the prior found in the frame lies within 30 mm of the true hand centre (the hand pixels' centroid)
    intr = nyu.spec.intrinsics
    assert np.linalg.norm(uvd_to_xyz(result.prior, intr) - uvd_to_xyz(f.center, intr)) < 30


def test_batch_equals_single_frames(nyu):
    frames = [_frame("nyu", i).depth for i in (3, 4, 5)]
    batch = nyu.predict(np.stack(frames))
    assert len(batch) == 3
    for frame, result in zip(frames, batch, strict=True):
        single = nyu.predict(frame)
        np.testing.assert_allclose(result.joints_uvd, single.joints_uvd, atol=1e-3)
        np.testing.assert_allclose(result.crop.to_array(), single.crop.to_array())


def test_informative_anchors_positions_and_weights(tmp_path):
    # all weight on in-cell anchor a = 5 (row r = 1, col s = 1): 16 cells -> 16 anchors of weight 1/16
    predictor = Predictor(_checkpoint(tmp_path / "peak.safetensors", "nyu", peaked_anchor=5))
    f = _frame("nyu", 1)
    result = predictor.predict(f.depth, center=f.center)
    uv, w = result.anchors_of(3)
    assert len(w) == 16
    np.testing.assert_allclose(w, 1 / 16, rtol=1e-6)
    cells = np.arange(4) * 16 + 2 + 4 * 1
    expected_crop = np.array([(cu, cv) for cv in cells for cu in cells], dtype=np.float64)
    crop = result.crop
    expected = np.column_stack([crop.x0 + expected_crop[:, 0] * (crop.x1 - crop.x0) / S,
                                crop.y0 + expected_crop[:, 1] * (crop.y1 - crop.y0) / S])
    np.testing.assert_allclose(np.sort(uv, axis=0), np.sort(expected, axis=0), atol=1e-6)
    assert len(result.anchor_joint) == 16 * predictor.spec.num_joints
    record = result.to_dict(predictor.spec.joint_names)
    assert len(record["informative_anchors"]["joints"][3]["anchors_uvw"]) == 16


def test_body_box_given_and_automatic(tmp_path):
    predictor = Predictor(_checkpoint(tmp_path / "itop.safetensors", "itop-side"))
    f = _frame("itop-side", 0)
    depth, box = f.depth, f.box
    given = predictor.predict(depth, box=box)
    np.testing.assert_allclose(given.crop.to_array()[:4], box)
    assert given.crop.depth_scale == 50.0
    auto = predictor.predict(depth)
    # the foreground box grown by the spec's margin contains the object's box
    assert auto.prior[0] <= box[0] + 1 and auto.prior[2] >= box[2] - 1
    assert auto.joints_xyz.shape == (15, 3)


def test_2d_model_has_no_camera_coordinates(tmp_path):
    predictor = Predictor(_checkpoint(tmp_path / "k2hpd.safetensors", "k2hpd"))
    f = _frame("k2hpd", 0)
    result = predictor.predict(f.depth, box=f.box)
    assert result.joints_uvd.shape == (19, 2) and result.joints_xyz is None


def test_wrong_units_and_empty_frames_are_refused(nyu, tmp_path):
    f = _frame("nyu", 1)
    depth, center = f.depth, f.center
    with pytest.raises(ValueError, match=r"metres.*expects millimetres.*--depth-scale"):
        nyu.predict(depth / 1000.0, name="in_metres.png")
    with pytest.raises(ValueError, match=r"empty\.png: the frame holds no depth"):
        nyu.predict(np.zeros_like(depth), name="empty.png")
    far = center.copy()
    far[2] += 4000.0  # a centre 4 m behind the hand, beyond the sensor's range: nothing inside the cube
    with pytest.raises(ValueError, match=r"no object in range"):
        nyu.predict(depth, center=far)
    outside = np.array([-500.0, 100.0, center[2]])  # a given centre whose cube lies left of the image
    with pytest.raises(ValueError, match=r"^left\.png: nyu: crop box .* lies outside the 640x480 image"):
        nyu.predict(depth, center=outside, name="left.png")
    body = Predictor(_checkpoint(tmp_path / "itop.safetensors", "itop-side"))
    body_depth = _frame("itop-side", 0).depth
    with pytest.raises(ValueError, match=r"millimetres.*expects metres"):
        body.predict(body_depth * 1000.0)


def test_nan_pixels_are_no_measurement(nyu):
    # A float frame from a library user may hold NaN where the sensor saw nothing: the pose must be
    # the one of the same frame with 0 there (no measurement), not NaN.
    f = _frame("nyu", 2)
    holes = f.depth.copy()
    u, v = int(f.center[0]), int(f.center[1])
    holes[v - 20 : v + 20, u - 20 : u + 20 : 3] = 0.0  # holes inside the crop
    with_nan = np.where(holes == 0, np.float32(np.nan), holes)
    a, b = nyu.predict(holes, center=f.center), nyu.predict(with_nan, center=f.center)
    assert np.isfinite(b.joints_uvd).all()
    np.testing.assert_array_equal(b.joints_uvd, a.joints_uvd)


def test_corrupt_weights_are_refused_at_load(tmp_path):
    # NaN weights that a file check did not catch (an exported graph's constants, say) are refused by
    # the warm-up crop, naming the file, before any frame is predicted.
    from a2j.inference.predictor import Predictor as P

    p = P(_checkpoint(tmp_path / "ok.safetensors", "nyu"))
    run = p._run  # the runner, its output made NaN as NaN weights would make it
    p._run = lambda crops: tuple(np.full_like(x, np.nan) for x in run(crops))
    with pytest.raises(ValueError, match=r"ok\.safetensors: the network gives NaN or infinite outputs"):
        p.run_crops(np.zeros((1, 1, S, S), np.float32))


def test_spec_from_metadata_applies_checkpoint_facts(nyu):
    assert nyu.spec == dataclasses.replace(get_spec("nyu"), input_size=S)
    assert nyu.mode == "a2j"
