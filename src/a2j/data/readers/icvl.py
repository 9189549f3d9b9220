"""ICVL Hand Posture Dataset, as it ships.

Layout::

    ROOT/Training/labels.txt          ROOT/Training/Depth/<seq>/image_XXXX.png
    ROOT/Testing/test_seq_1.txt       ROOT/Testing/Depth/test_seq_1/image_XXXX.png   (702 frames)
    ROOT/Testing/test_seq_2.txt       ROOT/Testing/Depth/test_seq_2/image_XXXX.png   (894 frames)

Depth: 320x240 16-bit PNG in mm. Label lines: ``<png path relative to Depth/> u1 v1 d1 ... u16 v16 d16``.
Training lines that point at missing files (the release lists more frames than it ships) are
skipped and counted in ``reader.skipped``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.camera import uvd_to_xyz
from a2j.data.readers.base import PathLike, Reader
from a2j.data.readers.files import check_split, existing_files, read_depth_png, read_label_lines
from a2j.data.specs import get_spec

__all__ = ["ICVLReader"]

_SPLITS = {"train": ("Training", ("labels.txt",)), "test": ("Testing", ("test_seq_1.txt", "test_seq_2.txt"))}


class ICVLReader(Reader):
    """ICVL frames. Option ``skip_missing`` (default: True for train, False for test)."""

    center_files = ("icvl_center_{split}.mat",)

    def __init__(
        self,
        root: PathLike,
        split: str = "test",
        *,
        skip_missing: bool | None = None,
        centers: PathLike | None = None,
        boxes: PathLike | None = None,
        label_priors: bool = True,
    ) -> None:
        check_split("icvl", split, tuple(_SPLITS))
        spec = get_spec("icvl")
        folder, label_names = _SPLITS[split]
        self.depth_dir = Path(root) / folder / "Depth"
        names: list[str] = []
        values = []
        where: list[str] = []
        for label_name in label_names:
            label_file = Path(root) / folder / label_name
            file_names, file_values, lines = read_label_lines(label_file, 3 * spec.num_joints)
            names += [n.replace("\\", "/") for n in file_names]
            values.append(file_values)
            where += [f"{label_file}, line {n}" for n in lines]
        uvd = np.concatenate(values).reshape(-1, spec.num_joints, 3)
        total = len(names)
        skip = (split == "train") if skip_missing is None else bool(skip_missing)
        keep = np.arange(total)
        skipped: list[str] = []
        if skip:
            present = existing_files(self.depth_dir, names)
            keep = np.nonzero(present)[0]
            missing = total - len(keep)
            if missing:
                first = where[int(np.argmin(present))]
                skipped.append(f"{missing} of {total} label lines point at missing files under "
                               f"{self.depth_dir} (first: {first}); they are skipped")
        super().__init__(
            root, split, spec, [names[i] for i in keep],
            joints_uvd=uvd[keep], joints_xyz=uvd_to_xyz(uvd[keep], spec.intrinsics),
            source_index=keep, source_count=total, skipped=skipped,
            centers=centers, boxes=boxes, label_priors=label_priors,
        )

    def path(self, index: int) -> Path:
        return self.depth_dir / self.names[index]

    def load_depth(self, index: int) -> np.ndarray:
        return read_depth_png(self.path(index), self.spec.image_size)
