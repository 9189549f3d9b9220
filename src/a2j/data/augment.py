"""Training augmentation of spec §4: crop jitter, rotation, scaling, depth noise, random erasing.

One augmentation is two steps: ``sample_params(cfg, rng, S) -> AugmentParams`` draws every random
number of one sample (the *draws record*), ``apply_params(depth, joints, crop, spec, cfg, params)``
applies a given record and draws nothing. A test (or a re-run) can therefore feed chosen draws, and
the draws of a sample depend only on the generator handed to ``sample_params``.

Draw order per sample (the authors' order, spec §4.1): the four box-edge offsets (x0, y0, x1, y1),
the rotation angle, the scale, then the paper's Gaussian depth noise (a coin and a seed), then
random erasing (a coin, up to 100 rectangle attempts, the top-left corner, the h×w N(0, 1) patch).
With ``integer_draws`` the offsets and the angle are integers ``randint(-r, r)`` (−r … r−1) as in
the authors' code, and the scale is ``rand() · (hi − lo) + lo``. The authors' NYU code also draws a
crop-sized Gaussian depth-noise array between the offsets and the angle, which it never uses; a2j
does not draw it (each sample has its own generator, so skipping it changes no other draw).

In the default ``"a2j"`` mode the jittered crop, the resize to S×S, the in-plane rotation and the
scaling are composed into **one** affine matrix from the full frame to the S×S input, applied by a
single ``cv2.warpAffine`` (nearest, see ``a2j.data.crop``); the joints go through the same matrix,
so image and labels cannot drift apart. Noise and erasing then run on the S×S crop only.
Pixels the rotation brings in from outside the frame read as "no measurement" (the hand's centre
depth after the clamp), pixels from outside the box but inside the frame show real depth.

The ``"authors"`` mode follows the authors' training code instead (spec §4.1/§4.2): jittered box
clipped to the frame, integer slice, nearest resize, clamp (hands), depth scaling, normalisation,
then a bilinear ``warpAffine`` rotation/scaling of the normalised crop with 0 outside, then random
erasing, which *adds* ``erase_noise · N(0, 1)`` to the patch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Annotated

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from a2j.data.crop import CropInfo, Mode, crop_depth, crop_matrix, normalize_crop, warp_depth
from a2j.data.specs import DatasetSpec

__all__ = [
    "AugmentConfig",
    "AugmentParams",
    "PRESETS",
    "get_preset",
    "sample_params",
    "apply_params",
    "augment_matrix",
    "augment_sample",
    "transform_joints",
]

Prob = Annotated[float, Field(ge=0.0, le=1.0)]
Positive = Annotated[float, Field(gt=0.0)]


class AugmentConfig(BaseModel):
    """What the training augmentation draws (the ``augment`` section of a training config).

    Angles in degrees, jitter in image pixels. ``noise_sigma`` is the standard deviation of the
    paper's Gaussian depth noise on measured pixels, in units of the dataset's normalisation std
    (``spec.std``): 0.05 is 1.4 mm on NYU. Defaults: the paper's hand recipe (spec §4).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)

    enabled: bool = True                                  # False: training frames are not augmented
    rotation: Annotated[float, Field(ge=0.0, le=180.0)] = 180.0   # angle ~ U[-rotation, rotation)
    scale: tuple[Positive, Positive] = (0.5, 1.5)         # s ~ U[lo, hi): crop zoom about its centre
    scale_depth: bool = True                              # also multiply depth (and its target) by s
    jitter: Annotated[float, Field(ge=0.0, le=1000.0)] = 5.0      # each box edge moved by up to ±jitter px
    integer_draws: bool = False                           # angle and offsets as randint(-r, r) (authors)
    noise: bool = True                                    # the paper's Gaussian depth noise
    noise_prob: Prob = 0.5
    noise_sigma: Annotated[float, Field(ge=0.0)] = 0.05   # in units of spec.std
    erase_prob: Prob = 0.0                                # random erasing on the S×S input (authors: 0.5)
    erase_area: tuple[Positive, Positive] = (0.02, 0.4)   # erased fraction of the crop, U[lo, hi)
    erase_min_aspect: Annotated[float, Field(gt=0.0, le=1.0)] = 0.3  # aspect ratio U[r, 1/r)
    erase_noise: Annotated[float, Field(ge=0.0)] = 1.0    # the patch gets += erase_noise · N(0, 1)
    name: str = Field(default="custom", exclude=True)     # label only, not part of the recipe

    @model_validator(mode="after")
    def _check(self) -> AugmentConfig:
        lo, hi = self.scale
        if lo > hi:
            raise ValueError(f"scale must be (lo, hi) with lo <= hi, got {self.scale}")
        a0, a1 = self.erase_area
        if not a0 <= a1 < 1:
            raise ValueError(f"erase_area must be (lo, hi) with lo <= hi < 1, got {self.erase_area}")
        if self.integer_draws and not (float(self.rotation).is_integer() and float(self.jitter).is_integer()):
            raise ValueError("integer_draws needs whole-number rotation and jitter, got "
                             f"rotation={self.rotation}, jitter={self.jitter}")
        return self

    def __eq__(self, other: object) -> bool:  # the label does not make two recipes different
        if not isinstance(other, AugmentConfig):
            return NotImplemented
        return self.model_dump() == other.model_dump()

    def __hash__(self) -> int:
        return hash(tuple(sorted(self.model_dump().items())))

    @classmethod
    def paper_hand(cls) -> AugmentConfig:
        """The paper's hand recipe: rotation U[-180, 180), scale U[0.5, 1.5) in-plane and depth,
        ±5 px jitter, Gaussian depth noise with probability 0.5; no erasing."""
        return cls(name="paper-hand")

    @classmethod
    def authors_nyu(cls) -> AugmentConfig:
        """The authors' released NYU training code (spec §4.1): integer jitter ±5 and rotation
        ±180, scale U[0.5, 1.5) on crop and depth, random erasing p 0.5 adding N(0, 1); their
        Gaussian depth noise is computed but never added, so it is off."""
        return cls(integer_draws=True, noise=False, erase_prob=0.5, erase_noise=1.0, name="authors-nyu")

    @classmethod
    def authors_itop(cls, view: str = "side") -> AugmentConfig:
        """The authors' ITOP training code (spec §4.2): integer rotation ±45° (side) / ±30° (top),
        in-plane scale U[0.8, 1.2) (depth not scaled), integer ±15 px jitter, random erasing
        p 0.5 adding 0.2 · N(0, 1), no depth noise."""
        if view not in ("side", "top"):
            raise ValueError(f"authors_itop: view must be 'side' or 'top', got {view!r}")
        return cls(rotation=45.0 if view == "side" else 30.0, scale=(0.8, 1.2), scale_depth=False, jitter=15.0,
                   integer_draws=True, noise=False, erase_prob=0.5, erase_noise=0.2, name=f"authors-itop-{view}")

    def with_(self, **changes: object) -> AugmentConfig:
        """A modified, validated copy, e.g. ``cfg.with_(noise=False)``."""
        values = {**self.model_dump(), "name": self.name, **changes}
        return type(self)(**values)


