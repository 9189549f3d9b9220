"""Automatic priors on synthetic depth maps of known geometry, and `prior_for`'s refusals."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.data.priors import NoPriorError, auto_box, auto_center, prior_for
from a2j.data.specs import get_spec
from a2j.data.types import Sample

NYU = get_spec("nyu")
ITOP = get_spec("itop-side")


def _disc_scene() -> np.ndarray:
    """NYU-sized frame: a wall at 1500 mm and a flat disc (radius 40 px, centre u=300, v=200) at 600 mm."""
    v, u = np.indices((480, 640))
    depth = np.full((480, 640), 1500, np.float32)
    depth[(u - 300) ** 2 + (v - 200) ** 2 <= 40 ** 2] = 600
    return depth


def test_disc_centre_is_found_exactly():
    np.testing.assert_allclose(auto_center(_disc_scene(), NYU), [300, 200, 600], atol=1e-9)


def test_speckle_and_farther_object_are_ignored():
    depth = _disc_scene()
    v, u = np.indices(depth.shape)
    depth[(u - 520) ** 2 + (v - 100) ** 2 <= 30 ** 2] = 1000  # a second, farther object
    depth[10, 10] = 300                                       # one flying pixel, nearer than all
    depth[(u - 300) ** 2 + (v - 200) ** 2 <= 3] = 0           # a symmetric hole in the hand
    np.testing.assert_allclose(auto_center(depth, NYU), [300, 200, 600], atol=1e-9)


def test_sloped_object_depth_is_its_mean():
    depth = _disc_scene()
    v, u = np.indices(depth.shape)
    disc = (u - 300) ** 2 + (v - 200) ** 2 <= 40 ** 2
    depth[disc] = (600 + (u - 300) * 0.5)[disc]  # tilted plane, symmetric about the centre column
    np.testing.assert_allclose(auto_center(depth, NYU), [300, 200, 600], atol=1e-4)


def test_table_nearer_than_the_hand_is_set_aside():
    # a table plane rising from the frame's bottom edge (350 mm there) to meet the wall (1500 mm) at
    # row 296, nearer than the disc: the nearest object would be the table, but it is background
    depth = _disc_scene()
    v = np.arange(480, dtype=np.float64)[:, None]
    table = np.where(v > 240, 350.0 * (479 - 240) / np.maximum(v - 240, 1e-9), np.inf)
    depth = np.minimum(depth, table).astype(np.float32)
    assert depth[479, 0] == pytest.approx(350.0) and depth[300:].max() < 1500
    np.testing.assert_allclose(auto_center(depth, NYU), [300, 200, 600], atol=1e-9)


def test_floor_under_the_person_is_not_foreground():
    # ITOP side view: a floor whose depth rises from 2 m at the bottom row to 4 m (the wall) at row 180,
    # and a person-sized block at 2.5 m standing on it (feet on row 219, where the floor is 2.5 m)
    v = np.arange(240, dtype=np.float64)[:, None]
    horizon = 180 - 4.0 * (239 - 180) / (4.0 - 2.0) / 2.0  # 1/depth linear in v through both rows
    floor = np.where(v > horizon, 2.0 * (239 - horizon) / np.maximum(v - horizon, 1e-9), np.inf)
    depth = np.minimum(np.full((240, 320), 4.0), floor)
    assert depth[239, 0] == pytest.approx(2.0) and depth[180, 0] == pytest.approx(4.0)
    feet = int(np.argmin(np.abs(depth[:, 0] - 2.5)))
    depth[40:feet + 1, 100:180] = 2.5
    depth = depth.astype(np.float32)
    box = auto_box(depth, ITOP, margin=0)
    # the floor is dropped; only the block's lowest rows, on the floor within the 3 % plane tolerance, go too
    np.testing.assert_array_equal(box[:3], [100, 40, 180])
    assert feet + 1 - 6 <= box[3] <= feet + 1


def test_body_box_is_the_foreground_extent():
    depth = np.full((240, 320), 4.0, np.float32)
    depth[40:220, 100:180] = 2.5  # a person-sized block in front of a wall
    depth[0:5, 0:5] = 0           # holes are not foreground
    np.testing.assert_array_equal(auto_box(depth, ITOP, margin=0), [100, 40, 180, 220])
    np.testing.assert_array_equal(auto_box(depth, ITOP), [85, 25, 195, 235])  # spec margin 15 px


def test_empty_frames_raise_no_prior():
    with pytest.raises(NoPriorError, match="f7: no valid depth pixel"):
        auto_center(np.zeros((480, 640), np.float32), NYU, name="f7")
    with pytest.raises(NoPriorError, match="no valid depth pixel"):
        auto_box(np.zeros((240, 320), np.float32), ITOP)


def test_prior_for_uses_given_prior_or_finds_one():
    depth = _disc_scene()
    given = Sample("a", NYU, lambda: depth, intrinsics=NYU.intrinsics, center=np.array([1.0, 2.0, 700.0]))
    np.testing.assert_array_equal(prior_for(given), [1, 2, 700])
    found = Sample("b", NYU, lambda: depth, intrinsics=NYU.intrinsics)
    np.testing.assert_allclose(prior_for(found), [300, 200, 600], atol=1e-9)
    bad = Sample("c", NYU, lambda: depth, intrinsics=NYU.intrinsics, center=np.array([1.0, 2.0, 0.0]))
    with pytest.raises(NoPriorError, match=r"c: unusable centre \(u, v, d\) prior"):
        prior_for(bad)
    empty_box = Sample("d", ITOP, lambda: depth, box=np.array([10.0, 10.0, 10.0, 50.0]))
    with pytest.raises(NoPriorError, match=r"d: unusable box"):
        prior_for(empty_box)
