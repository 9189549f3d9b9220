"""K2HPD (Kinect2 Human Pose Dataset) with the A2J authors' label and box files.

Layout (*unverified* beyond the file names the authors' scripts use)::

    ROOT/depth_data/depth_images/<name>     256x212 8-bit PNG, depth scaled to 0-255, 3 equal channels
    ROOT/depth_data/{train,test}_annos.txt  one image per line, starting with its 12-character name
                                            (ROOT/{train,test}_annos.txt is accepted too)
    ROOT/k2hpd_keypoints_{train,test}.mat   keypointsTrain / keypointsTest, N x 19 x 2 (u, v pixels)
    ROOT/k2hpd_bndbox_{train,test}.mat      bndbox / FRbndbox_test, N x 4 (x0, y0, x1, y1)

Rows of the .mat files follow the lines of the annotation file. 2D labels only: ``joints_uvd``
is (K, 2) and there are no camera coordinates. Without the keypoints file the frames are read
unlabelled (inference).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.data.readers.base import PathLike, Reader
from a2j.data.readers.files import check_image_size, check_shape, check_split, mat_array, read_image
from a2j.data.specs import get_spec

__all__ = ["K2HPDReader"]

_SPLITS = ("train", "test")
_NAME_CHARS = 12


def _find(root: Path, name: str) -> Path | None:
    for folder in (root / "depth_data", root):
        if (folder / name).is_file():
            return folder / name
    return None


class K2HPDReader(Reader):
    """K2HPD frames. Option ``keypoints`` (path of the keypoints .mat; default found in ROOT)."""

    box_files = ("k2hpd_bndbox_{split}.mat", "depth_data/k2hpd_bndbox_{split}.mat")

    def __init__(
        self,
        root: PathLike,
        split: str = "test",
        *,
        keypoints: PathLike | None = None,
        centers: PathLike | None = None,
        boxes: PathLike | None = None,
        label_priors: bool = True,
    ) -> None:
        check_split("k2hpd", split, _SPLITS)
        spec = get_spec("k2hpd")
        root = Path(root)
        annos = _find(root, f"{split}_annos.txt")
        if annos is None:
            raise FileNotFoundError(f"{root}: {split}_annos.txt not found (looked in {root / 'depth_data'} and {root})")
        with open(annos, encoding="utf-8", errors="replace") as f:
            names = [line[:_NAME_CHARS].strip() for line in f if line.strip()]
        self.image_dir = root / "depth_data" / "depth_images"
        keypoints = Path(keypoints) if keypoints is not None else _find(root, f"k2hpd_keypoints_{split}.mat")
        uv = None
        if keypoints is not None:
            key, uv = mat_array(keypoints, ("keypointsTrain", "keypointsTest", "keypoints"))
            uv = uv.astype(np.float64)
            check_shape(keypoints, key, uv, (None, spec.num_joints, 2), f"(N, {spec.num_joints}, 2)")
            if len(uv) != len(names):
                raise ValueError(f"{keypoints}: field '{key}' has {len(uv)} frames, but {annos} lists {len(names)}")
        self.keypoints_file = keypoints
        super().__init__(root, split, spec, names, joints_uvd=uv, centers=centers, boxes=boxes,
                         label_priors=label_priors)

    def path(self, index: int) -> Path:
        return self.image_dir / self.names[index]

    def load_depth(self, index: int) -> np.ndarray:
        path = self.path(index)
        img = read_image(path)
        if img.ndim == 3:
            img = img[:, :, 0]  # three identical channels
        if img.dtype != np.uint8:
            raise ValueError(f"{path}: expected an 8-bit depth PNG, got {img.dtype}")
        check_image_size(path, img, self.spec.image_size)
        return img.astype(np.float32)
