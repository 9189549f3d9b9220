"""HANDS 2017 frame-based challenge (BigHand2.2M + First-Person Hand Action), as it ships.

Layout::

    ROOT/training/Training_Annotation.txt      image_D00000001.png x1 y1 z1 ... x21 y21 z21 (camera mm)
    ROOT/training/images/image_D%08d.png       640x480 16-bit depth in mm (957,032 frames)
    ROOT/frame/images/image_D%08d.png          test frames (295,510), labels not public

``ROOT/frame/Test_Annotation.txt`` (same format; written by ``a2j synth``, absent from the real
release) gives the test split labels when present. Frame names are paths relative to ROOT, so a
test frame's name is exactly the first field of a result line
(``frame/images/image_D00000001.png``). Test centres (V2V-PoseNet's release, as used by A2J) are
read from ``ROOT/hands2017_center_test.mat`` when present, or ``centers=``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.camera import xyz_to_uvd
from a2j.data.readers.base import PathLike, Reader
from a2j.data.readers.files import check_split, read_depth_png, read_label_lines
from a2j.data.specs import get_spec

__all__ = ["Hands2017Reader"]

# split -> (folder, annotation file); the test annotation exists only for synthetic data.
_SPLITS = {"train": ("training", "Training_Annotation.txt"), "test": ("frame", "Test_Annotation.txt")}


class Hands2017Reader(Reader):
    """HANDS 2017 frames: "train" with labels, "test" without (priors from a centre file or the frame)
    unless ``frame/Test_Annotation.txt`` exists."""

    center_files = ("hands2017_center_{split}.mat",)

    def __init__(
        self,
        root: PathLike,
        split: str = "test",
        *,
        centers: PathLike | None = None,
        boxes: PathLike | None = None,
        label_priors: bool = True,
    ) -> None:
        spec = get_spec("hands2017")
        root = Path(root)
        check_split("hands2017", split, tuple(_SPLITS))
        folder, annotation = _SPLITS[split]
        label_file = root / folder / annotation
        uvd = xyz = None
        if split == "train" or label_file.is_file():
            files, values, _ = read_label_lines(label_file, 3 * spec.num_joints)
            names = [f"{folder}/images/{Path(f).name}" for f in files]
            xyz = values.reshape(-1, spec.num_joints, 3)
            uvd = xyz_to_uvd(xyz, spec.intrinsics)
        else:
            images = root / folder / "images"
            if not images.is_dir():
                raise FileNotFoundError(f"{images}: test image folder not found")
            names = sorted(f"{folder}/images/{p.name}" for p in images.glob("image_D*.png"))
            if not names:
                raise FileNotFoundError(f"{images}: no image_D*.png frames")
        super().__init__(root, split, spec, names, joints_uvd=uvd, joints_xyz=xyz,
                         centers=centers, boxes=boxes, label_priors=label_priors)

    def load_depth(self, index: int) -> np.ndarray:
        return read_depth_png(self.path(index), self.spec.image_size)
