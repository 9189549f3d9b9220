"""The authors' six released A2J models as torchvision-style weights enums (spec §6, §8).

    >>> from a2j.models import A2J_ResNet50_Weights, a2j_resnet50
    >>> weights = A2J_ResNet50_Weights.NYU
    >>> model = a2j_resnet50(weights=weights)       # reads $TORCH_HOME/hub/checkpoints/NYU.pth
    >>> preprocess = weights.transforms()           # depth frame + centre -> normalised crop
    >>> weights.meta["published"]                   # {"mean_error_mm": 8.61}

The authors publish the files in one shared folder (Google Drive and Baidu Yun, linked from
their README, github.com/zhangboshen/A2J) — no direct per-file download — so a2j never downloads
them: put the file into the torch hub cache (``torch.hub.get_dir()/checkpoints``, i.e.
``$TORCH_HOME/hub/checkpoints/``) and the enum loads it through the official-checkpoint loader.
``Weights.url`` holds that shared folder's address: where the file is published.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchvision.models import Weights, WeightsEnum

from a2j.data.crop import compute_crop, crop_depth
from a2j.data.specs import get_spec, spec_to_dict
from a2j.models.official import read_official

__all__ = ["A2J_ResNet50_Weights", "AuthorsPreprocess", "resolve_a2j_weights", "weights_path", "PUBLISHED_AT"]

# The authors' README ("you may download our pre-trained model files from"): one folder with all six.
PUBLISHED_AT = {
    "google_drive": "https://drive.google.com/open?id=1fGe3K1mO934WPZEkHLCX7MNgmmgzRX4z",
    "baidu_yun": "https://pan.baidu.com/s/10QBT7mKEyypSkZSaFLo1Vw",
    "readme": "https://github.com/zhangboshen/A2J#readme",
}


@dataclass(frozen=True)
class AuthorsPreprocess:
    """The authors' test-time crop for ``dataset`` (spec §5): depth (H, W) in the dataset's unit +
    a centre (u, v, d) for hands or a box (x0, y0, x1, y1) for bodies -> crop (1, S, S) float32 tensor."""

    dataset: str

    def __call__(self, depth: np.ndarray, *, center: np.ndarray | None = None, box: np.ndarray | None = None,
                 intrinsics: Any = None) -> torch.Tensor:
        spec = get_spec(self.dataset)
        depth = np.asarray(depth, dtype=np.float32)
        h, w = depth.shape
        crop = compute_crop(spec, center=center, box=box, intrinsics=intrinsics or spec.intrinsics, mode="authors",
                            image_size=(w, h))
        return torch.from_numpy(crop_depth(depth, crop, spec, mode="authors"))[None]


def _meta(dataset: str, file_name: str, published: dict[str, Any]) -> dict[str, Any]:
    spec = spec_to_dict(get_spec(dataset))
    return {
        "dataset": spec["name"],
        "num_joints": len(spec["joint_names"]),
        "depth": not spec["is_2d"],
        **{k: spec[k] for k in ("kind", "joint_names", "input_size", "mean", "std", "depth_unit")},
        "preprocessing": "authors",
        "published": published,
        "_metrics": {spec["name"]: published},  # torchvision's key for the published figures
        "file_name": file_name,
        "published_at": dict(PUBLISHED_AT),
        "_docs": "The authors' released ResNet-50 A2J (ICCV 2019); figure from the paper (spec §8).",
    }


def _weights(dataset: str, file_name: str, **published: Any) -> Weights:
    return Weights(url=PUBLISHED_AT["google_drive"], transforms=partial(AuthorsPreprocess, dataset),
                   meta=_meta(dataset, file_name, published))


class A2J_ResNet50_Weights(WeightsEnum):  # noqa: N801 - torchvision's naming
    NYU = _weights("nyu", "NYU.pth", mean_error_mm=8.61)
    ICVL = _weights("icvl", "ICVL.pth", mean_error_mm=6.461)
    HANDS2017 = _weights("hands2017", "HANDS2017.pth", mean_error_mm=8.57, seen_mm=6.92, unseen_mm=9.95)
    ITOP_SIDE = _weights("itop-side", "ITOP_side.pth", map=88.0)
    ITOP_TOP = _weights("itop-top", "ITOP_top.pth", map=80.5)
    K2HPD = _weights("k2hpd", "K2HPD.pth", pdj_average=91.7, pdj={"0.05": 76.3, "0.10": 94.4, "0.15": 97.6,
                                                                     "0.20": 98.6})
    DEFAULT = NYU

    def path(self) -> Path:
        """Where a2j looks for the file: ``torch.hub.get_dir()/checkpoints/<file_name>``."""
        return weights_path(self.meta["file_name"])

    def get_state_dict(self, *args: Any, **kwargs: Any) -> dict[str, torch.Tensor]:
        """The released weights as an a2j state dict, read from the hub cache (torchvision's API; no
        download here: FileNotFoundError says where to put the file)."""
        path = self.path()
        if not path.is_file():
            raise FileNotFoundError(
                f"{self}: {path} not found. a2j does not download the authors' files: get "
                f"{self.meta['file_name']} from their shared folder ({PUBLISHED_AT['google_drive']} or "
                f"{PUBLISHED_AT['baidu_yun']}) and put it at {path} (the folder follows $TORCH_HOME)"
            )
        m = self.meta
        return read_official(path, m["num_joints"], m["depth"])[1]


def weights_path(file_name: str) -> Path:
    return Path(torch.hub.get_dir()) / "checkpoints" / file_name


def resolve_a2j_weights(backbone: str, weights: Any) -> A2J_ResNet50_Weights:
    """``weights`` as an enum member (also by name, e.g. "NYU" or "A2J_ResNet50_Weights.NYU")."""
    if backbone != "resnet50":
        raise ValueError(f"the authors released ResNet-50 models only; a2j_{backbone} has no weights enum")
    if isinstance(weights, str):
        name = weights.split(".")[-1].upper().replace("-", "_")
        try:
            return A2J_ResNet50_Weights[name]
        except KeyError:
            raise ValueError(f"unknown weights {weights!r}; known: "
                             f"{', '.join(w.name for w in A2J_ResNet50_Weights)}") from None
    if not isinstance(weights, A2J_ResNet50_Weights):
        raise ValueError(f"weights must be an A2J_ResNet50_Weights member, got {weights!r}")
    return weights