PRESETS: dict[str, AugmentConfig] = {
    c.name: c
    for c in (AugmentConfig.paper_hand(), AugmentConfig.authors_nyu(),
              AugmentConfig.authors_itop("side"), AugmentConfig.authors_itop("top"))
}
PRESETS["none"] = AugmentConfig(rotation=0.0, scale=(1.0, 1.0), jitter=0.0, noise=False, name="none")


def get_preset(name: str) -> AugmentConfig:
    try:
        return PRESETS[name.strip().lower().replace("_", "-")]
    except KeyError:
        raise ValueError(f"unknown augmentation preset {name!r}; known: {', '.join(PRESETS)}") from None


@dataclass(frozen=True)
class AugmentParams:
    """One sample's draws: everything ``apply_params`` needs, nothing random left."""

    angle: float = 0.0                                   # degrees, counter-clockwise on screen
    scale: float = 1.0
    depth_factor: float = 1.0                            # multiplies depth and the depth target
    jitter: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # added to x0, y0, x1, y1
    noise: bool = False                                  # add the paper's Gaussian depth noise
    noise_seed: int = 0                                  # seeds OpenCV's generator for that noise
    erase: tuple[int, int, int, int] | None = None       # top, left, height, width in crop pixels
    # (height, width) N(0, 1) values added (times cfg.erase_noise) to the erased patch; None: zeros
    erase_values: np.ndarray | None = field(default=None, compare=False)


def _sample_erase(cfg: AugmentConfig, rng: np.random.Generator, size: int
                  ) -> tuple[tuple[int, int, int, int] | None, np.ndarray | None]:
    # Random erasing (Zhong et al.) as the authors ran it: up to 100 tries for a rectangle that fits,
    # corner uniform over the positions where it fits, then its N(0, 1) patch.
    for _ in range(100):
        area = rng.uniform(*cfg.erase_area) * size * size
        aspect = rng.uniform(cfg.erase_min_aspect, 1.0 / cfg.erase_min_aspect)
        h, w = round(math.sqrt(area * aspect)), round(math.sqrt(area / aspect))
        if 0 < h < size and 0 < w < size:
            top, left = int(rng.integers(0, size - h + 1)), int(rng.integers(0, size - w + 1))
            return (top, left, h, w), rng.standard_normal((h, w))
    return None, None


