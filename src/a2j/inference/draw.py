"""Overlays: the skeleton over a colour-mapped depth map, and a joint's informative anchors
drawn as in the paper's Fig. 1 / Fig. 5: the anchor grid as grey dots, the informative anchors
(weight > 0.02) as red dots sized and shaded by weight, the joint they serve as a yellow square."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import cv2
import numpy as np
from matplotlib import colormaps

__all__ = ["colorize_depth", "draw_overlay", "OVERLAY_PNG_COMPRESSION", "OVERLAY_PNG_FILTERED"]

# zlib level of overlay PNGs: on a 640x480 overlay level 1 encodes in about two thirds of level 3's
# time (OpenCV's default) for a file 14 % larger; and no row filter: an overlay's flat colours
# encode 3x faster without one, into a smaller file (docs/benchmarks.md, "Outputs")
OVERLAY_PNG_COMPRESSION = 1
OVERLAY_PNG_FILTERED = False

_FAR = 1 << 20  # output pixels; far beyond any image, well inside int32 after OpenCV's sub-pixel shift


def colorize_depth(depth: np.ndarray, depth_range: tuple[float, float] | None = None) -> np.ndarray:
    """(H, W) depth -> (H, W, 3) uint8 BGR; near is bright, missing (0) is black.

    ``depth_range`` (near, far) defaults to the 1st-99th percentile of the valid pixels (of every
    ``step``-th one on large frames: a display range, not a measurement).
    """
    depth = np.asarray(depth, dtype=np.float32)
    valid = depth > 0
    if not valid.any():
        return np.zeros((*depth.shape, 3), dtype=np.uint8)
    if depth_range is None:
        values = depth[valid]
        step = max(1, len(values) // _RANGE_SAMPLES)
        depth_range = tuple(np.percentile(values[::step], [1, 99]))
    near, far = depth_range
    far = max(far, near + 1e-6)
    # Invert so that the object in front is bright, as depth figures usually show it; 256 levels
    # through a table are what a uint8 image holds anyway, at a fraction of the colormap's cost. One
    # OpenCV pass scales, rounds and saturates to uint8 (NumPy's clip-round-cast took three).
    scale = 255.0 / (far - near)
    level = cv2.addWeighted(depth, -scale, depth, 0.0, far * scale, dtype=cv2.CV_8U)
    image = cv2.applyColorMap(level, _depth_lut())
    return cv2.bitwise_and(image, image, mask=valid.view(np.uint8))


_RANGE_SAMPLES = 65536


@functools.cache
def _depth_lut() -> np.ndarray:
    """(256, 1, 3) uint8 BGR, OpenCV's user colormap: matplotlib's "bone" from 0.15 to 0.85 (stop
    short of white: dots stay visible on the object)."""
    rgb = colormaps["bone"](0.15 + 0.7 * np.linspace(0.0, 1.0, 256))[:, :3]
    return np.ascontiguousarray((rgb[:, ::-1] * 255).astype(np.uint8).reshape(256, 1, 3))


def draw_overlay(
    depth: np.ndarray,
    joints_uv: np.ndarray,
    skeleton: Sequence[tuple[int, int]],
    *,
    anchors_uv: np.ndarray | None = None,
    anchor_weights: np.ndarray | None = None,
    highlight: int | None = None,
    grid_uv: np.ndarray | None = None,
    faint_skeleton: bool = False,
    crop_box: Sequence[float] | None = None,
    depth_range: tuple[float, float] | None = None,
    region: Sequence[float] | None = None,
    out_size: int | None = None,
    label: str | Sequence[str] | None = None,
    more_hands: Sequence[np.ndarray] = (),
    colored: np.ndarray | None = None,
) -> np.ndarray:
    """Draw one frame's result; returns an (H', W', 3) uint8 BGR image.

    ``joints_uv`` (K, >=2) image pixels (u column, v row); ``skeleton`` edges (i, j);
    ``anchors_uv`` (M, 2) image pixels with ``anchor_weights`` (M,) in (0, 1]: the informative
    anchors, red dots whose size and shade grow with the weight (the paper's red dots);
    ``grid_uv`` (A, 2): every anchor, small grey dots (the paper's anchor grid); ``highlight``:
    the joint those anchors serve, a yellow square; ``faint_skeleton`` draws the skeleton
    half-transparent so the anchors stay readable; ``crop_box`` (x0, y0, x1, y1).
    ``region`` (x0, y0, x1, y1) is the part of the frame to show (default: all of it), scaled so
    that its long side is ``out_size`` pixels (default: the frame at an integer scale >= 640 px).
    ``label``: one line or several, written top-left on a dark band. ``more_hands``: the joints (K, >=2)
    of the frame's other hands, drawn in cyan. ``colored``: the frame already coloured by
    :func:`colorize_depth` with this ``depth_range`` (H, W, 3), when several panels show one frame.
    """
    h, w = depth.shape
    rx0, ry0, rx1, ry1 = (0.0, 0.0, float(w), float(h)) if region is None else (float(v) for v in region)
    extent = max(rx1 - rx0, ry1 - ry0, 1e-6)
    s = out_size / extent if out_size else float(max(1, int(np.ceil(640 / max(h, w)))))
    out_w, out_h = int(round((rx1 - rx0) * s)), int(round((ry1 - ry0) * s))
    # image pixel centre u lands on output pixel (u + 0.5 - x0)·s - 0.5
    matrix = np.array([[s, 0.0, (0.5 - rx0) * s - 0.5], [0.0, s, (0.5 - ry0) * s - 0.5]])
    colored = colorize_depth(depth, depth_range) if colored is None else colored
    image = cv2.warpAffine(colored, matrix, (out_w, out_h), flags=cv2.INTER_NEAREST)
    unit = max(1, int(round(max(out_w, out_h) / 400)))  # line widths and dot sizes follow the image size

    def pts(uv: np.ndarray) -> list[tuple[int, int]]:
        """(N, >=2) image px -> N output points; finite but huge joints (an implausible pose) are
        clipped: OpenCV needs int32 points. One array operation for all of them."""
        uv = np.asarray(uv, np.float64).reshape(-1, np.shape(uv)[-1])[:, :2]
        out = np.rint(np.clip((uv + 0.5 - (rx0, ry0)) * s - 0.5, -_FAR, _FAR)).astype(np.int64)
        return [(int(x), int(y)) for x, y in out]

    def pt(uv) -> tuple[int, int]:
        return pts(np.asarray(uv, np.float64)[None])[0]

    if crop_box is not None:
        x0, y0, x1, y1 = crop_box
        cv2.rectangle(image, pt((x0, y0)), pt((x1, y1)), (0, 200, 255), 1, cv2.LINE_AA)
    if grid_uv is not None and len(grid_uv):
        _grid_dots(image, (np.asarray(grid_uv, np.float64) + 0.5 - (rx0, ry0)) * s - 0.5, unit)
    joints_uv = np.asarray(joints_uv, dtype=np.float64)
    k = len(joints_uv)
    layer = image.copy() if faint_skeleton else image
    palette = colormaps["tab20"](np.arange(max(k, 1)) % 20)[:, :3][:, ::-1] * 255
    at = pts(joints_uv) if k else []
    for a, b in skeleton:
        if a < k and b < k:
            cv2.line(layer, at[a], at[b], (60, 220, 60), unit, cv2.LINE_AA)
    for j in range(k):
        cv2.circle(layer, at[j], 2 + unit, tuple(float(c) for c in palette[j]), -1, cv2.LINE_AA)
    for other in more_hands:
        there = pts(other) if len(other) else []
        for a, b in skeleton:
            if a < len(there) and b < len(there):
                cv2.line(layer, there[a], there[b], (230, 200, 40), unit, cv2.LINE_AA)
        for point in there:
            cv2.circle(layer, point, 1 + unit, (255, 230, 80), -1, cv2.LINE_AA)
    if faint_skeleton:
        cv2.addWeighted(layer, 0.4, image, 0.6, 0.0, dst=image)
    if anchors_uv is not None and anchor_weights is not None and len(anchor_weights):
        weights = np.asarray(anchor_weights, dtype=np.float64)
        rel = weights / weights.max()
        colours = colormaps["Reds"](0.4 + 0.4 * rel)[:, :3][:, ::-1] * 255  # salmon to strong red, never dark
        where = pts(anchors_uv)
        for i in np.argsort(weights):  # heaviest anchors last so they stay on top
            radius = max(2, int(round(unit * (2.0 + 5.0 * np.sqrt(rel[i])))))
            cv2.circle(image, where[i], radius, tuple(float(c) for c in colours[i]), -1, cv2.LINE_AA)
            cv2.circle(image, where[i], radius, (0, 0, 0), 1, cv2.LINE_AA)
    if highlight is not None and 0 <= highlight < k:
        u, v = pt(joints_uv[highlight])
        half = 4 + 2 * unit
        cv2.rectangle(image, (u - half, v - half), (u + half, v + half), (0, 255, 255), -1)
        cv2.rectangle(image, (u - half, v - half), (u + half, v + half), (0, 0, 0), max(1, unit // 2))
    for row, text in enumerate([label] if isinstance(label, str) else list(label or [])):
        _text(image, text, row)
    return image


def _grid_dots(image: np.ndarray, points: np.ndarray, unit: int) -> None:
    """Grey dots at ``points`` (A, 2) output pixels, vectorised (thousands of anchors)."""
    h, w = image.shape[:2]
    centre = np.round(points).astype(np.int64)
    r = max(1, unit // 2)  # 3x3 dots at least: single pixels vanish in the depth texture
    for dv in range(-r, r + 1):
        for du in range(-r, r + 1):
            u, v = centre[:, 0] + du, centre[:, 1] + dv
            ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
            image[v[ok], u[ok]] = (120, 120, 120)


def _text(image: np.ndarray, text: str, row: int) -> None:
    """White text on a dark band at line ``row`` of the top-left corner: readable on any depth colour."""
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.5
    (tw, th), base = cv2.getTextSize(text, font, scale, 1)
    y = 6 + row * (th + base + 6)
    cv2.rectangle(image, (4, y), (12 + tw, y + th + base + 4), (30, 30, 30), -1)
    cv2.putText(image, text, (8, y + th + 2), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
