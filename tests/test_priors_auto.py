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
