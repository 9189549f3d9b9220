"""One training step of the authors' released recipes, re-implemented here plainly from the spec
(§3 loss, §4.1 NYU code, §4.2 ITOP code, §5 crop), compared with a2j's step through the `nyu` and
`itop-side` presets' module.

The reference is written from the spec's text with per-sample loops: the crop with given box
offsets, the rotation/scale warp with a given angle and scale, random erasing with a given patch,
the authors' loss (means per sample, then the batch), and torch's Adam update written out by
hand (coupled L2 weight decay, bias-corrected moments). Image arithmetic is float32 as in the
authors' NumPy code (and OpenCV's resize/warp, the operations the spec names); the network step is
float64. Only the network (already proven equal to the authors' at inference) and its anchor
positions are shared. Backbone and input size are shrunk (ResNet-18, 32 px) by overriding the
presets' model fields; the recipe (loss, augmentation, optimiser) is the preset's.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import cv2
import numpy as np
import pytest
import torch

from _init_stats import check_authors_init
from a2j.data.augment import AugmentParams
from a2j.data.dataset import A2JDataset
from a2j.data.specs import get_spec
from a2j.data.types import Sample
from a2j.training.loading import load_config
from a2j.training.module import A2JModule

S = 32  # input size of the shrunk model (the recipe's own: 176 hands, 288 bodies)


# --------------------------------------------------------------------------- reference (spec)
def _hand_box_f32(center, spec):
    """§5: centre lifted to camera space, ±xy_thres mm in x and y, corners projected back, min/max
    per axis; float32 as the authors' centre arrays."""
    f = np.float32
    u, v, d = (f(c) for c in center)
    fx, fy, cx, cy = (f(x) for x in (spec.intrinsics.fx, spec.intrinsics.fy, spec.intrinsics.cx, spec.intrinsics.cy))
    c = f(spec.cube_xy)
    x, y = (u - cx) * d / fx, (v - cy) * d / fy
    us = [(x - c) * fx / d + cx, (x + c) * fx / d + cx]
    vs = [(y + c) * fy / d + cy, (y - c) * fy / d + cy]
    return [float(min(us)), float(min(vs)), float(max(us)), float(max(vs))]


def _reference_sample(depth, joints, box, spec, draws, *, hand, depth_scaling, erase_scale):
    """§4.1/§4.2 for one sample: (S, S) float32 input and (K, 3) float64 targets."""
    H, W = depth.shape
    j = draws.jitter
    x0, y0 = max(box[0] + j[0], 0.0), max(box[1] + j[1], 0.0)          # offsets, then clip
    x1, y1 = min(box[2] + j[2], W - 1.0), min(box[3] + j[3], H - 1.0)
    patch = depth[int(y0):int(y1), int(x0):int(x1)]                    # integer slice
    img = cv2.resize(patch, (S, S), interpolation=cv2.INTER_NEAREST).astype(np.float32)
    if hand:
        c = np.float32(np.float32(box[4]))                             # centre depth
        img[img >= c + np.float32(spec.cube_depth)] = c                 # clamp to the centre depth
        img[img <= c - np.float32(spec.cube_depth)] = c
        img = img - c
    if depth_scaling:
        img = img * np.float32(draws.scale)
    img = (img - np.float32(spec.mean)) / np.float32(spec.std)
    m = cv2.getRotationMatrix2D((S / 2, S / 2), draws.angle, draws.scale)
    img = cv2.warpAffine(img, m, (S, S))                               # default arguments
    target = np.zeros((len(joints), 3))
    for k, (u, v, z) in enumerate(joints):
        cu, cv_ = (u - x0) * S / (x1 - x0), (v - y0) * S / (y1 - y0)   # float box for the labels
        target[k, 0] = m[0, 0] * cu + m[0, 1] * cv_ + m[0, 2]
        target[k, 1] = m[1, 0] * cu + m[1, 1] * cv_ + m[1, 2]
        if hand:
            target[k, 2] = (z - float(np.float32(box[4]))) * (draws.scale if depth_scaling else 1.0)
        else:
            target[k, 2] = spec.depth_scale * z                         # 50 Z, metres
    if draws.erase is not None:
        t, left, h, w = draws.erase
        img[t:t + h, left:left + w] += draws.erase_values.astype(np.float32) * np.float32(erase_scale)
    return img, target


def _l_tau(x, tau):
    a = x.abs()
    return torch.where(a < tau, x * x / (2 * tau), a - tau / 2)


