"""ITOP (front/"side" and top views), as it ships: two HDF5 files per view and split.

Layout::

    ROOT/ITOP_<view>_<split>_depth_map.h5   data (N, 240, 320) float16 metres, id (N)
    ROOT/ITOP_<view>_<split>_labels.h5      id, is_valid (N), visible_joints (N, 15),
                                            image_coordinates (N, 15, 2), real_world_coordinates
                                            (N, 15, 3) metres, segmentation (N, 240, 320)

Only ``is_valid`` frames are read (test side view: 4,863). ``joints_uvd`` is the projection of
``real_world_coordinates`` (u, v pixels, d = Z metres); the stored integer ``image_coordinates``
are kept in ``sample.extra``. Box priors: ``ROOT/itop_<view>_bndbox_<split>.mat`` (the A2J
authors' files) when present, else ``boxes=``, else the joints' extent plus ``spec.box_margin``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from a2j.camera import xyz_to_uvd
from a2j.data.readers.base import PathLike, Reader
from a2j.data.readers.files import H5_ERRORS, check_shape, check_split, finite_depth, h5_dataset, h5_strings, open_h5
from a2j.data.specs import get_spec

__all__ = ["ITOPReader", "ITOPSideReader", "ITOPTopReader"]

_SPLITS = ("train", "test")


def _field(path: Path, f, name: str) -> np.ndarray:
    return np.asarray(h5_dataset(path, f, name))


class ITOPReader(Reader):
    """ITOP frames of one view ("side" or "top")."""

    center_files = ("itop_{self.view}_center_{split}.mat",)
    box_files = ("itop_{self.view}_bndbox_{split}.mat",)
    view = "side"

    def __init__(
        self,
        root: PathLike,
        split: str = "test",
        *,
        centers: PathLike | None = None,
        boxes: PathLike | None = None,
        label_priors: bool = True,
    ) -> None:
        check_split("itop", split, _SPLITS)
        spec = get_spec(f"itop-{self.view}")
        root = Path(root)
        self.depth_file = root / f"ITOP_{self.view}_{split}_depth_map.h5"
        label_file = root / f"ITOP_{self.view}_{split}_labels.h5"
        K = spec.num_joints
        W, H = spec.image_size
        for path in (self.depth_file, label_file):
            if not path.is_file():
                raise FileNotFoundError(f"{path}: file not found")
        with open_h5(label_file) as f:
            valid = _field(label_file, f, "is_valid").reshape(-1).astype(bool)
            n = len(valid)
            label_ids = _field(label_file, f, "id")
            xyz = _field(label_file, f, "real_world_coordinates").astype(np.float64)
            image_uv = _field(label_file, f, "image_coordinates")
            visible = _field(label_file, f, "visible_joints")
        with open_h5(self.depth_file) as f:
            data = h5_dataset(self.depth_file, f, "data")
            check_shape(self.depth_file, "data", data, (n, H, W), f"({n}, {H}, {W}) like the labels' is_valid")
            depth_ids = _field(self.depth_file, f, "id")
        check_shape(label_file, "real_world_coordinates", xyz, (n, K, 3), f"({n}, {K}, 3)")
        check_shape(label_file, "image_coordinates", image_uv, (n, K, 2), f"({n}, {K}, 2)")
        check_shape(label_file, "visible_joints", visible, (n, K), f"({n}, {K})")
        ids = h5_strings(label_ids.reshape(-1))
        if len(ids) != n or ids != h5_strings(depth_ids.reshape(-1)):
            raise ValueError(f"{label_file}: field 'id' does not match field 'id' of {self.depth_file}")
        keep = np.nonzero(valid)[0]
        self._rows = keep
        self._image_uv = image_uv[keep]
        self._visible = visible[keep].astype(bool)
        self._h5 = None
        self._h5_pid = -1
        super().__init__(
            root, split, spec, [ids[i] for i in keep],
            joints_uvd=xyz_to_uvd(xyz[keep], spec.intrinsics), joints_xyz=xyz[keep],
            source_index=keep, source_count=n, centers=centers, boxes=boxes, label_priors=label_priors,
        )

    def path(self, index: int) -> Path:
        return self.depth_file

    def load_depth(self, index: int) -> np.ndarray:
        import h5py

        # One handle per process: HDF5 handles must not cross a fork (DataLoader workers).
        row = int(self._rows[index])
        try:
            if self._h5 is None or self._h5_pid != os.getpid():
                self._h5 = h5py.File(self.depth_file, "r")
                self._h5_pid = os.getpid()
            return finite_depth(self._h5["data"][row])
        except H5_ERRORS as err:  # e.g. a truncated download: the damaged chunk is found only when read
            raise ValueError(f"{self.depth_file}: field 'data' row {row} ({self.names[index]}) is not readable "
                             f"({err})") from err

    def extra(self, index: int) -> dict:
        return {"visible_joints": self._visible[index], "image_coordinates": self._image_uv[index],
                "row": int(self._rows[index])}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_h5"] = None
        return state


class ITOPSideReader(ITOPReader):
    """ITOP front ("side") view."""

    view = "side"


class ITOPTopReader(ITOPReader):
    """ITOP top view."""

    view = "top"
