"""Overlay drawing: colour mapping order and where joints and anchors land in the image."""

from __future__ import annotations

import numpy as np

from a2j.inference.draw import colorize_depth, draw_overlay


def test_near_is_brighter_and_missing_is_black():
    depth = np.array([[0.0, 500.0, 700.0]], dtype=np.float32)
    image = colorize_depth(depth, (500.0, 700.0))
    brightness = image.astype(int).sum(axis=-1)[0]
    assert brightness[0] == 0 and brightness[1] > brightness[2] > 0


def test_colours_follow_matplotlibs_bone_map_within_one_level():
    """The table lookup against the colormap evaluated per pixel in float64 (the independent truth)."""
    from matplotlib import colormaps

    rng = np.random.default_rng(0)
    depth = rng.uniform(400.0, 900.0, (60, 80)).astype(np.float32)
    image = colorize_depth(depth, (450.0, 850.0)).astype(int)
    level = np.clip((850.0 - depth.astype(np.float64)) / 400.0, 0.0, 1.0)
    expected = colormaps["bone"](0.15 + 0.7 * level)[..., :3][..., ::-1] * 255
    # matplotlib's map is itself a 256-entry table (a channel moves up to 1.4 a step): one step of it
    # and one of ours apart at most
    assert np.abs(image - expected).max() <= 3
    # the default range: the 1st-99th percentile of the valid pixels, from a sample on large frames
    big = rng.uniform(400.0, 900.0, (480, 640)).astype(np.float32)
    near, far = np.percentile(big, [1, 99])
    level = np.clip((far - big.astype(np.float64)) / (far - near), 0.0, 1.0)
    expected = colormaps["bone"](0.15 + 0.7 * level)[..., :3][..., ::-1] * 255
    assert np.abs(colorize_depth(big).astype(int) - expected).max() <= 4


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


def test_anchor_panel_marks_joint_anchors_and_grid_like_the_paper():
    # Fig. 1 / Fig. 5 conventions: grey anchor grid, red informative anchors, yellow square joint.
    depth = np.full((100, 200), 500.0, dtype=np.float32)  # a flat object: the depth colour is uniform
    image = draw_overlay(depth, np.array([[70.0, 30.0], [90.0, 50.0]]), ((0, 1),), anchors_uv=np.array([[90.0, 30.0]]),
                         anchor_weights=np.array([0.5]), highlight=0, grid_uv=np.array([[64.0, 52.0]]),
                         faint_skeleton=True, region=(60, 20, 100, 60), out_size=400)

    def at(u, v):  # output pixel of image point (u, v) at scale 10
        return image[int(round((v + 0.5 - 20) * 10 - 0.5)), int(round((u + 0.5 - 60) * 10 - 0.5))].astype(int)

    b, g, r = at(70, 30)
    assert (b, g, r) == (0, 255, 255)                        # the joint: a yellow square (BGR)
    b, g, r = at(90, 30)
    assert r > 150 and r > g + 80 and r > b + 80             # its informative anchor: red
    assert tuple(at(64, 52)) == (120, 120, 120)              # an anchor of the grid: grey
    background = tuple(at(80, 58))
    assert background != (120, 120, 120) and sum(background) > 0  # the depth colour elsewhere


def test_label_band_stays_readable_on_bright_depth():
    image = draw_overlay(np.full((50, 50), 500.0, np.float32), np.zeros((0, 2)), (), depth_range=(500.0, 900.0),
                         label=["first line", "second line"], out_size=400)
    band = image[8:24, 6:60].reshape(-1, 3).astype(int)
    # dark band behind white text, whatever the depth colour (here the nearest, brightest one)
    assert (band.sum(axis=1) < 120).mean() > 0.5 and (band.min(axis=1) > 200).any()
    assert (image[29:45, 6:60].reshape(-1, 3).sum(axis=1) < 120).mean() > 0.5  # the second line's band


def test_overlay_pngs_have_no_row_filter_and_decode_to_the_picture(tmp_path) -> None:
    """Overlays are written without PNG row filters (every scanline's filter byte 0, read from the
    file's own IDAT stream), losslessly."""
    import struct
    import zlib

    import cv2

    from a2j.inference.outputs import write_overlay

    rng = np.random.default_rng(0)
    image = np.zeros((60, 80, 3), np.uint8)
    image[10:50, 20:70] = (40, 200, 90)
    image[rng.random((60, 80)) < 0.05] = (255, 255, 255)
    path = write_overlay(tmp_path / "o.png", image)
    data = path.read_bytes()
    assert np.array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), image)
    at, idat = 8, b""
    while at < len(data):
        (length,) = struct.unpack(">I", data[at:at + 4])
        if data[at + 4:at + 8] == b"IDAT":
            idat += data[at + 8:at + 8 + length]
        at += 12 + length
    raw = zlib.decompress(idat)
    row = 1 + 80 * 3
    assert len(raw) == 60 * row and set(raw[::row]) == {0}
