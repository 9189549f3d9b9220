"""Synthetic frames: labels consistent with the rendered surface, units, determinism, API."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.camera import uvd_to_xyz, xyz_to_uvd
from a2j.data.specs import get_spec
from a2j.data.synth import preset, render_body_frame, render_hand_frame, synth_frame

MODEL_LABELS = {"hand": (1, 2), "body": tuple(range(15))}


@pytest.mark.parametrize("name", ["nyu", "icvl", "itop-side", "itop-top"])
def test_joints_lie_behind_the_visible_surface_at_their_pixels(name):
    """A joint inside a closed model: the ray to its pixel meets the surface no later than the joint."""
    p = preset(name)
    w, h = p.image_size
    n_visible = n_inside = 0
    for i in range(4):
        f = synth_frame(p, 11, "test", 2 * i)  # even indices: no frame flagged invalid
        assert f.valid
        u, v = np.round(f.joints_uvd[:, 0]).astype(int), np.round(f.joints_uvd[:, 1]).astype(int)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        surf = f.surface[v[inside], u[inside]]
        d = f.joints_uvd[inside, 2]
        tol = 0.5 if p.depth_unit == "mm" else 0.0005  # the neighbouring pixel's ray, float32 z-buffer
        assert (surf > 0).all() and (surf <= d + tol).all()
        vis = f.visible & inside
        assert np.isin(f.label[v[vis], u[vis]], MODEL_LABELS[p.kind]).all()
        n_visible += int(vis.sum())
        n_inside += int(inside.sum())
    assert n_visible >= 0.4 * n_inside  # the check above is not vacuous


def test_hand_frame_api_in_dataset_units_and_joint_order():
    spec = get_spec("nyu")
    depth, uvd, xyz = render_hand_frame(spec, np.random.default_rng(0))
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    assert uvd.shape == xyz.shape == (14, 3)
    np.testing.assert_allclose(uvd_to_xyz(uvd, spec.intrinsics), xyz, atol=1e-9)
    assert 300 < xyz[:, 2].min() and xyz[:, 2].max() < 1000           # mm, NYU-like distance
    palm_to_tips = np.linalg.norm(xyz[[0, 2, 4, 6, 8]] - xyz[13], axis=1)
    assert (palm_to_tips > 30).all() and (palm_to_tips < 160).all()   # a hand-sized skeleton
    fg = depth[depth > 0]
    assert fg.min() < xyz[:, 2].min()                                   # the surface is in front of the joints
    with pytest.raises(ValueError, match="body dataset"):
        render_hand_frame("itop-side", np.random.default_rng(0))


def test_body_frame_api_units():
    depth, uvd, xyz = render_body_frame("itop-side", np.random.default_rng(1))
    assert depth.shape == (240, 320) and 0.3 < depth[depth > 0].min() and depth.max() < 7.0   # metres
    np.testing.assert_allclose(xyz_to_uvd(xyz, get_spec("itop-side").intrinsics), uvd, atol=1e-9)
    assert 1.2 < xyz[0, 1] - xyz[13:, 1].min() < 2.2  # head above the feet by a person's height, in m (y up)
    depth, uv, _ = render_body_frame("k2hpd", np.random.default_rng(2))
    assert depth.shape == (212, 256) and uv.shape == (19, 2)
    assert np.array_equal(depth, np.round(depth)) and depth.max() <= 255
    assert ((uv >= 0) & (uv < [256, 212])).all()   # K2HPD keeps every joint in the frame


def test_frames_are_deterministic_and_independent_of_each_other():
    p = preset("hands2017")
    a, b = synth_frame(p, 3, "train", 5), synth_frame(p, 3, "train", 5)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.joints_xyz, b.joints_xyz)
    other = synth_frame(p, 4, "train", 5)
    assert not np.array_equal(a.joints_xyz, other.joints_xyz)
    assert not np.array_equal(a.joints_xyz, synth_frame(p, 3, "test", 5).joints_xyz)


def test_hand_centre_sits_on_the_hand_and_noise_and_holes_are_present():
    p = preset("nyu")
    f = synth_frame(p, 8, "train", 0)
    hand_px = np.argwhere(f.label == 1)
    (v0, u0), (v1, u1) = hand_px.min(axis=0), hand_px.max(axis=0)
    assert u0 <= f.center[0] <= u1 and v0 <= f.center[1] <= v1
    assert f.joints_uvd[:, 2].min() - 60 < f.center[2] < f.joints_uvd[:, 2].max() + 20
    seen = (f.surface > 0) & (f.depth > 0)
    diff = f.depth[seen] - f.surface[seen]
    assert 0.2 < diff.std() < 10.0                      # Gaussian sensor noise of a few mm at most
    assert ((f.surface > 0) & (f.depth == 0)).sum() > 100  # holes: dropout and edges


@pytest.mark.parametrize("name, indices", [("itop-side", (0, 4, 11, 15, 24)), ("itop-top", (0, 3, 4, 8, 9)),
                                           ("custom-body", (35, 48))])
def test_body_joints_stay_inside_the_image(name, indices):
    """Every labelled joint of a valid body frame projects inside the image, as `a2j data check`
    demands (these frames of seed 0 once put a foot, an elbow or a hand outside)."""
    p = preset(name)
    w, h = p.image_size
    for i in indices:
        f = synth_frame(p, 0, "train", i)
        assert f.valid
        u, v = f.joints_uvd[:, 0], f.joints_uvd[:, 1]
        assert ((u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)).all(), (name, i, f.joints_uvd[:, :2])


def test_itop_flags_some_frames_invalid():
    p = preset("itop-top")
    flags = [synth_frame(p, 0, "train", i).valid for i in range(3)]
    assert flags == [True, False, True]


def test_a_custom_spec_renders_with_its_own_camera(tmp_path):
    from a2j.data.readers import open_dataset
    from a2j.data.synth import write_dataset

    write_dataset("custom", tmp_path, 1, split="test", progress=False)
    spec = open_dataset("custom", tmp_path, "test").spec   # built by the reader from meta.json
    depth, uvd, xyz = render_hand_frame(spec, np.random.default_rng(0))
    assert depth.shape == (spec.image_size[1], spec.image_size[0]) and uvd.shape == (21, 3)
    np.testing.assert_allclose(xyz_to_uvd(xyz, spec.intrinsics), uvd, atol=1e-9)
    with pytest.raises(ValueError, match="no synthetic model"):
        from dataclasses import replace
        render_hand_frame(replace(spec, joint_names=spec.joint_names[:5]), np.random.default_rng(0))