def _symmetric(rng: np.random.Generator, r: float, n: int | None, integer: bool):
    if integer:
        return rng.integers(-int(r), int(r), size=n)  # randint(-r, r): -r ... r-1
    return rng.uniform(-r, r, size=n)


def sample_params(cfg: AugmentConfig, rng: np.random.Generator, size: int) -> AugmentParams:
    """Draw one sample's augmentation for an S×S crop, in the authors' order (module docstring)."""
    integer = cfg.integer_draws
    jitter = tuple(float(j) for j in _symmetric(rng, cfg.jitter, 4, integer)) if cfg.jitter > 0 else (0.0,) * 4
    angle = float(_symmetric(rng, cfg.rotation, None, integer)) if cfg.rotation > 0 else 0.0
    lo, hi = cfg.scale
    scale = float(rng.random() * (hi - lo) + lo) if hi > lo else float(lo)
    noise, seed = False, 0
    if cfg.noise and cfg.noise_sigma > 0 and cfg.noise_prob > 0:
        noise = bool(rng.random() < cfg.noise_prob)
        seed = int(rng.integers(2**31 - 1)) if noise else 0
    erase, values = None, None
    if cfg.erase_prob > 0 and rng.random() < cfg.erase_prob:
        erase, values = _sample_erase(cfg, rng, size)
    return AugmentParams(angle, scale, scale if cfg.scale_depth else 1.0, jitter, noise, seed, erase, values)


def _jittered(crop: CropInfo, params: AugmentParams) -> CropInfo:
    j = params.jitter
    return replace(crop, x0=crop.x0 + j[0], y0=crop.y0 + j[1], x1=crop.x1 + j[2], y1=crop.y1 + j[3])


def _rotation(size: int, params: AugmentParams) -> np.ndarray:
    """(2, 3) rotation + zoom about the crop centre, OpenCV's convention (as the authors)."""
    return cv2.getRotationMatrix2D((size / 2, size / 2), params.angle, params.scale)


def augment_matrix(crop: CropInfo, params: AugmentParams) -> np.ndarray:
    """(2, 3) float64 affine from full-frame pixels to augmented crop pixels (jitter ∘ resize ∘ rotate/scale)."""
    base = crop_matrix(_jittered(crop, params))
    rot = _rotation(crop.size, params)
    return np.concatenate([rot[:, :2] @ base[:, :2], rot[:, :2] @ base[:, 2:] + rot[:, 2:]], axis=1)


def transform_joints(uvd: np.ndarray, matrix: np.ndarray, crop: CropInfo, depth_factor: float = 1.0,
                     pivot: float = 0.0) -> np.ndarray:
    """Image joints (K, 3|2) -> augmented crop targets (K, 3|2): ``matrix`` on (u, v), depth target
    ``depth_factor * mu * (Z - theta)`` for hands; for bodies (theta = 0) the depth is scaled about
    the body's own depth ``pivot``: ``mu * (pivot + depth_factor * (Z - pivot))``."""
    uvd = np.asarray(uvd, dtype=np.float64)
    out = np.empty_like(uvd)
    out[:, :2] = uvd[:, :2] @ matrix[:, :2].T + matrix[:, 2]
    if uvd.shape[1] == 3:
        if pivot:
            out[:, 2] = (pivot + depth_factor * (uvd[:, 2] - pivot)) * crop.depth_scale
        else:
            out[:, 2] = (uvd[:, 2] - crop.center_depth) * (crop.depth_scale * depth_factor)
    return out


def body_pivot(raw: np.ndarray) -> float:
    """The depth a body's depth scaling keeps fixed: the median valid depth of its crop (S, S), so that
    the body grows in depth about itself, as in the image, instead of moving away from the camera."""
    valid = raw[raw > 0]
    return float(np.median(valid)) if valid.size else 0.0


def _scale_body_depth(raw: np.ndarray, pivot: float, factor: float) -> None:
    """In place: valid depths (> 0) become ``pivot + factor (Z - pivot)``; holes stay 0."""
    valid = raw > 0
    raw[valid] = np.float32(pivot) + np.float32(factor) * (raw[valid] - np.float32(pivot))


def _add_noise(x: np.ndarray, spec: DatasetSpec, cfg: AugmentConfig, seed: int) -> None:
    # Sensor-like noise on non-zero pixels only: in raw depth 0 is a hole, and after the authors'
    # clamp 0 is the background, so neither gains texture. OpenCV's generator is 4-5x faster than
    # NumPy's here; its seed is part of the draws, so the noise is a function of them.
    noise = np.empty_like(x)
    cv2.setRNGSeed(int(seed))
    cv2.randn(noise, 0.0, float(cfg.noise_sigma * spec.std))
    noise *= x != 0
    x += noise


