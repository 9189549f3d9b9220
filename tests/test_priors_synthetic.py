"""Automatic priors on rendered frames of ``a2j.data.synth``, against the frames' true hand centre
(the hand pixels' centroid) and true person box (the person pixels' extent).

The earlier heuristics (nearest object's centre of mass; Otsu foreground box) scored, on these
very frames: hand-centre medians of 35 / 24 / 28 mm (NYU / ICVL / HANDS2017, with 2-5 of the 10
frames beyond 50 mm: the forearm pulled the centre off the hand) and box IoU medians of
0.27 / 1.0 / 0.19 (ITOP side / top / K2HPD, minima 0.0 / 0.78 / 0.0: the floor joined the person)."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.camera import uvd_to_xyz
from a2j.data.priors import auto_box, auto_center, detection_step
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame

SEED, FRAMES = 6, 10


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    w = max(min(a[2], b[2]) - max(a[0], b[0]), 0.0)
    h = max(min(a[3], b[3]) - max(a[1], b[1]), 0.0)
    area = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1])
    return float(w * h / (area - w * h))


@pytest.mark.parametrize(("dataset", "step"), [("nyu", 1), ("icvl", 1), ("hands2017", 1), ("nyu", 2),
                                             ("hands2017", 2)])
def test_hand_centre_lies_on_the_hand(dataset, step):
    """Also on every 2nd pixel (what the Predictor searches on a 640x480 frame: ``detection_step``)."""
    spec = get_spec(dataset)
    errors = []
    for i in range(FRAMES):
        frame = synth_frame(preset(dataset), SEED, "test", i)
        found = auto_center(frame.depth, spec, step=step)
        errors.append(np.linalg.norm(uvd_to_xyz(found, spec.intrinsics) - uvd_to_xyz(frame.center, spec.intrinsics)))
    errors = np.array(errors)
    assert np.median(errors) < 15.0, errors.round(1)
    assert np.sum(errors > 50.0) <= 1, errors.round(1)


@pytest.mark.parametrize("dataset", ["itop-side", "itop-top", "k2hpd"])
def test_person_box_leaves_out_floor_and_walls(dataset):
    spec = get_spec(dataset)
    ious = np.array([_iou(auto_box(f.depth, spec, margin=0), f.box)
                     for f in (synth_frame(preset(dataset), SEED, "test", i) for i in range(FRAMES))])
    assert np.median(ious) > 0.9, ious.round(3)
    assert ious.min() > 0.8, ious.round(3)


def test_detection_step_keeps_240_pixels_on_the_shorter_side():
    assert [detection_step(s) for s in ((480, 640), (240, 320), (479, 640), (960, 1280), (120, 160))] == [2, 1, 1, 4, 1]
