"""Augmentation moves labels with the image: marked pixels at the joints stay under the joints."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.codec import joints_to_crop
from a2j.data.augment import AugmentConfig, AugmentParams, augment_sample, get_preset, sample_params
from a2j.data.crop import compute_crop, crop_depth
from a2j.data.specs import get_spec

NYU, ICVL, ITOP = get_spec("nyu"), get_spec("icvl"), get_spec("itop-side")


def _marked_frame(spec, centre_uv, spread, depth0, step, background, half, rng):
    """A frame with one (2 half + 1)² square per joint, joint j at depth depth0 + step * j."""
    W, H = spec.image_size
    K = spec.num_joints
    depth = np.full((H, W), background, np.float32)
    n = int(np.ceil(np.sqrt(K)))
    cells = rng.permutation(n * n)[:K]
    gap = 2 * spread / n
    joints = np.zeros((K, 3))
    for j, c in enumerate(cells):
        u = round(centre_uv[0] - spread + gap * (c % n + 0.5))
        v = round(centre_uv[1] - spread + gap * (c // n + 0.5))
        d = depth0 + step * (j - K // 2 + 0.5)  # never exactly the centre depth (the clamp's value)
        depth[v - half:v + half + 1, u - half:u + half + 1] = d
        joints[j] = (u, v, d)
    return depth, joints


def _check_blobs(img, target, joints, spec, crop, depth_factor, tol, min_inside):
    """Each joint's marker value must form a blob centred on its transformed position."""
    decoded = img.astype(np.float64) * spec.std + spec.mean           # (Z - theta) * f, or Z * f
    S = crop.size
    checked = 0
    for j in range(len(joints)):
        u, v = target[j, :2]
        if not (4 <= u <= S - 5 and 4 <= v <= S - 5):
            continue  # rotated or zoomed out of the crop
        want = (joints[j, 2] - crop.center_depth) * depth_factor
        # The depth target is the marker's own (decoded) depth, in the target's units.
        assert target[j, 2] == pytest.approx(want * crop.depth_scale, abs=1e-6)
        rows, cols = np.nonzero(np.abs(decoded - want) < 1e-3 * max(1.0, abs(want)))
        assert len(rows) > 0, f"joint {j}: marker not found near {u:.1f}, {v:.1f}"
        near = np.hypot(cols - u, rows - v) < 12
        assert near.mean() > 0.9, f"joint {j}: marker pixels scattered"
        cu, cv = cols[near].mean(), rows[near].mean()
        assert np.hypot(cu - u, cv - v) < tol, f"joint {j}: blob at {cu:.2f},{cv:.2f}, label at {u:.2f},{v:.2f}"
        checked += 1
    assert checked >= min_inside
    return checked


@pytest.mark.parametrize("spec", [NYU, ICVL], ids=lambda s: s.name)
def test_hand_markers_follow_joints_a2j(spec):
    rng = np.random.default_rng(3)
    W, H = spec.image_size
    centre = np.array([W / 2 + 7.3, H / 2 - 4.1, 600.0])
    spread = 0.5 * spec.cube_xy * abs(spec.intrinsics.fx) / centre[2]
    depth, joints = _marked_frame(spec, centre, spread, 600.0, 9.0, 2000.0, 2, rng)
    crop = compute_crop(spec, center=centre)
    cfg = AugmentConfig.paper_hand().with_(noise=False)
    total = 0
    for _ in range(40):
        params = sample_params(cfg, rng, crop.size)
        img, target, _ = augment_sample(depth, joints, crop, spec, cfg, rng, params=params)
        total += _check_blobs(img, target, joints, spec, crop, params.depth_factor, tol=0.9, min_inside=3)
    assert total > 200


def test_body_markers_follow_joints_a2j():
    cfg = AugmentConfig.authors_itop("side")
    rng = np.random.default_rng(4)
    depth, joints = _marked_frame(ITOP, (160.0, 120.0), 70.0, 3.0, 0.04, 0.0, 1, rng)
    crop = compute_crop(ITOP, box=np.array([85.0, 45.0, 235.0, 195.0]))
    for _ in range(30):
        params = sample_params(cfg.with_(erase_prob=0.0), rng, crop.size)
        img, target, _ = augment_sample(depth, joints, crop, ITOP, cfg, rng, params=params)
        assert params.depth_factor == 1.0 and np.allclose(target[:, 2], 50.0 * joints[:, 2])
        _check_blobs(img, target, joints, ITOP, crop, params.depth_factor, tol=1.2, min_inside=5)