def _erase(img: np.ndarray, params: AugmentParams, cfg: AugmentConfig) -> None:
    if params.erase is None:
        return
    t, left, h, w = params.erase
    values = params.erase_values
    if values is None or np.shape(values) != (h, w):
        raise ValueError(f"AugmentParams: erase={params.erase} needs erase_values of shape ({h}, {w}), "
                         f"got {None if values is None else np.shape(values)}")
    # float32 as the authors' tensors: N(0, 1) sample times the noise scale, added to the patch
    img[t:t + h, left:left + w] += np.asarray(values, np.float32) * np.float32(cfg.erase_noise)


def apply_params(
    depth: np.ndarray,
    joints_uvd: np.ndarray | None,
    crop: CropInfo,
    spec: DatasetSpec,
    cfg: AugmentConfig,
    params: AugmentParams,
    *,
    mode: Mode = "a2j",
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Crop and augment one frame with the given draws (nothing random here).

    ``depth`` (H, W) in depth units, ``joints_uvd`` (K, 3|2) image labels or None. Returns the
    normalised input (S, S) float32, the targets (K, 3|2) float64 (crop pixels + depth target),
    and the (2, 3) affine from image pixels to crop pixels used for the labels.
    """
    S = crop.size
    p = params
    pivot = 0.0
    body_scaling = spec.kind == "body" and p.depth_factor != 1.0
    if mode == "a2j":
        matrix = augment_matrix(crop, p)
        raw = warp_depth(depth, matrix, S)
        if p.noise:
            _add_noise(raw, spec, cfg, p.noise_seed)
        factor = p.depth_factor
        if body_scaling:  # about the body's own depth: image and depth then agree with perspective
            pivot = body_pivot(raw)
            _scale_body_depth(raw, pivot, p.depth_factor)
            factor = 1.0
        img = normalize_crop(raw, crop, spec, depth_factor=factor)
    elif mode == "authors":
        img, matrix, pivot = _augment_authors(depth, crop, spec, cfg, p)
    else:
        raise ValueError(f"unknown preprocessing mode {mode!r}; expected 'a2j' or 'authors'")
    _erase(img, p, cfg)
    target = None if joints_uvd is None else transform_joints(joints_uvd, matrix, crop, p.depth_factor, pivot)
    return img, target, matrix


def augment_sample(
    depth: np.ndarray,
    joints_uvd: np.ndarray | None,
    crop: CropInfo,
    spec: DatasetSpec,
    cfg: AugmentConfig,
    rng: np.random.Generator,
    *,
    mode: Mode = "a2j",
    params: AugmentParams | None = None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """``apply_params`` with ``params``, or with a fresh draw from ``rng`` when None."""
    p = params if params is not None else sample_params(cfg, rng, crop.size)
    return apply_params(depth, joints_uvd, crop, spec, cfg, p, mode=mode)


def _augment_authors(
    depth: np.ndarray, crop: CropInfo, spec: DatasetSpec, cfg: AugmentConfig, p: AugmentParams,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The authors' order: jitter, clip, integer crop, nearest resize, clamp, scale, normalise, rotate.

    ``crop`` should be the *unclipped* box (``compute_crop(..., clip=False)``): the authors added the
    offsets to the projected cube corners and clipped afterwards.
    """
    H, W = depth.shape
    j = _jittered(crop, p)
    box = replace(j, x0=max(j.x0, 0.0), y0=max(j.y0, 0.0), x1=min(j.x1, W - 1.0), y1=min(j.y1, H - 1.0))
    img = crop_depth(depth, box, spec, mode="authors", normalize=False)
    if p.noise:
        _add_noise(img, spec, cfg, p.noise_seed)  # after their clamp; they never applied it at all
    pivot = 0.0
    if p.depth_factor != 1.0:
        if spec.kind == "body":  # the authors never scaled a body's depth; a2j scales it about the body
            pivot = body_pivot(img)
            _scale_body_depth(img, pivot, p.depth_factor)
        else:
            img *= np.float32(p.depth_factor)
    img = (img - np.float32(spec.mean)) / np.float32(spec.std)
    rot = _rotation(crop.size, p)
    if p.angle != 0.0 or p.scale != 1.0:
        img = cv2.warpAffine(img, rot, (crop.size, crop.size))  # their call: bilinear, 0 outside
    base = crop_matrix(box)  # labels use the float box, the image the integer slice (their quirk)
    matrix = np.concatenate([rot[:, :2] @ base[:, :2], rot[:, :2] @ base[:, 2:] + rot[:, 2:]], axis=1)
    return img, matrix, pivot
