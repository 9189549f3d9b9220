"""Overlay drawing: colour mapping order and where joints and anchors land in the image."""

from __future__ import annotations

import numpy as np

from a2j.inference.draw import colorize_depth, draw_overlay


def test_near_is_brighter_and_missing_is_black():
    depth = np.array([[0.0, 500.0, 700.0]], dtype=np.float32)
    image = colorize_depth(depth, (500.0, 700.0))
    brightness = image.astype(int).sum(axis=-1)[0]
    assert brightness[0] == 0 and brightness[1] > brightness[2] > 0


def test_zoomed_region_places_joint_and_anchor():
    depth = np.zeros((100, 200), dtype=np.float32)
    # region 40 px wide shown at 400 px: scale 10; image point (70, 30) -> output ((70.5 - 60)·10 - 0.5) = 104.5
    image = draw_overlay(depth, np.array([[70.0, 30.0]]), (), anchors_uv=np.array([[90.0, 45.0]]),
                         anchor_weights=np.array([0.5]), region=(60, 20, 100, 60), out_size=400)
    assert image.shape == (400, 400, 3)
    assert image[int(round((30.5 - 20) * 10 - 0.5)), int(round(104.5))].sum() > 0       # the joint dot
    assert image[int(round((45.5 - 20) * 10 - 0.5)), int(round((90.5 - 60) * 10 - 0.5))].sum() > 0  # the anchor
    assert image[5, 395].sum() == 0                                                      # background stays black


def test_full_frame_scale_for_small_frames():
    image = draw_overlay(np.ones((240, 320), np.float32), np.zeros((0, 2)), ())
    assert image.shape == (480, 640, 3)  # integer scale 2 brings the long side to >= 640
