"""NYU Hand Pose Dataset (v2), as it ships.

Layout (``ROOT`` = the ``nyu_hand_dataset_v2`` folder)::

    ROOT/train/joint_data.mat, ROOT/train/depth_<k>_<frame:07d>.png   (72,757 frames per Kinect)
    ROOT/test/joint_data.mat,  ROOT/test/depth_<k>_<frame:07d>.png    (8,252)

Depth PNGs are 640x480 RGB with depth in mm = (green << 8) | blue. ``joint_data.mat`` holds
``joint_uvd`` and ``joint_xyz``, 3 x N x 36 x 3 (Kinect, frame, joint, coordinate). The standard
protocol is Kinect 1 and 14 of the 36 joints (``spec.joint_subset``); ``joints="all"`` gives all 36.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from a2j.data.readers.base import PathLike, Reader
from a2j.data.readers.files import check_image_size, check_shape, check_split, load_mat, read_image
from a2j.data.specs import get_spec

__all__ = ["NYUReader", "unpack_nyu_depth"]

_SPLITS = ("train", "test")
_NUM_KINECTS, _NUM_JOINTS = 3, 36


def _joint_names(field: np.ndarray) -> tuple[str, ...] | None:
    """MATLAB cell array of names (as SciPy loads it) -> tuple, or None if it is not one."""
    try:
        names = tuple(str(np.asarray(x).reshape(-1)[0]) for x in np.asarray(field, dtype=object).reshape(-1))
    except (IndexError, TypeError, ValueError):
        return None
    return names if len(names) == _NUM_JOINTS else None


class NYUReader(Reader):
    """NYU frames of one Kinect. Options: ``kinect`` (1 frontal, 2, 3), ``joints`` ("protocol" | "all")."""

    center_files = ("nyu_center_{split}.mat",)

    def __init__(
        self,
        root: PathLike,
        split: str = "test",
        *,
        kinect: int = 1,
        joints: str = "protocol",
        centers: PathLike | None = None,
        boxes: PathLike | None = None,
        label_priors: bool = True,
    ) -> None:
        check_split("nyu", split, _SPLITS)
        if int(kinect) not in (1, 2, 3):
            raise ValueError(f"nyu: kinect must be 1, 2 or 3, got {kinect!r}")
        if joints not in ("protocol", "all"):
            raise ValueError(f"nyu: joints must be 'protocol' (14) or 'all' (36), got {joints!r}")
        self.kinect = int(kinect)
        spec = get_spec("nyu")
        label_file = Path(root) / split / "joint_data.mat"
        content = load_mat(label_file)
        arrays = {}
        for field in ("joint_uvd", "joint_xyz"):
            if field not in content:
                raise ValueError(f"{label_file}: field '{field}' missing; found {sorted(content)}")
            arrays[field] = np.asarray(content[field], dtype=np.float64)
            check_shape(label_file, field, arrays[field], (_NUM_KINECTS, None, _NUM_JOINTS, 3),
                        f"({_NUM_KINECTS}, N, {_NUM_JOINTS}, 3)")
        if arrays["joint_uvd"].shape != arrays["joint_xyz"].shape:
            raise ValueError(f"{label_file}: fields 'joint_uvd' {arrays['joint_uvd'].shape} and 'joint_xyz' "
                             f"{arrays['joint_xyz'].shape} differ in shape")
        uvd = arrays["joint_uvd"][self.kinect - 1]
        xyz = arrays["joint_xyz"][self.kinect - 1]
        if joints == "protocol":
            subset = list(spec.joint_subset)
            uvd, xyz = uvd[:, subset], xyz[:, subset]
        else:
            names = _joint_names(content["joint_names"]) if "joint_names" in content else None
            spec = replace(spec, joint_names=names or spec.all_joint_names, skeleton=spec.all_skeleton,
                           joint_subset=())
        n = uvd.shape[0]
        names = [f"{split}/depth_{self.kinect}_{i:07d}.png" for i in range(1, n + 1)]
        super().__init__(root, split, spec, names, joints_uvd=uvd, joints_xyz=xyz,
                         centers=centers, boxes=boxes, label_priors=label_priors)

    def load_depth(self, index: int) -> np.ndarray:
        path = self.path(index)
        img = read_image(path)
        depth = unpack_nyu_depth(img, path)
        check_image_size(path, img, self.spec.image_size)
        return depth


def unpack_nyu_depth(img: np.ndarray, path: PathLike) -> np.ndarray:
    """NYU's packed depth: an 8-bit RGB image (H, W, 3|4) as OpenCV reads it -> (H, W) float32 mm.

    Shared with ``a2j predict``'s frame reader, so both read NYU PNGs the same way.
    """
    if img.ndim != 3 or img.shape[2] < 3 or img.dtype != np.uint8:
        raise ValueError(f"{path}: expected an 8-bit RGB PNG (depth in green/blue), got {img.dtype} "
                         f"with shape {img.shape}")
    # OpenCV gives BGR: channel 1 is green (high byte), channel 0 blue (low byte).
    return ((img[:, :, 1].astype(np.uint16) << 8) | img[:, :, 0]).astype(np.float32)
