"""Crops of spec §5: the hand cube crop, the body box crop, and the crop <-> image mapping.

A crop is an axis-aligned image box ``(x0, y0, x1, y1)`` mapped linearly onto an S×S square:

    u' = (u - x0) * S / (x1 - x0),   v' = (v - y0) * S / (y1 - y0)

with pixel indices as coordinates (pixel j of the crop is the point j, no half-pixel shift), the
convention of the authors' label mapping. The depth target is ``T_d = mu * (Z - theta)``:
hands ``mu = 1`` and ``theta`` the centre depth (mm); bodies ``mu = spec.depth_scale`` (50) and
``theta = 0`` (Z in metres); 2D datasets (K2HPD) have no depth column.

Two preprocessing modes:

* ``"a2j"`` (default): one ``cv2.warpAffine`` maps the *unclipped* box onto S×S, so the crop keeps
  its metric aspect ratio near the image border (outside the frame reads as "no measurement").
  Interpolation is **nearest**: linear interpolation blends a hand pixel with the background or
  with a hole (0) into "flying" depths that lie inside the cube and look like surface; nearest
  also keeps the input statistics of the authors' checkpoints, which were trained on nearest crops.
  Sampling rounds to the nearest source pixel, so the image and the labels agree exactly.
* ``"authors"``: the authors' test code, step by step (their ``dataPreprocess``): box clipped to
  ``[0, W-1] x [0, H-1]``, integer slice ``img[int(y0):int(y1), int(x0):int(x1)]``,
  ``cv2.resize(..., INTER_NEAREST)`` (which floors), values ``>= theta + cube_depth`` or
  ``<= theta - cube_depth`` set to ``theta``, ``theta`` subtracted, ``(x - mean) / std``, all in
  float32 as their NumPy 1.x code computed it. The labels use the float box, not the integer
  slice (their quirk: image and labels disagree by up to a pixel). Their evaluation maps hand
  predictions back with the clipped box but body predictions with the *unclipped* box, so in this
  mode a hand ``CropInfo`` holds the clipped box and a body ``CropInfo`` the box as given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from a2j.camera import Intrinsics
from a2j.data.specs import DatasetSpec

__all__ = [
    "CropInfo",
    "Mode",
    "compute_crop",
    "crop_for",
    "prepare_input",
    "crop_matrix",
    "warp_depth",
    "normalize_crop",
    "crop_depth",
]

Mode = Literal["a2j", "authors"]
_MODES = ("a2j", "authors")


@dataclass(frozen=True)
class CropInfo:
    """The image box that maps onto the S×S crop, plus the depth-target offset and scale.

    ``to_array()`` gives the (6,) row ``[x0, y0, x1, y1, center_depth, depth_scale]`` used for
    batches; ``size`` travels separately (it is fixed per dataset).
    """

    x0: float
    y0: float
    x1: float
    y1: float
    size: int                 # S, side of the square crop
    center_depth: float = 0.0  # theta: hands the centre depth (depth units), bodies 0
    depth_scale: float = 1.0   # mu: hands 1, bodies spec.depth_scale

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    def to_array(self) -> np.ndarray:
        """(6,) float64 ``[x0, y0, x1, y1, center_depth, depth_scale]``."""
        return np.array([self.x0, self.y0, self.x1, self.y1, self.center_depth, self.depth_scale], np.float64)


def _check_mode(mode: str) -> None:
    if mode not in _MODES:
        raise ValueError(f"unknown preprocessing mode {mode!r}; expected one of {_MODES}")


def _hand_box(center: np.ndarray, spec: DatasetSpec, intr: Intrinsics, mode: str) -> tuple[float, ...]:
    """Cube corners (x -/+ c, y +/- c) at the centre depth, projected; min/max per axis (fy sign)."""
    # The authors computed this in float32 (their centre arrays were cast to float32).
    dt = np.float32 if mode == "authors" else np.float64
    u, v, d = (dt(c) for c in center)
    fx, fy, cx, cy = intr.fx, intr.fy, intr.cx, intr.cy
    c = spec.cube_xy
    x = (u - dt(cx)) * d / dt(fx)
    y = (v - dt(cy)) * d / dt(fy)
    corners_u = [(x - dt(c)) * dt(fx) / d + dt(cx), (x + dt(c)) * dt(fx) / d + dt(cx)]
    corners_v = [(y + dt(c)) * dt(fy) / d + dt(cy), (y - dt(c)) * dt(fy) / d + dt(cy)]
    return float(min(corners_u)), float(min(corners_v)), float(max(corners_u)), float(max(corners_v))


def compute_crop(
    spec: DatasetSpec,
    *,
    center: np.ndarray | None = None,
    box: np.ndarray | None = None,
    intrinsics: Intrinsics | None = None,
    mode: Mode = "a2j",
    image_size: tuple[int, int] | None = None,
    clip: bool = True,
) -> CropInfo:
    """The crop of one frame from its localisation prior.

    Hands need ``center`` (3,) as (u, v, d) and intrinsics (default ``spec.intrinsics``); bodies
    need ``box`` (4,) as (x0, y0, x1, y1). ``image_size`` (W, H) defaults to ``spec.image_size``;
    it is used by the authors' clipping and to refuse a box that lies wholly outside the image.
    ``clip=False`` keeps the authors' hand box unclipped: their training code jitters the projected
    corners first and clips afterwards (``a2j.data.augment``).
    """
    _check_mode(mode)
    size = spec.input_size
    W, H = image_size if image_size is not None else spec.image_size
    if spec.kind == "hand":
        if center is None:
            raise ValueError(f"{spec.name}: a hand crop needs a centre prior (u, v, d)")
        c = np.asarray(center, dtype=np.float64).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)) or c[2] <= 0:
            raise ValueError(f"{spec.name}: centre prior must be finite (u, v, d) with d > 0, got {c.tolist()}")
        intr = intrinsics or spec.intrinsics
        if intr is None or spec.cube_xy is None:
            raise ValueError(f"{spec.name}: a hand crop needs intrinsics and spec.cube_xy")
        x0, y0, x1, y1 = _hand_box(c, spec, intr, mode)
        if mode == "authors" and clip:
            # Their max(lefttop, 0) / min(rightbottom, W - 1), kept as floats for the labels.
            x0, y0, x1, y1 = max(x0, 0.0), max(y0, 0.0), min(x1, W - 1.0), min(y1, H - 1.0)
        crop = CropInfo(x0, y0, x1, y1, size, float(np.float32(c[2]) if mode == "authors" else c[2]), 1.0)
    else:
        if box is None:
            raise ValueError(f"{spec.name}: a body crop needs a box prior (x0, y0, x1, y1)")
        b = np.asarray(box, dtype=np.float64).reshape(-1)
        if b.shape != (4,) or not np.all(np.isfinite(b)):
            raise ValueError(f"{spec.name}: box prior must be 4 finite numbers (x0, y0, x1, y1), got {b.tolist()}")
        crop = CropInfo(float(b[0]), float(b[1]), float(b[2]), float(b[3]), size, 0.0, float(spec.depth_scale))
    if not (crop.width > 0 and crop.height > 0):
        raise ValueError(f"{spec.name}: empty crop box {crop.to_array()[:4].tolist()} (prior outside the image?)")
    if crop.x1 <= 0 or crop.y1 <= 0 or crop.x0 >= W or crop.y0 >= H:
        # Such a crop would show nothing of the frame: refuse it rather than feed the network a blank.
        raise ValueError(f"{spec.name}: crop box {[round(float(v), 2) for v in crop.to_array()[:4]]} lies outside the "
                         f"{W}x{H} image: unusable prior")
    return crop


def crop_for(spec: DatasetSpec, prior: np.ndarray, image_size: tuple[int, int], *,
             intrinsics: Intrinsics | None = None, mode: Mode = "a2j", clip: bool = True) -> CropInfo:
    """The crop of a frame of ``image_size`` (W, H) from its prior: a centre (3,) for hands, a box (4,)
    for bodies (``compute_crop`` with the argument the spec's kind takes)."""
    hand = spec.kind == "hand"
    return compute_crop(spec, center=prior if hand else None, box=None if hand else prior, intrinsics=intrinsics,
                        mode=mode, image_size=image_size, clip=clip)


def prepare_input(depth: np.ndarray, spec: DatasetSpec, prior: np.ndarray, *, intrinsics: Intrinsics | None = None,
                  mode: Mode = "a2j") -> tuple[np.ndarray, CropInfo]:
    """The one way from a depth frame (H, W) and its prior to the network's input, shared by ``a2j
    test`` (``A2JDataset`` without augmentation) and ``a2j predict`` (``Predictor.prepare``):
    returns the normalised crop (S, S) float32 and its ``CropInfo`` (float64 fields)."""
    crop = crop_for(spec, prior, (depth.shape[1], depth.shape[0]), intrinsics=intrinsics, mode=mode)
    return crop_depth(depth, crop, spec, mode=mode), crop


def crop_matrix(crop: CropInfo) -> np.ndarray:
    """(2, 3) float64 affine taking image pixels (u, v, 1) to crop pixels."""
    sx, sy = crop.size / crop.width, crop.size / crop.height
    return np.array([[sx, 0.0, -crop.x0 * sx], [0.0, sy, -crop.y0 * sy]], np.float64)


def warp_depth(depth: np.ndarray, matrix: np.ndarray, size: int) -> np.ndarray:
    """(H, W) depth -> (S, S) float32 through the affine ``matrix`` (2, 3); outside the frame reads 0."""
    src = depth if depth.dtype == np.float32 else depth.astype(np.float32)
    return cv2.warpAffine(src, matrix, (size, size), flags=cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


def normalize_crop(
    raw: np.ndarray,
    crop: CropInfo,
    spec: DatasetSpec,
    *,
    depth_factor: float = 1.0,
    normalize: bool = True,
) -> np.ndarray:
    """Raw (S, S) float32 crop depth -> network input, computed in place (``raw`` is returned).

    Hands: values with ``|Z - theta| >= cube_depth`` (holes included) become ``theta``; then
    ``(Z - theta) * depth_factor``. Bodies: ``Z * depth_factor``. Then ``(x - mean) / std`` when
    ``normalize``. ``depth_factor`` is the augmentation's depth scaling (1 without).
    """
    x = raw
    if spec.kind == "hand":
        x -= np.float32(crop.center_depth)
        # |x| >= cube -> 0 as two in-place thresholds (SIMD; a boolean-mask assignment is 4x slower).
        cube = np.float32(spec.cube_depth)
        cv2.threshold(x, float(np.nextafter(cube, np.float32(0))), 0.0, cv2.THRESH_TOZERO_INV, dst=x)
        cv2.threshold(x, -float(cube), 0.0, cv2.THRESH_TOZERO, dst=x)
    if depth_factor != 1.0:
        x *= np.float32(depth_factor)
    if normalize:
        x -= np.float32(spec.mean)
        x *= np.float32(1.0 / spec.std)
    return x


def _crop_authors(depth: np.ndarray, crop: CropInfo, spec: DatasetSpec, normalize: bool) -> np.ndarray:
    """The authors' test-time crop, reproduced operation by operation (float32)."""
    H, W = depth.shape
    # Hand boxes are already clipped; body boxes are clipped here, as in their dataPreprocess.
    x0, y0 = max(crop.x0, 0), max(crop.y0, 0)
    x1, y1 = min(crop.x1, W - 1), min(crop.y1, H - 1)
    patch = depth[int(y0):int(y1), int(x0):int(x1)]
    if patch.size == 0:
        raise ValueError(f"{spec.name}: authors' crop of box {[x0, y0, x1, y1]} is empty in a {W}x{H} frame")
    S = crop.size
    img = np.asarray(cv2.resize(patch, (S, S), interpolation=cv2.INTER_NEAREST), dtype=np.float32)
    if spec.kind == "hand":
        c = np.float32(crop.center_depth)
        img[img >= c + np.float32(spec.cube_depth)] = c
        img[img <= c - np.float32(spec.cube_depth)] = c
        img = img - c
    if normalize:
        img = (img - np.float32(spec.mean)) / np.float32(spec.std)
    return img


def crop_depth(
    depth: np.ndarray, crop: CropInfo, spec: DatasetSpec, mode: Mode = "a2j", normalize: bool = True
) -> np.ndarray:
    """(H, W) depth in ``spec.depth_unit`` -> (S, S) float32 network input.

    With ``normalize=False`` the result is the clamped, centre-subtracted depth (hands) or the raw
    depth (bodies), in depth units: what ``a2j data stats`` averages.
    """
    _check_mode(mode)
    if depth.ndim != 2:
        raise ValueError(f"{spec.name}: depth must be an (H, W) array, got shape {depth.shape}")
    if mode == "authors":
        return _crop_authors(depth, crop, spec, normalize)
    return normalize_crop(warp_depth(depth, crop_matrix(crop), crop.size), crop, spec, normalize=normalize)
