"""A2JDataset items from an in-test list of Samples (the reader contract: a sequence of Sample)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from a2j.codec import crop_to_image
from a2j.data.augment import AugmentConfig
from a2j.data.crop import compute_crop, crop_depth
from a2j.data.dataset import A2JDataset
from a2j.data.specs import get_spec
from a2j.data.types import Sample

NYU, ITOP, K2HPD = get_spec("nyu"), get_spec("itop-side"), get_spec("k2hpd")


def _hand_samples(n=4, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        depth = np.zeros((480, 640), np.float32)
        u, v, d = rng.uniform(200, 440), rng.uniform(150, 330), rng.uniform(500, 900)
        depth[int(v) - 40:int(v) + 40, int(u) - 30:int(u) + 30] = d + rng.uniform(-20, 20, (80, 60))
        offsets = rng.uniform(-1, 1, (14, 3)) * [30, 40, 30]
        joints = np.array([u, v, d]) + offsets
        out.append(Sample(f"frame{i}", NYU, lambda depth=depth: depth, joints_uvd=joints,
                          intrinsics=NYU.intrinsics, center=np.array([u, v, d])))
    return out


def test_eval_item_shapes_and_exact_inverse():
    samples = _hand_samples()
    ds = A2JDataset(samples, train=False, augment=AugmentConfig.paper_hand())  # ignored: not training
    item = ds[1]
    assert item["image"].shape == (1, 176, 176) and item["image"].dtype == torch.float32
    assert item["target"].shape == (14, 3) and item["crop"].shape == (6,) and item["affine"].shape == (2, 3)
    assert item["index"] == 1 and bool(item["valid"].all())
    back = crop_to_image(item["target"][None].double(), item["crop"][None].double(), 176)[0]
    assert np.allclose(back.numpy(), samples[1].joints_uvd, atol=2e-3)
    assert np.allclose(item["joints_uvd"].numpy(), samples[1].joints_uvd, atol=1e-3)
    # The image is the plain crop around the labels' centre.
    crop = compute_crop(NYU, center=(samples[1].joints_uvd.min(0) + samples[1].joints_uvd.max(0)) / 2)
    assert np.allclose(item["image"][0].numpy(), crop_depth(samples[1].load_depth(), crop, NYU))


def test_missing_joints_are_masked_not_nan():
    samples = _hand_samples(2)
    samples[0].joints_uvd[3] = np.nan
    item = A2JDataset(samples, train=True, augment=AugmentConfig.paper_hand(), seed=1)[0]
    assert not bool(item["valid"][3]) and int(item["valid"].sum()) == 13
    for key in ("target", "joints_uvd"):
        assert torch.isfinite(item[key]).all() and torch.all(item[key][3] == 0)


def test_train_targets_follow_the_applied_affine_and_seed():
    samples = _hand_samples()
    ds = A2JDataset(samples, train=True, augment=AugmentConfig.paper_hand(), seed=7)
    a, b = ds[2], ds[2]
    assert torch.equal(a["image"], b["image"]) and torch.equal(a["target"], b["target"])
    ds.set_epoch(1)
    c = ds[2]
    assert not torch.equal(a["image"], c["image"])
    j = samples[2].joints_uvd
    uv = j[:, :2] @ a["affine"][:, :2].double().numpy().T + a["affine"][:, 2].double().numpy()
    assert np.allclose(a["target"][:, :2].numpy(), uv, atol=1e-2)


def test_sample_prior_is_used_and_missing_prior_reported():
    samples = _hand_samples(1)
    item = A2JDataset(samples, train=False, prior="sample")[0]
    want = compute_crop(NYU, center=samples[0].center).to_array().astype(np.float32)
    assert np.allclose(item["crop"].numpy(), want)
    unlabeled = [Sample("lonely.png", NYU, samples[0]._loader, intrinsics=NYU.intrinsics)]
    with pytest.raises(ValueError, match="lonely.png"):
        A2JDataset(unlabeled, train=False, prior="labels")[0]
    # With no labels but a prior, the item still comes (for prediction), with nothing valid.
    unlabeled[0].center = samples[0].center
    item = A2JDataset(unlabeled, train=False, prior="sample")[0]
    assert not bool(item["valid"].any()) and torch.all(item["target"] == 0)


def test_authors_mode_item_and_batching():
    samples = _hand_samples()
    ds = A2JDataset(samples, train=False, mode="authors", prior="sample")
    crop = compute_crop(NYU, center=samples[0].center, mode="authors")
    assert np.array_equal(ds[0]["image"][0].numpy(), crop_depth(samples[0].load_depth(), crop, NYU, mode="authors"))
    batch = next(iter(DataLoader(A2JDataset(samples, train=True, augment=AugmentConfig.authors_nyu(),
                                            mode="authors"), batch_size=4)))
    assert batch["image"].shape == (4, 1, 176, 176) and batch["crop"].shape == (4, 6)
    assert batch["target"].shape == (4, 14, 3) and batch["index"].tolist() == [0, 1, 2, 3]


def test_bodies_3d_and_2d():
    depth = np.zeros((240, 320), np.float32)
    depth[40:220, 120:200] = 3.0
    joints = np.column_stack([np.linspace(130, 190, 15), np.linspace(50, 210, 15), np.full(15, 3.0)])
    item = A2JDataset([Sample("p0", ITOP, lambda: depth, joints_uvd=joints)], train=False)[0]
    assert item["image"].shape == (1, 288, 288)
    assert np.allclose(item["target"][:, 2].numpy(), 150.0)        # 50 * Z, Z = 3 m
    box = item["crop"].numpy()[:4]
    assert np.allclose(box, [130 - 15, 50 - 15, 190 + 15, 210 + 15])  # spec.box_margin around the joints
    depth8 = np.full((212, 256), 90.0, np.float32)
    j2 = joints[:, :2].copy()[:, None].repeat(2, 1).reshape(-1, 2)[:19] * 0.7
    item = A2JDataset([Sample("k0", K2HPD, lambda: depth8, joints_uvd=j2)], train=True,
                      augment=AugmentConfig.authors_itop("side"), seed=0)[0]
    assert item["target"].shape == (19, 2) and item["joints_uvd"].shape == (19, 2)


def test_wrong_joint_count_is_a_clear_error():
    s = _hand_samples(1)[0]
    s.joints_uvd = s.joints_uvd[:10]
    with pytest.raises(ValueError, match="frame0.*joints_uvd"):
        A2JDataset([s], train=False)[0]