def _reference_loss(out, target, anchors, alpha, lam):
    """§3, the authors' variant: per sample the means over joints (and coordinates) of
    L_1(in-plane), |depth| and L_1(surrounding); then batch means; total = surr + lam (alpha in + depth)."""
    inplane, depth, surround = [], [], []
    for b in range(target.shape[0]):
        w = torch.softmax(out.anchor_logits[b], dim=0)                 # (A, K) over anchors
        K = target.shape[1]
        s_i, s_d, s_s = [], [], []
        for k in range(K):
            pos = (w[:, k, None] * (anchors + out.offsets[b, :, k])).sum(0)   # Ŝ_j
            d = (w[:, k] * out.depths[b, :, k]).sum()                         # D̂_j
            centre = (w[:, k, None] * anchors).sum(0)                         # Σ P̃ S(a)
            s_i.append(_l_tau(pos - target[b, k, :2], 1.0).mean())
            s_d.append((d - target[b, k, 2]).abs())
            s_s.append(_l_tau(centre - target[b, k, :2], 1.0).mean())
        inplane.append(torch.stack(s_i).mean())
        depth.append(torch.stack(s_d).mean())
        surround.append(torch.stack(s_s).mean())
    inplane, depth, surround = (torch.stack(t).mean() for t in (inplane, depth, surround))
    return surround + lam * (alpha * inplane + depth)


def _adam_first_step(params, grads, lr, wd, betas=(0.9, 0.999), eps=1e-8):
    """torch.optim.Adam's first update, written out: g += wd θ; m, v from zero; bias-corrected."""
    out = []
    for p, g in zip(params, grads, strict=True):
        g = g + wd * p
        m, v = (1 - betas[0]) * g, (1 - betas[1]) * g * g
        m_hat, v_hat = m / (1 - betas[0]), v / (1 - betas[1])
        out.append(p - lr * m_hat / (v_hat.sqrt() + eps))
    return out


# --------------------------------------------------------------------------- scenes
def _hand_scene(rng, spec):
    H, W = spec.image_size[1], spec.image_size[0]
    depth = np.full((H, W), 2000.0, np.float32)
    samples = []
    for i in range(2):
        # the second hand lies at the left border: its cube box starts left of the frame, so the
        # offsets are added before the clip (the authors' order)
        u, v, d = (300.0, 70.0)[i] + rng.uniform(-3, 3), 250.0 - 20 * i + rng.uniform(-3, 3), 650.0 + 40 * i
        frame = depth.copy()
        yy, xx = np.mgrid[0:H, 0:W]
        blob = (xx - u) ** 2 + (yy - v) ** 2 < 45 ** 2
        frame[blob] = (d + 30 * np.sin(xx[blob] / 7.0) + rng.uniform(-5, 5, blob.sum())).astype(np.float32)
        joints = np.column_stack([u + rng.uniform(-35, 35, spec.num_joints), v + rng.uniform(-35, 35, spec.num_joints),
                                  d + rng.uniform(-60, 60, spec.num_joints)])
        center = np.array([u, v, d])
        samples.append((frame, joints, center))
    return samples


def _body_scene(rng, spec):
    W, H = spec.image_size
    samples = []
    for i in range(2):
        frame = np.full((H, W), 4.5, np.float32)
        x0, y0 = 110.0 + 10 * i, 30.0 - 5 * i
        frame[int(y0) + 5:int(y0) + 170, int(x0) + 10:int(x0) + 80] = 2.8 + rng.uniform(-0.1, 0.1, (165, 70))
        joints = np.column_stack([x0 + rng.uniform(10, 80, spec.num_joints), y0 + rng.uniform(5, 170, spec.num_joints),
                                  2.8 + rng.uniform(-0.2, 0.2, spec.num_joints)])
        box = np.array([x0 - 3.5, y0 - 40.25, x0 + 92.0, y0 + 225.5])  # partly outside the frame (clip)
        samples.append((frame, joints, box))
    return samples


DRAWS = [
    dict(jitter=(-3.0, 2.0, 4.0, -5.0), angle=37.0, scale=1.23),
    dict(jitter=(4.0, -5.0, -1.0, 3.0), angle=-122.0, scale=0.61),
]


def _draws(rng, i, depth_scaling, erase):
    d = DRAWS[i]
    er = (3, 5, 9, 14) if erase and i == 0 else None
    values = rng.standard_normal((9, 14)) if er else None
    return AugmentParams(angle=d["angle"], scale=d["scale"], depth_factor=d["scale"] if depth_scaling else 1.0,
                         jitter=d["jitter"], erase=er, erase_values=values)


CASES = {
    # preset: (dataset, hand, depth scaling, erase noise scale, alpha, lambda): spec §4.1 / §4.2 (λ = 3
    # behind 88.0 mAP, not the released ITOP script's 5)
    "nyu": ("nyu", True, True, 1.0, 0.5, 3.0),
    "itop-side": ("itop-side", False, False, 0.2, 1.0, 3.0),
    "itop-top": ("itop-top", False, False, 0.2, 1.0, 3.0),
}