@pytest.mark.parametrize("mode", ["a2j", "authors"])
def test_a_bodys_depth_is_scaled_about_the_body_not_the_camera(mode):
    """The paper's "scaling in depth" for a body 3 m away: the body grows (or shrinks) in depth about its
    own median depth, as in the image, instead of moving to 4.5 m at a scale of 1.5; the markers in the
    input and the depth targets agree."""
    cfg = AugmentConfig.paper_hand().with_(noise=False, erase_prob=0.0, rotation=0.0, jitter=0.0)
    rng = np.random.default_rng(4)
    depth, joints = _marked_frame(ITOP, (160.0, 120.0), 70.0, 3.0, 0.04, 0.0, 1, rng)
    crop = compute_crop(ITOP, box=np.array([85.0, 45.0, 235.0, 195.0]))
    for factor in (0.5, 1.5):
        params = AugmentParams(scale=factor, depth_factor=factor)
        img, target, _ = augment_sample(depth, joints, crop, ITOP, cfg, rng, params=params, mode=mode)
        # the body's depth extent scales by f: Z'_j - Z'_0 = f (Z_j - Z_0), times the body depth scale 50
        assert np.allclose(target[:, 2] - target[0, 2], 50.0 * factor * (joints[:, 2] - joints[0, 2]), atol=1e-6)
        # and it stays where it was: about 3 m away (not 4.5 m at 1.5), within the body's own extent
        assert abs(np.mean(target[:, 2]) / 50.0 - np.mean(joints[:, 2])) < 0.1
        decoded = img.astype(np.float64) * ITOP.std + ITOP.mean
        for j in range(len(joints)):
            u, v = (int(round(x)) for x in target[j, :2])
            if 2 <= u < crop.size - 2 and 2 <= v < crop.size - 2 and decoded[v, u] > 0.5:
                assert decoded[v, u] == pytest.approx(target[j, 2] / 50.0, abs=0.03)


def test_hand_markers_follow_joints_authors_mode():
    # The authors' pipeline crops with an integer slice but maps labels with the float box, and
    # floors in its nearest resize: image and labels agree to 1-2 source pixels there.
    rng = np.random.default_rng(5)
    centre = np.array([311.6, 247.2, 700.0])
    depth, joints = _marked_frame(NYU, centre, 45.0, 700.0, 9.0, 2000.0, 4, rng)
    crop = compute_crop(NYU, center=centre, mode="authors")
    cfg = AugmentConfig.authors_nyu().with_(scale=(0.9, 1.3), erase_prob=0.0)
    for _ in range(20):
        params = sample_params(cfg, rng, crop.size)
        img, target, _ = augment_sample(depth, joints, crop, NYU, cfg, rng, mode="authors", params=params)
        _check_blobs(img, target, joints, NYU, crop, params.depth_factor, tol=3.0, min_inside=5)


def test_identity_params_equal_plain_crop():
    rng = np.random.default_rng(6)
    depth = rng.uniform(500, 900, (480, 640)).astype(np.float32)
    crop = compute_crop(NYU, center=np.array([300.0, 260.0, 700.0]))
    joints = np.array([[300.0, 260.0, 710.0], [280.5, 250.25, 650.0]])
    for mode in ("a2j", "authors"):
        c = compute_crop(NYU, center=np.array([300.0, 260.0, 700.0]), mode=mode)
        img, target, _ = augment_sample(depth, joints, c, NYU, get_preset("none"), rng, mode=mode,
                                        params=AugmentParams())
        assert np.array_equal(img, crop_depth(depth, c, NYU, mode=mode))
        assert np.allclose(target, joints_to_crop(joints, c))
    assert crop.size == 176


def test_jitter_moves_box_edges():
    # Jitter alone: targets equal the plain mapping through the jittered box.
    crop = compute_crop(NYU, center=np.array([320.0, 240.0, 800.0]))
    joints = np.array([[330.0, 250.0, 800.0]])
    p = AugmentParams(jitter=(3.0, -2.0, -4.0, 5.0))
    depth = np.zeros((480, 640), np.float32)
    _, target, m = augment_sample(depth, joints, crop, NYU, AugmentConfig(), np.random.default_rng(0), params=p)
    x0, y0, x1, y1 = crop.x0 + 3, crop.y0 - 2, crop.x1 - 4, crop.y1 + 5
    assert np.allclose(target[0, :2], [(330 - x0) * 176 / (x1 - x0), (250 - y0) * 176 / (y1 - y0)])


