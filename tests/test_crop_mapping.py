"""Crop boxes, crop <-> image mapping and the two preprocessing modes of a2j.data.crop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from a2j.codec import crop_to_image, joints_to_crop
from a2j.data.crop import CropInfo, compute_crop, crop_depth
from a2j.data.specs import get_spec

NYU, ICVL, ITOP, K2HPD = (get_spec(n) for n in ("nyu", "icvl", "itop-side", "k2hpd"))


def test_hand_box_hand_computed_both_fy_signs():
    # NYU (fy < 0): half sizes 110 * 588.03 / 800 and 110 * 587.07 / 800, around (320, 240).
    c = compute_crop(NYU, center=np.array([320.0, 240.0, 800.0]))
    assert np.allclose(c.to_array(), [239.145875, 159.277875, 400.854125, 320.722125, 800.0, 1.0], atol=1e-9)
    # ICVL (fy > 0): still y0 < y1 thanks to min/max; half sizes 95 * 240.99 / 400, 95 * 240.96 / 400.
    c = compute_crop(ICVL, center=np.array([150.0, 100.0, 400.0]))
    assert np.allclose(c.to_array()[:4], [150 - 57.235125, 100 - 57.228, 150 + 57.235125, 100 + 57.228], atol=1e-9)
    assert c.size == 176 and c.center_depth == 400.0


def test_authors_box_is_clipped_to_last_pixel():
    c = compute_crop(NYU, center=np.array([30.0, 470.0, 800.0]), mode="authors")
    assert c.x0 == 0.0 and c.y1 == 479.0
    assert c.x1 == pytest.approx(30 + 80.854125, abs=1e-4)  # float32 arithmetic, as the authors
    assert c.y0 == pytest.approx(470 - 80.722125, abs=1e-4)
    # a2j mode keeps the unclipped box (the crop keeps its metric aspect ratio).
    a = compute_crop(NYU, center=np.array([30.0, 470.0, 800.0]))
    assert a.x0 < 0 and a.y1 > 479


def test_body_box_and_depth_target():
    c = compute_crop(ITOP, box=np.array([96.4, 53.3, 217.3, 240.0]))
    assert (c.x0, c.y1, c.center_depth, c.depth_scale, c.size) == (96.4, 240.0, 0.0, 50.0, 288)
    t = joints_to_crop(np.array([[96.4, 53.3, 3.0], [217.3, 240.0, 2.0]]), c)
    assert np.allclose(t, [[0, 0, 150.0], [288, 288, 100.0]])


@pytest.mark.parametrize("bad", [dict(center=np.array([1.0, 2.0, 0.0])), dict(center=np.array([np.nan, 1, 500])), {}])
def test_bad_hand_prior_is_a_clear_error(bad):
    with pytest.raises(ValueError, match="nyu"):
        compute_crop(NYU, **bad)


def test_prior_wholly_outside_the_image_is_refused():
    # ITOP frames are 320x240: a box right of the frame, and a NYU centre left of it (110 mm at 800 mm
    # is 81 px, so u = -100 reaches at most u = -19), crop nothing of the frame.
    with pytest.raises(ValueError, match=r"itop-side: crop box \[330.0, 10.0, 400.0, 200.0\] lies outside the 320x240"):
        compute_crop(ITOP, box=np.array([330.0, 10.0, 400.0, 200.0]))
    with pytest.raises(ValueError, match="nyu: crop box .* lies outside the 640x480 image"):
        compute_crop(NYU, center=np.array([-100.0, 240.0, 800.0]))
    # Overlapping the frame by part of a pixel is still a crop (a2j mode keeps the unclipped box).
    assert compute_crop(ITOP, box=np.array([319.5, 10.0, 400.0, 200.0])).x0 == 319.5
    assert compute_crop(NYU, center=np.array([-60.0, 240.0, 800.0])).x1 > 0


@pytest.mark.parametrize("spec", [NYU, ICVL, ITOP, K2HPD], ids=lambda s: s.name)
def test_round_trip_image_crop_image_batched(spec):
    rng = np.random.default_rng(0)
    B, K = 5, spec.num_joints
    W, H = spec.image_size
    crops = []
    for _ in range(B):
        if spec.kind == "hand":
            centre = [rng.uniform(0, W), rng.uniform(0, H), rng.uniform(300, 1200)]
            crops.append(compute_crop(spec, center=np.array(centre)))
        else:
            x0, y0 = rng.uniform(0, W / 2), rng.uniform(0, H / 2)
            crops.append(compute_crop(spec, box=np.array([x0, y0, x0 + rng.uniform(20, W / 2), y0 + 100])))
    C = 2 if spec.is_2d else 3
    uvd = rng.uniform(0, 1, (B, K, C)) * np.array([W, H, 3.0][:C]) + np.array([0, 0, 1.0][:C])
    rows = np.stack([c.to_array() for c in crops])
    crop_px = joints_to_crop(uvd, rows, spec.input_size)
    for b in range(B):  # one CropInfo at a time gives the same as the batch
        assert np.allclose(joints_to_crop(uvd[b], crops[b]), crop_px[b], rtol=0, atol=1e-9)
    back = crop_to_image(crop_px, rows, spec.input_size)
    assert back.shape == uvd.shape
    assert np.allclose(back, uvd, rtol=0, atol=1e-9)
    # torch in, torch out; float32 precision.
    back_t = crop_to_image(torch.as_tensor(crop_px, dtype=torch.float32), torch.as_tensor(rows), spec.input_size)
    assert isinstance(back_t, torch.Tensor) and back_t.dtype == torch.float32
    assert np.allclose(back_t.numpy(), uvd, rtol=0, atol=2e-3)

def test_array_crops_need_size():
    with pytest.raises(ValueError, match="size"):
        crop_to_image(np.zeros((1, 3, 3)), np.zeros((1, 6)))


def test_a2j_crop_samples_nearest_pixel_of_the_mapping():
    # Depth encodes the source pixel: value = u + 1000 v. A body crop (no clamp) shows which
    # source pixel each crop pixel took; it must be the one nearest to crop_to_image(j, i).
    W, H = ITOP.image_size
    v, u = np.mgrid[0:H, 0:W]
    depth = (u + 1000 * v).astype(np.float32)
    crop = compute_crop(ITOP, box=np.array([37.3, 21.8, 250.6, 201.1]))
    img = crop_depth(depth, crop, ITOP, normalize=False)
    assert img.shape == (288, 288) and img.dtype == np.float32
    jj, ii = np.mgrid[0:288, 0:288]
    src = crop_to_image(np.stack([ii, jj], -1).reshape(-1, 2), crop)
    expect = np.floor(src[:, 0] + 0.5) + 1000 * np.floor(src[:, 1] + 0.5)
    # OpenCV rounds in 1/1024-pixel fixed point: skip exact half-pixel ties.
    clear = np.all(np.abs(src % 1 - 0.5) > 2e-3, axis=1)
    assert clear.mean() > 0.9
    assert np.array_equal(img.reshape(-1)[clear], expect[clear].astype(np.float32))
    # Outside the frame reads as "no measurement": a box hanging off the left edge.
    off = dataclasses.replace(crop, x0=-50.0)
    img = crop_depth(depth, off, ITOP, normalize=False)
    assert np.all(img[:, :30] == 0) and np.all(img[:, 80:] > 0)


def test_hand_clamp_subtract_normalise():
    depth = np.full((480, 640), 1000.0, np.float32)          # background far behind the hand
    depth[200:280, 280:360] = 790.0                           # the hand, 10 mm in front of the centre
    depth[230:250, 310:330] = 0.0                             # a hole
    crop = compute_crop(NYU, center=np.array([320.0, 240.0, 800.0]))
    raw = crop_depth(depth, crop, NYU, normalize=False)
    assert set(np.unique(raw).tolist()) == {-10.0, 0.0}       # background and hole become the centre
    norm = crop_depth(depth, crop, NYU)
    assert np.allclose(norm, (raw - NYU.mean) / NYU.std, atol=1e-6)
    assert norm[88, 88] == pytest.approx((0 - NYU.mean) / NYU.std)  # the hole, mapped to the centre


def test_authors_mode_hand_computed():
    # A 6x8 frame, box (1.7, 0.2)-(6.9, 4.5), S = 4: slice rows 0:4, cols 1:6 (5 columns), then
    # nearest resize floors: columns floor(j * 5 / 4) = 0, 1, 2, 3 of the slice, rows 0..3.
    spec = dataclasses.replace(ITOP, input_size=4)
    depth = np.arange(48, dtype=np.float32).reshape(6, 8)
    crop = CropInfo(1.7, 0.2, 6.9, 4.5, 4, 0.0, 50.0)
    got = crop_depth(depth, crop, spec, mode="authors", normalize=False)
    expect = np.array([[8 * r + c for c in (1, 2, 3, 4)] for r in (0, 1, 2, 3)], np.float32)
    assert np.array_equal(got, expect)
    assert np.allclose(crop_depth(depth, crop, spec, mode="authors"), (expect - spec.mean) / spec.std, atol=1e-6)


def test_authors_mode_clamp_is_inclusive():
    spec = dataclasses.replace(NYU, input_size=2)
    crop = CropInfo(0.0, 0.0, 2.0, 2.0, 2, 800.0, 1.0)
    depth = np.array([[950.0, 949.0, 0.0], [650.0, 651.0, 0.0], [0.0, 0.0, 0.0]], np.float32)
    got = crop_depth(depth, crop, spec, mode="authors", normalize=False)
    assert np.array_equal(got, [[0.0, 149.0], [0.0, -149.0]])


def test_modes_agree_on_integer_boxes_inside_the_frame():
    # With an integer box inside the frame and S dividing the width, floor and round sample the
    # same pixels only when the scale is 1; use a box of exactly S pixels.
    rng = np.random.default_rng(1)
    depth = rng.uniform(700, 900, (480, 640)).astype(np.float32)
    crop = CropInfo(100.0, 50.0, 276.0, 226.0, 176, 800.0, 1.0)
    a = crop_depth(depth, crop, NYU, mode="a2j")
    b = crop_depth(depth, crop, NYU, mode="authors")
    assert np.allclose(a, b, atol=1e-6)


def test_unknown_mode():
    with pytest.raises(ValueError, match="mode"):
        crop_depth(np.zeros((4, 4), np.float32), CropInfo(0, 0, 2, 2, 2), NYU, mode="fast")


@pytest.mark.parametrize("name", ["nyu", "icvl"])
def test_published_centres_put_ground_truth_inside_the_cube(reference_dir, name):
    # The published test centres and labels: with the right fy sign handling, (almost) every
    # labelled joint falls inside the authors' crop box and inside the depth cube.
    sio = pytest.importorskip("scipy.io")
    spec = get_spec(name)
    centres = sio.loadmat(reference_dir / name / f"{name}_center_test.mat")["centre_pixel"].reshape(-1, 3)
    gt = np.loadtxt(reference_dir / name / "groundtruth_uvd.txt", dtype=np.float64)[::7]
    centres = centres[::7]
    gt = gt.reshape(len(gt), -1, 3)
    rows = np.stack([compute_crop(spec, center=c, mode="authors").to_array() for c in centres])
    t = joints_to_crop(gt, rows, spec.input_size)
    inside = (t[..., 0] >= 0) & (t[..., 0] <= 176) & (t[..., 1] >= 0) & (t[..., 1] <= 176)
    inside &= np.abs(t[..., 2]) < spec.cube_depth
    assert inside.mean() > 0.99
    # And the round trip through the published boxes is exact.
    assert np.allclose(crop_to_image(t, rows, spec.input_size), gt, atol=1e-9)


def test_authors_body_crop_clips_image_but_keeps_the_box_for_the_inverse():
    # The first published ITOP side test box reaches y1 = 240 in a 240-row frame: the authors'
    # crop slices rows int(53.26):239 and columns int(96.42):int(217.33) (121 x 186 pixels), nearest
    # resize to 288 floors; their evaluation maps predictions back with the box as published.
    W, H = ITOP.image_size
    v, u = np.mgrid[0:H, 0:W]
    depth = (u + 1000 * v).astype(np.float32)
    box = np.array([96.42177582, 53.26026154, 217.3291626, 240.0])
    crop = compute_crop(ITOP, box=box, mode="authors")
    assert crop.y1 == 240.0
    img = crop_depth(depth, crop, ITOP, mode="authors", normalize=False)
    jj, ii = np.mgrid[0:288, 0:288]
    expect = (96 + (ii * 121) // 288) + 1000 * (53 + (jj * 186) // 288)
    assert np.array_equal(img, expect.astype(np.float32))
    pred = np.array([[[144.0, 288.0, 150.0]]])
    assert np.allclose(crop_to_image(pred, crop), [[[96.42177582 + 0.5 * (217.3291626 - 96.42177582), 240.0, 3.0]]])
