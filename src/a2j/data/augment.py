"""Training augmentation of spec §4: rotation, scaling, crop jitter, depth noise, random erasing.

In the default ``"a2j"`` mode the jittered crop, the resize to S×S, the in-plane rotation and the
scaling are composed into **one** affine matrix from the full frame to the S×S input, applied by a
single ``cv2.warpAffine`` (nearest, see ``a2j.data.crop``); the joints go through the same matrix,
so image and labels cannot drift apart. Noise and erasing then run on the S×S crop only, vectorised.
Pixels the rotation brings in from outside the frame read as "no measurement" (the hand's centre
depth after the clamp), pixels from outside the box but inside the frame show real depth.

The ``"authors"`` mode follows the authors' training code instead: jittered box clipped to the
frame, integer slice, nearest resize, clamp, depth scaling, normalisation, then a bilinear
``warpAffine`` rotation/scaling of the normalised crop with 0 outside, then random erasing.

Random draws are continuous (the authors drew integer degrees and integer jitter offsets).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from a2j.data.crop import CropInfo, Mode, crop_depth, crop_matrix, normalize_crop, warp_depth
from a2j.data.specs import DatasetSpec

__all__ = [
    "AugmentConfig",
    "AugmentParams",
    "PRESETS",
    "get_preset",
    "sample_params",
    "augment_matrix",
    "augment_sample",
    "transform_joints",
]


@dataclass(frozen=True)
class AugmentConfig:
    """What the training augmentation draws. Angles in degrees, jitter in image pixels.

    ``noise_sigma`` is the standard deviation of the Gaussian added to measured depth pixels, in
    units of the dataset's normalisation std (``spec.std``): 0.05 is 1.4 mm on NYU, 0.8 mm on ICVL,
    2.7 cm on ITOP side — the order of a structured-light sensor's noise at those distances, well
    below the depth step between fingers.
    """

    rotation: float = 180.0                        # angle ~ U[-rotation, rotation)
    scale: tuple[float, float] = (0.5, 1.5)        # s ~ U[lo, hi): crop zoom about its centre
    scale_depth: bool = True                       # also multiply depth (and its target) by s
    jitter: float = 5.0                            # each box edge moved by U[-jitter, jitter) px
    noise: bool = True                             # the switch the authors' code lacked
    noise_prob: float = 0.5
    noise_sigma: float = 0.05                      # in units of spec.std
    erase_prob: float = 0.0                        # random erasing (Zhong et al.) on the S×S input
    erase_area: tuple[float, float] = (0.02, 0.4)  # erased fraction of the crop
    erase_min_aspect: float = 0.3                  # aspect ratio in [r, 1/r]
    erase_fill: float = 0.0                        # value written (normalised units)
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        lo, hi = self.scale
        a0, a1 = self.erase_area
        checks = [
            (self.rotation >= 0, "rotation must be >= 0 degrees"),
            (0 < lo <= hi, "scale must be (lo, hi) with 0 < lo <= hi"),
            (self.jitter >= 0, "jitter must be >= 0 pixels"),
            (0 <= self.noise_prob <= 1 and 0 <= self.erase_prob <= 1, "probabilities must lie in [0, 1]"),
            (self.noise_sigma >= 0, "noise_sigma must be >= 0"),
            (0 < a0 <= a1 < 1, "erase_area must be (lo, hi) with 0 < lo <= hi < 1"),
            (0 < self.erase_min_aspect <= 1, "erase_min_aspect must lie in (0, 1]"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(f"AugmentConfig: {msg} (got {self})")

    @classmethod
    def paper_hand(cls) -> AugmentConfig:
        """The paper's hand recipe: rotation U[-180, 180), scale U[0.5, 1.5) in-plane and depth,
        ±5 px jitter, Gaussian depth noise with probability 0.5; no erasing."""
        return cls(name="paper-hand")

    @classmethod
    def authors_nyu(cls) -> AugmentConfig:
        """The authors' released NYU training code: as the paper, plus random erasing, and the
        depth noise it computes but never adds is left out."""
        return cls(noise=False, erase_prob=0.5, name="authors-nyu")

    @classmethod
    def authors_itop(cls, view: str = "side") -> AugmentConfig:
        """The authors' later ITOP training code: ±45° (side) / ±30° (top), in-plane scale
        U[0.8, 1.2) (depth not scaled there), ±15 px jitter, random erasing, no noise."""
        if view not in ("side", "top"):
            raise ValueError(f"authors_itop: view must be 'side' or 'top', got {view!r}")
        return cls(rotation=45.0 if view == "side" else 30.0, scale=(0.8, 1.2), scale_depth=False, jitter=15.0,
                   noise=False, erase_prob=0.5, name=f"authors-itop-{view}")

    def with_(self, **changes: object) -> AugmentConfig:
        """A modified copy (validated), e.g. ``cfg.with_(noise=False)``."""
        return replace(self, **changes)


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
    """One draw of the augmentation."""

    angle: float = 0.0                                   # degrees, counter-clockwise on screen
    scale: float = 1.0
    depth_factor: float = 1.0                            # multiplies depth and the depth target
    jitter: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # added to x0, y0, x1, y1
    noise: bool = False
    erase: tuple[int, int, int, int] | None = None       # top, left, height, width in crop pixels


def _sample_erase(cfg: AugmentConfig, rng: np.random.Generator, size: int) -> tuple[int, int, int, int] | None:
    # Random erasing as published: up to 100 tries for a rectangle that fits.
    for _ in range(100):
        area = rng.uniform(*cfg.erase_area) * size * size
        aspect = rng.uniform(cfg.erase_min_aspect, 1.0 / cfg.erase_min_aspect)
        h, w = round(math.sqrt(area * aspect)), round(math.sqrt(area / aspect))
        if 0 < h < size and 0 < w < size:
            return int(rng.integers(0, size - h)), int(rng.integers(0, size - w)), h, w
    return None


def sample_params(cfg: AugmentConfig, rng: np.random.Generator, size: int) -> AugmentParams:
    """Draw one augmentation for an S×S crop."""
    angle = float(rng.uniform(-cfg.rotation, cfg.rotation)) if cfg.rotation > 0 else 0.0
    lo, hi = cfg.scale
    scale = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
    jitter = tuple(float(j) for j in rng.uniform(-cfg.jitter, cfg.jitter, 4)) if cfg.jitter > 0 else (0.0,) * 4
    noise = bool(cfg.noise and cfg.noise_sigma > 0 and rng.random() < cfg.noise_prob)
    erase = _sample_erase(cfg, rng, size) if cfg.erase_prob > 0 and rng.random() < cfg.erase_prob else None
    return AugmentParams(angle, scale, scale if cfg.scale_depth else 1.0, jitter, noise, erase)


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


def transform_joints(uvd: np.ndarray, matrix: np.ndarray, crop: CropInfo, depth_factor: float = 1.0) -> np.ndarray:
    """Image joints (K, 3|2) -> augmented crop targets (K, 3|2): ``matrix`` on (u, v), depth target
    ``depth_factor * mu * (Z - theta)``."""
    uvd = np.asarray(uvd, dtype=np.float64)
    out = np.empty_like(uvd)
    out[:, :2] = uvd[:, :2] @ matrix[:, :2].T + matrix[:, 2]
    if uvd.shape[1] == 3:
        out[:, 2] = (uvd[:, 2] - crop.center_depth) * (crop.depth_scale * depth_factor)
    return out


def _add_noise(x: np.ndarray, spec: DatasetSpec, cfg: AugmentConfig, rng: np.random.Generator) -> None:
    # Sensor-like noise on non-zero pixels only: in raw depth 0 is a hole, and after the authors'
    # clamp 0 is the background, so neither gains texture.
    # OpenCV's generator is 4-5x faster than NumPy's here; seeding it from ``rng`` keeps runs
    # reproducible (its state is per thread, and DataLoader workers are processes).
    noise = np.empty_like(x)
    cv2.setRNGSeed(int(rng.integers(2**31 - 1)))
    cv2.randn(noise, 0.0, float(cfg.noise_sigma * spec.std))
    noise *= x != 0
    x += noise


def _erase(img: np.ndarray, params: AugmentParams, cfg: AugmentConfig) -> None:
    if params.erase is not None:
        t, l, h, w = params.erase
        img[t:t + h, l:l + w] = cfg.erase_fill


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
    """Crop and augment one frame.

    ``depth`` (H, W) in depth units, ``joints_uvd`` (K, 3|2) image labels or None. Returns the
    normalised input (S, S) float32, the targets (K, 3|2) float64 (crop pixels + depth target),
    and the (2, 3) affine from image pixels to crop pixels used for the labels. ``params`` fixes
    the draw (tests); otherwise it is drawn from ``cfg`` with ``rng``.
    """
    S = crop.size
    p = params if params is not None else sample_params(cfg, rng, S)
    if mode == "a2j":
        matrix = augment_matrix(crop, p)
        raw = warp_depth(depth, matrix, S)
        if p.noise:
            _add_noise(raw, spec, cfg, rng)
        img = normalize_crop(raw, crop, spec, depth_factor=p.depth_factor)
    elif mode == "authors":
        img, matrix = _augment_authors(depth, crop, spec, cfg, rng, p)
    else:
        raise ValueError(f"unknown preprocessing mode {mode!r}; expected 'a2j' or 'authors'")
    _erase(img, p, cfg)
    target = None if joints_uvd is None else transform_joints(joints_uvd, matrix, crop, p.depth_factor)
    return img, target, matrix


def _augment_authors(
    depth: np.ndarray, crop: CropInfo, spec: DatasetSpec, cfg: AugmentConfig, rng: np.random.Generator,
    p: AugmentParams,
) -> tuple[np.ndarray, np.ndarray]:
    """The authors' order: jitter, clip, integer crop, nearest resize, clamp, scale, normalise, rotate."""
    H, W = depth.shape
    j = _jittered(crop, p)
    box = replace(j, x0=max(j.x0, 0.0), y0=max(j.y0, 0.0), x1=min(j.x1, W - 1.0), y1=min(j.y1, H - 1.0))
    img = crop_depth(depth, box, spec, mode="authors", normalize=False)
    if p.noise:
        _add_noise(img, spec, cfg, rng)  # after their clamp; they never applied it at all
    if p.depth_factor != 1.0:
        img *= np.float32(p.depth_factor)
    img = (img - np.float32(spec.mean)) / np.float32(spec.std)
    rot = _rotation(crop.size, p)
    if p.angle != 0.0 or p.scale != 1.0:
        img = cv2.warpAffine(img, rot, (crop.size, crop.size), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    base = crop_matrix(box)  # labels use the float box, the image the integer slice (their quirk)
    matrix = np.concatenate([rot[:, :2] @ base[:, :2], rot[:, :2] @ base[:, 2:] + rot[:, 2:]], axis=1)
    return img, matrix