def test_noise_on_measured_pixels_only():
    rng = np.random.default_rng(7)
    depth = np.full((480, 640), 820.0, np.float32)
    depth[:, :320] = 0.0                                              # left half: holes
    crop = compute_crop(NYU, center=np.array([320.0, 240.0, 800.0]))
    cfg = AugmentConfig(noise_sigma=0.1)
    img, _, _ = augment_sample(depth, None, crop, NYU, cfg, rng, params=AugmentParams(noise=True))
    decoded = img * NYU.std + NYU.mean
    assert np.allclose(decoded[:, :80], 0.0, atol=1e-4)               # holes -> centre, no noise
    right = decoded[:, 96:] - 20.0
    assert abs(right.std() - 0.1 * NYU.std) < 0.05 * 0.1 * NYU.std
    assert abs(right.mean()) < 0.05


def test_random_erasing_adds_scaled_noise_to_the_patch():
    # spec §4.1/§4.2: the patch *adds* scale * N(0, 1) (1 for NYU, 0.2 for ITOP); it does not fill.
    depth = np.full((480, 640), 820.0, np.float32)
    crop = compute_crop(NYU, center=np.array([320.0, 240.0, 800.0]))
    values = np.arange(30 * 40, dtype=np.float64).reshape(30, 40) / 100.0
    p = AugmentParams(erase=(10, 20, 30, 40), erase_values=values)
    plain = crop_depth(depth, crop, NYU)
    for cfg, scale in ((AugmentConfig.authors_nyu(), 1.0), (AugmentConfig.authors_itop("side"), 0.2)):
        img, _, _ = augment_sample(depth, None, crop, NYU, cfg, np.random.default_rng(0), params=p)
        want = plain.copy()
        want[10:40, 20:60] += np.float32(scale) * values.astype(np.float32)
        assert np.array_equal(img, want)
        assert np.array_equal(img[:10], plain[:10]) and np.array_equal(img[:, 60:], plain[:, 60:])
    with pytest.raises(ValueError, match="erase_values"):
        augment_sample(depth, None, crop, NYU, AugmentConfig.authors_nyu(), np.random.default_rng(0),
                       params=AugmentParams(erase=(10, 20, 30, 40)))


def test_integer_draws_are_randint():
    # randint(-r, r) gives the integers -r ... r-1 (spec §4.1): all of them appear, nothing else.
    rng = np.random.default_rng(11)
    draws = [sample_params(AugmentConfig.authors_itop("side"), rng, 288) for _ in range(3000)]
    angles = {p.angle for p in draws}
    offsets = {j for p in draws for j in p.jitter}
    assert angles == set(map(float, range(-45, 45)))
    assert offsets == set(map(float, range(-15, 15)))
    assert all(p.depth_factor == 1.0 and 0.8 <= p.scale < 1.2 for p in draws)
    erased = [p for p in draws if p.erase is not None]
    assert all(p.erase_values.shape == p.erase[2:] for p in erased)


def test_draw_distributions_match_the_recipe():
    rng = np.random.default_rng(9)
    S = 176
    hand = [sample_params(AugmentConfig.authors_nyu(), rng, S) for _ in range(3000)]
    angles = np.array([p.angle for p in hand])
    scales = np.array([p.scale for p in hand])
    jit = np.array([p.jitter for p in hand])
    assert angles.min() >= -180 and angles.max() < 180 and abs(angles.mean()) < 6 and angles.std() > 95
    assert np.array_equal(angles, np.round(angles))  # the authors' integer degrees
    assert scales.min() >= 0.5 and scales.max() < 1.5
    assert np.allclose([p.depth_factor for p in hand], scales)
    assert np.abs(jit).max() <= 5 and jit.std() > 2.5
    assert not any(p.noise for p in hand)                       # the authors never added their noise
    erased = [p.erase for p in hand if p.erase is not None]
    assert 0.45 < len(erased) / len(hand) < 0.55
    areas = np.array([h * w for _, _, h, w in erased]) / S**2
    assert areas.min() > 0.015 and areas.max() < 0.42
    aspects = np.array([h / w for _, _, h, w in erased])
    assert aspects.min() > 0.28 and aspects.max() < 1 / 0.28
    assert all(t + h <= S and left + w <= S for t, left, h, w in erased)
    paper = [sample_params(AugmentConfig.paper_hand(), rng, S) for _ in range(2000)]
    assert 0.45 < np.mean([p.noise for p in paper]) < 0.55 and all(p.erase is None for p in paper)
    top = [sample_params(get_preset("authors-itop-top"), rng, 288) for _ in range(500)]
    assert max(abs(p.angle) for p in top) <= 30 and all(0.8 <= p.scale < 1.2 and p.depth_factor == 1 for p in top)


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="scale"):
        AugmentConfig(scale=(1.5, 0.5))
    with pytest.raises(ValueError, match="preset"):
        get_preset("nope")
