"""MSRA Hand Gesture dataset (cvpr15_MSRAHandGestureDB), as it ships.

Layout::

    ROOT/P0 ... ROOT/P8/<gesture>/joint.txt
    ROOT/P<s>/<gesture>/000000_depth.bin, 000001_depth.bin, ...

with gestures ``1``..``9``, ``I``, ``IP``, ``L``, ``MP``, ``RP``, ``T``, ``TIP``, ``Y``. ``joint.txt``:
first line the frame count N, then N lines of 21 x 3 camera coordinates in mm. Each ``.bin``: six
int32 (image width, height, left, top, right, bottom) then float32 depth in mm for the box only,
row-major (right and bottom exclusive). Protocol: leave one subject out (``test_subject=0..8``).

*Unverified*: the z values are stored negated. The reader looks at the sign: a label set whose
z are negative is flipped (depth in front of a camera is positive), so either storage reads right.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.camera import xyz_to_uvd
from a2j.data.readers.base import PathLike, Reader
from a2j.data.readers.files import check_split, finite_depth, parse_numbers
from a2j.data.specs import get_spec

__all__ = ["MSRAReader", "read_msra_bin", "SUBJECTS", "GESTURES"]

SUBJECTS = tuple(f"P{i}" for i in range(9))
GESTURES = ("1", "2", "3", "4", "5", "6", "7", "8", "9", "I", "IP", "L", "MP", "RP", "T", "TIP", "Y")
_HEADER = 6


#: Largest frame side a .bin header may give (depth sensors are far below it).
_MAX_SIDE = 16384


def read_msra_bin(path: Path, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """One MSRA ``.bin`` -> the full (H, W) float32 frame in mm, zero outside the stored box."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: file not found") from None
    if len(raw) < 4 * _HEADER:
        raise ValueError(f"{path}: field 'header' truncated: {len(raw)} bytes, expected at least {4 * _HEADER}")
    W, H, left, top, right, bottom = (int(x) for x in np.frombuffer(raw, dtype="<i4", count=_HEADER))
    if not (0 < W <= _MAX_SIDE and 0 < H <= _MAX_SIDE):  # a damaged header would allocate gigabytes below
        raise ValueError(f"{path}: field 'header' gives a {W}x{H} image; a depth frame is 1 to {_MAX_SIDE} px a side")
    if image_size is not None and (W, H) != tuple(image_size):
        raise ValueError(f"{path}: field 'header' gives a {W}x{H} image, expected {image_size[0]}x{image_size[1]}")
    if not (0 <= left < right <= W and 0 <= top < bottom <= H):
        raise ValueError(f"{path}: field 'header' box (left {left}, top {top}, right {right}, bottom {bottom}) "
                         f"is not inside the {W}x{H} image")
    h, w = bottom - top, right - left
    expected = 4 * (_HEADER + w * h)
    if len(raw) != expected:
        raise ValueError(f"{path}: field 'depth' has {(len(raw) - 4 * _HEADER) // 4} values, expected "
                         f"{w}x{h} = {w * h} for the header's box")
    depth = np.zeros((H, W), dtype=np.float32)
    depth[top:bottom, left:right] = np.frombuffer(raw, dtype="<f4", offset=4 * _HEADER).reshape(h, w)
    return finite_depth(depth)


def _read_joint_txt(path: Path, num_joints: int) -> np.ndarray:
    """``joint.txt`` -> (N, K, 3) as stored."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    try:
        count = int(lines[0].strip())
    except (IndexError, ValueError):
        raise ValueError(f"{path}, line 1: expected the frame count, got {lines[0][:40] if lines else ''!r}") from None
    rows = [(i, s) for i, s in enumerate(lines[1:], start=2) if s.strip()]
    if len(rows) != count:
        raise ValueError(f"{path}: line 1 says {count} frames, but {len(rows)} joint lines follow")
    values = parse_numbers(path, [s for _, s in rows], [i for i, _ in rows], 3 * num_joints)
    return values.reshape(count, num_joints, 3)


class MSRAReader(Reader):
    """MSRA frames. ``split``: "test" (subject ``test_subject``), "train" (the other eight), "all".

    Options: ``test_subject`` (0..8, required for "train"/"test"), ``subjects`` (a subset of
    P0..P8 to look at, default all), ``gestures`` (default all 17).
    """

    def __init__(
        self,
        root: PathLike,
        split: str = "test",
        *,
        test_subject: int | None = None,
        subjects: tuple[str, ...] = SUBJECTS,
        gestures: tuple[str, ...] = GESTURES,
        centers: PathLike | None = None,
        boxes: PathLike | None = None,
        label_priors: bool = True,
    ) -> None:
        check_split("msra", split, ("train", "test", "all"))
        if split != "all":
            if test_subject is None or int(test_subject) not in range(9):
                raise ValueError(f"msra: split {split!r} needs the option test_subject=0..8 (the left-out subject "
                                 f"of the leave-one-subject-out fold; on the command line --option "
                                 f"test_subject=N), got {test_subject!r}; split 'all' reads every subject")
            held_out = f"P{int(test_subject)}"
            subjects = (held_out,) if split == "test" else tuple(s for s in subjects if s != held_out)
        self.test_subject = test_subject
        spec = get_spec("msra")
        root = Path(root)
        names: list[str] = []
        xyz_parts: list[np.ndarray] = []
        for subject in subjects:
            if not (root / subject).is_dir():
                raise FileNotFoundError(f"{root / subject}: subject folder not found")
            for gesture in gestures:
                folder = root / subject / gesture
                if not folder.is_dir():
                    continue  # not every subject performs every gesture in every copy
                xyz = _read_joint_txt(folder / "joint.txt", spec.num_joints)
                xyz_parts.append(xyz)
                names += [f"{subject}/{gesture}/{i:06d}_depth.bin" for i in range(len(xyz))]
        if not names:
            raise FileNotFoundError(f"{root}: no <subject>/<gesture>/joint.txt found for subjects {list(subjects)}")
        xyz = np.concatenate(xyz_parts)
        # Depth in front of the camera is positive: flip labels stored with negated z.
        self.z_negated = bool(np.median(xyz[..., 2]) < 0)
        if self.z_negated:
            xyz = xyz * np.array([1.0, 1.0, -1.0])
        uvd = xyz_to_uvd(xyz, spec.intrinsics)
        super().__init__(root, split, spec, names, joints_uvd=uvd, joints_xyz=xyz,
                         centers=centers, boxes=boxes, label_priors=label_priors)

    def load_depth(self, index: int) -> np.ndarray:
        return read_msra_bin(self.path(index), self.spec.image_size)