@pytest.mark.parametrize(("preset", "channels_last"), [(p, False) for p in sorted(CASES)] + [("nyu", True)])
def test_one_authors_training_step_equals_the_reference(preset: str, channels_last: bool) -> None:
    dataset, hand, depth_scaling, erase_scale, alpha, lam = CASES[preset]
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    config = load_config(preset, ["model.backbone=resnet18", "model.pretrained=false", f"model.input_size={S}",
                                  f"trainer.channels_last={str(channels_last).lower()}"])
    spec = dataclasses.replace(get_spec(dataset), input_size=S)
    scene = _hand_scene(rng, spec) if hand else _body_scene(rng, spec)
    if hand:
        x0 = _hand_box_f32(scene[1][2], spec)[0]
        assert x0 + DRAWS[1]["jitter"][0] < 0 < x0 + 110
    else:
        assert scene[0][2][1] < 0 and scene[0][2][3] > spec.image_size[1] - 1
    draws = [_draws(rng, i, depth_scaling, erase=True) for i in range(len(scene))]

    # ---- the reference batch, from the spec
    ref_img, ref_tgt = [], []
    for (frame, joints, prior), d in zip(scene, draws, strict=True):
        box = _hand_box_f32(prior, spec) + [prior[2]] if hand else list(prior)
        img, tgt = _reference_sample(frame, joints, box, spec, d, hand=hand, depth_scaling=depth_scaling,
                                     erase_scale=erase_scale)
        ref_img.append(img)
        ref_tgt.append(tgt)

    # ---- a2j's data pipeline with the same draws (the preset's augment and crop mode)
    samples = [Sample(f"f{i}", spec, lambda f=f: f, joints_uvd=j, intrinsics=spec.intrinsics,
                      center=p if hand else None, box=None if hand else p)
               for i, (f, j, p) in enumerate(scene)]
    ds = A2JDataset(samples, train=True, augment=config.augment, mode=config.data.preprocessing, prior="sample")
    items = [ds.item(i, draws=d) for i, d in enumerate(draws)]
    for item, img, tgt in zip(items, ref_img, ref_tgt, strict=True):
        assert np.array_equal(item["image"][0].numpy(), img)       # same float32 operations
        assert np.allclose(item["target"].numpy(), tgt, rtol=0, atol=1e-4 * max(1.0, np.abs(tgt).max()))

    # ---- one step, float64, on the reference batch
    image = torch.from_numpy(np.stack(ref_img)[:, None].astype(np.float64))
    target = torch.from_numpy(np.stack(ref_tgt))
    module = A2JModule(config, spec).double().train()
    k = spec.num_joints
    for head, c_in, out in ((module.model.offset_head, 512, 32 * k), (module.model.depth_head, 512, 16 * k),
                            (module.model.proposal_head, 256, 16 * k)):
        check_authors_init(head, c_in, out)  # spec §4.2: both recipes' heads start from Xavier-normal
    ref_model = copy.deepcopy(module.model)
    params = [p for p in ref_model.parameters()]
    out = ref_model(image)
    ref_loss = _reference_loss(out, target, ref_model.anchors.double(), alpha, lam)
    grads = torch.autograd.grad(ref_loss, params)
    with torch.no_grad():
        want = _adam_first_step(params, grads, config.optim.lr, config.optim.weight_decay)

    opt = module.configure_optimizers()["optimizer"]
    assert opt.defaults["fused"] is True  # the one-kernel Adam (3x cheaper on CPU), checked against the reference
    batch = {"image": image, "target": target, "valid": torch.ones(target.shape[:2], dtype=torch.bool)}
    terms = module.compute_loss(batch)
    opt.zero_grad()
    terms["total"].backward()
    opt.step()

    assert terms["total"].dtype == torch.float64
    # trainer.channels_last: the same step (the reference is laid out plainly), NHWC weights
    assert module.model.backbone.conv1.weight.is_contiguous(memory_format=torch.channels_last) == channels_last
    assert math.isclose(float(terms["total"].detach()), float(ref_loss.detach()), rel_tol=1e-9)
    # control: the loss tells λ apart (the released ITOP script's 5 gives another total)
    other = _reference_loss(out, target, ref_model.anchors.double(), alpha, 5.0 if lam == 3.0 else 3.0)
    assert not math.isclose(float(other.detach()), float(ref_loss.detach()), rel_tol=1e-3)
    got = list(module.model.parameters())
    worst = max(float((g.detach() - w).abs().max()) for g, w in zip(got, want, strict=True))
    assert worst < 1e-9, worst
    # The step did something: every weight moved by about lr (Adam's first step is ~lr * sign(g)).
    moved = max(float((g.detach() - p.detach()).abs().max()) for g, p in zip(got, params, strict=True))
    assert moved > 0.5 * config.optim.lr


def test_training_loader_keeps_the_last_partial_batch(tmp_path) -> None:
    # spec §4.2: both scripts' training loaders have drop_last False: 10 frames in batches of 4 are 4, 4, 2
    from _train_data import tiny_overrides, write_hand_dataset
    from a2j.training.datamodule import A2JDataModule

    root = write_hand_dataset(tmp_path / "data", n=14)
    config = load_config("nyu", tiny_overrides(root, tmp_path / "run", **{
        "data.batch_size": 4, "data.val_fraction": 0.25, "model.input_size": S}))
    data = A2JDataModule(config)
    assert len(data.train_indices) == 10
    sizes = [len(batch["image"]) for batch in data.train_dataloader()]
    assert sizes == [4, 4, 2]  # dropping the remainder (the control) would give [4, 4]
    assert sum(sizes) == len(data.train_indices)
