"""The ``Reader`` every dataset reader is: a sequence of ``Sample`` over one split.

A reader parses the labels of a split once, holds them as whole arrays (N frames), and loads
depth frames only when asked. It never crops. Localisation priors are attached here, in one
place for all datasets: an explicit prior file, else the dataset's usual prior file found in the
root, else priors derived from the labels, else none (then ``a2j.data.priors.prior_for`` finds one
in the depth frame).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from a2j.data import priors
from a2j.data.readers.prior_files import read_boxes, read_centers
from a2j.data.specs import DatasetSpec
from a2j.data.types import Sample

__all__ = ["Reader", "PathLike", "EMPTY_FILE", "EMPTY_FILE_ALL", "HANDS_FILE", "HANDS_FILE_ALL", "PEOPLE_FILE",
           "PEOPLE_FILE_ALL", "OtherHand", "OtherPerson"]

PathLike = str | Path
#: The frames of a split that show no hand (person), by frame name, one per line ("#" comments):
#: in the dataset's root, per split, or one file for a layout whose splits are selections (MSRA's
#: folds), whose names of other splits are then passed over. ``a2j synth --empty-frames`` writes them.
EMPTY_FILE = "a2j_empty_{split}.txt"
EMPTY_FILE_ALL = "a2j_empty.txt"
#: The other hands of a split's frames (the label file holds one hand per frame), by frame name, as
#: JSON: ``{"labelled_hand": "right", "frames": {NAME: [{"handedness", "center", "joints_uvd",
#: "visible"}, ...]}}`` in the label file's units; per split, or one file as above. ``a2j synth
#: --two-hands`` writes them.
HANDS_FILE = "a2j_hands_{split}.json"
HANDS_FILE_ALL = "a2j_hands.json"
#: The other people of a body split's frames (the label files hold one person per frame), as JSON:
#: ``{"frames": {NAME: [{"box", "joints_uvd", "visible"}, ...]}}``, box x0, y0, x1, y1 px
#: (end-exclusive) and joints in the label file's units; per split, or one file. ``a2j synth
#: --two-people`` writes them.
PEOPLE_FILE = "a2j_people_{split}.json"
PEOPLE_FILE_ALL = "a2j_people.json"


@dataclass(frozen=True)
class OtherHand:
    """Another hand of a frame: ``joints_uvd`` (K, C) and ``visible`` (K,) as the labels, ``center``
    (3,) u, v, d of its pixels, ``handedness`` "left" or "right"."""

    joints_uvd: np.ndarray
    visible: np.ndarray
    center: np.ndarray
    handedness: str


@dataclass(frozen=True)
class OtherPerson:
    """Another person of a frame: ``joints_uvd`` (K, C) and ``visible`` (K,) as the labels, ``box`` (4,)
    x0, y0, x1, y1 of its pixels."""

    joints_uvd: np.ndarray
    visible: np.ndarray
    box: np.ndarray


class Reader(Sequence[Sample]):
    """Frames of one split of one dataset.

    Attributes (N frames, K joints):
        spec: the ``DatasetSpec`` (joint names, intrinsics, crop sizes ...)
        root, split: where and which part
        names: (N,) frame ids, e.g. ``"test/depth_1_0000001.png"``
        joints_uvd: (N, K, 3) u, v pixels + d in ``spec.depth_unit``; (N, K, 2) for 2D data; or None
        joints_xyz: (N, K, 3) camera coordinates in depth units, or None
        centers: (N, 3) u, v, d hand priors, or None;  boxes: (N, 4) x0, y0, x1, y1 body priors, or None
        prior_source: where the priors came from: a file path, ``"labels"`` or ``"none"``
        present: (N,) bool, False for the frames an empty-frames file (``EMPTY_FILE``) names: they show
            no hand (person), and their labels are not a pose to learn or score
        empty_source: that file, or None
        other_hands: (N,) lists of :class:`OtherHand`, from a hands file (``HANDS_FILE``); all empty without one
        other_people: (N,) lists of :class:`OtherPerson` of a body dataset, from ``PEOPLE_FILE``; likewise
        labelled_hand: the handedness of the labels' hand that file states ("right"), or None
        skipped: messages about label lines left out at open (e.g. ICVL lines without a file)
    """

    #: File names (formatted with ``split`` and the reader as ``self``) of the usual prior files,
    #: looked for in the root when no prior file is given: centre files and box files.
    center_files: tuple[str, ...] = ()
    box_files: tuple[str, ...] = ()

    def __init__(
        self,
        root: PathLike,
        split: str,
        spec: DatasetSpec,
        names: Sequence[str],
        *,
        joints_uvd: np.ndarray | None = None,
        joints_xyz: np.ndarray | None = None,
        source_index: np.ndarray | None = None,
        source_count: int | None = None,
        skipped: Sequence[str] = (),
        centers: PathLike | None = None,
        boxes: PathLike | None = None,
        label_priors: bool = True,
    ) -> None:
        """``source_index`` maps frames to rows of the dataset's full list (``source_count`` rows):
        prior files may cover either the frames or that full list (e.g. all ITOP frames, valid or not)."""
        self.root = Path(root)
        self.split = split
        self.spec = spec
        self.names = list(names)
        self.joints_uvd = joints_uvd
        self.joints_xyz = joints_xyz
        self.skipped = list(skipped)
        self._source_index = source_index
        self._source_count = source_count
        self.centers: np.ndarray | None = None
        self.boxes: np.ndarray | None = None
        self.prior_source = "none"
        self._attach_priors(centers, boxes, label_priors)
        self.present = np.ones(len(self.names), dtype=bool)
        self.empty_source: Path | None = None
        self._read_empty()
        self.other_hands: list[list[OtherHand]] = [[] for _ in self.names]
        self.other_people: list[list[OtherPerson]] = [[] for _ in self.names]
        self.labelled_hand: str | None = None
        self._read_others()

    # ------------------------------------------------------------------ per dataset
    def path(self, index: int) -> Path:
        """The file (or container) holding frame ``index``; by default ``root / names[index]``."""
        return self.root / self.names[index]

    def load_depth(self, index: int) -> np.ndarray:
        """(H, W) float32 depth of frame ``index`` in ``spec.depth_unit``; 0 = no measurement."""
        raise NotImplementedError

    def extra(self, index: int) -> dict:
        """Reader-specific fields of one frame (e.g. ITOP's visible joints)."""
        return {}

    # ------------------------------------------------------------------ sequence
    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, index: int | slice) -> Sample | list[Sample]:  # type: ignore[override]
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        n = len(self)
        i = int(index)
        if not -n <= i < n:
            raise IndexError(f"frame {index} out of range for {n} frames")
        i %= n

        def row(array: np.ndarray | None) -> np.ndarray | None:
            # A copy: a consumer editing its sample must not edit the reader's arrays.
            return None if array is None else array[i].copy()

        return Sample(
            name=self.names[i],
            spec=self.spec,
            _loader=partial(self.load_depth, i),
            joints_uvd=row(self.joints_uvd),
            joints_xyz=row(self.joints_xyz),
            intrinsics=self.spec.intrinsics,
            center=row(self.centers),
            box=row(self.boxes),
            extra=self.extra(i),
            present=bool(self.present[i]),
        )

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(root={str(self.root)!r}, split={self.split!r}, frames={len(self)}, "
                f"priors={self.prior_source!r})")

    # ------------------------------------------------------------------ empty frames
    def _side_file(self, per_split: str, pooled: str) -> tuple[Path | None, Path]:
        """The side file of this split (``per_split`` formatted), else the pooled one, else None; and the
        per-split path (only it may name frames this split lacks as an error)."""
        split_file, pooled_file = self.root / per_split.format(split=self.split), self.root / pooled
        return (split_file if split_file.is_file() else pooled_file if pooled_file.is_file() else None), split_file

    def _read_empty(self) -> None:
        path, split_file = self._side_file(EMPTY_FILE, EMPTY_FILE_ALL)
        if path is None:
            return
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: unreadable empty-frames file ({err})") from None
        row = {name: i for i, name in enumerate(self.names)}
        for number, line in enumerate(lines, start=1):
            name = line.strip()
            if not name or name.startswith("#"):
                continue
            if name in row:
                self.present[row[name]] = False
            elif path == split_file:  # a per-split file names frames of its split only
                raise ValueError(f"{path}, line {number}: {name!r} is not a frame of {self.spec.name} "
                                 f"'{self.split}' (the names are those a2j data check lists)")
        self.empty_source = path

    def _read_others(self) -> None:
        """The other hands (``HANDS_FILE``) or, for a body dataset, people (``PEOPLE_FILE``) of the frames."""
        hands = self.spec.kind == "hand"
        path, split_file = self._side_file(*((HANDS_FILE, HANDS_FILE_ALL) if hands else (PEOPLE_FILE, PEOPLE_FILE_ALL)))
        if path is None:
            return
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
            frames = record["frames"]
            if not isinstance(frames, dict):
                raise TypeError("'frames' is not an object")
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path}: unreadable {'hands' if hands else 'people'} file ({err})") from None
        row = {name: i for i, name in enumerate(self.names)}
        C = 2 if self.spec.is_2d else 3
        for name, listed in frames.items():
            if name not in row:
                if path == split_file:
                    raise ValueError(f"{path}: {name!r} is not a frame of {self.spec.name} '{self.split}'")
                continue
            for k, h in enumerate(listed):
                where = f"{path}: frames[{name!r}][{k}]"
                place = "center" if hands else "box"
                try:
                    joints = np.asarray(h["joints_uvd"], dtype=np.float64)
                    at = np.asarray(h[place], dtype=np.float64)
                    visible = np.asarray(h.get("visible", [True] * len(joints)), dtype=bool)
                    side = str(h["handedness"]) if hands else ""
                except (KeyError, TypeError, ValueError) as err:
                    raise ValueError(f"{where}: {err}") from None
                size = 3 if hands else 4
                if joints.shape != (self.spec.num_joints, C) or at.shape != (size,) or visible.shape != (len(joints),):
                    raise ValueError(f"{where}: joints_uvd must be ({self.spec.num_joints}, {C}), {place} ({size},), "
                                     f"visible ({self.spec.num_joints},); got {joints.shape}, {at.shape}, "
                                     f"{visible.shape}")
                if not np.all(np.isfinite(at)) or (not hands and (at[2] <= at[0] or at[3] <= at[1])):
                    raise ValueError(f"{where}: {place} {at.tolist()} is not a finite, non-empty {place}")
                if hands and side not in ("left", "right"):
                    raise ValueError(f"{where}: handedness must be 'left' or 'right', got {side!r}")
                if hands:
                    self.other_hands[row[name]].append(OtherHand(joints, visible, at, side))
                else:
                    self.other_people[row[name]].append(OtherPerson(joints, visible, at))
        self.labelled_hand = record.get("labelled_hand") if hands else None

    # ------------------------------------------------------------------ priors
    def _attach_priors(self, centers: PathLike | None, boxes: PathLike | None, label_priors: bool) -> None:
        if centers is None and boxes is None:
            centers, boxes = self._find(self.center_files), self._find(self.box_files)
        sources = []
        if centers is not None:
            self.centers = self._select_rows(Path(centers), read_centers(centers))
            sources.append(str(centers))
        if boxes is not None:
            self.boxes = self._select_rows(Path(boxes), read_boxes(boxes))
            sources.append(str(boxes))
        hand = self.spec.kind == "hand"
        needed = self.centers if hand else self.boxes
        if needed is None and label_priors and self.joints_uvd is not None:
            if hand:
                self.centers = priors.center_from_joints(self.joints_uvd)
            else:
                self.boxes = priors.box_from_joints(self.joints_uvd, self.spec.box_margin or 0.0,
                                                    image_size=self.spec.image_size)
            sources.append("labels")
        self.prior_source = ", ".join(sources) or "none"

    def _find(self, patterns: tuple[str, ...]) -> Path | None:
        for pattern in patterns:
            candidate = self.root / pattern.format(split=self.split, self=self)
            if candidate.is_file():
                return candidate
        return None

    def _select_rows(self, path: Path, values: np.ndarray) -> np.ndarray:
        """Prior rows for the frames: the file covers the frames, or the full list they came from."""
        if len(values) == len(self):
            return values
        if self._source_index is not None and len(values) == self._source_count:
            return values[self._source_index]
        full = f" (or {self._source_count} before selection)" if self._source_count is not None else ""
        raise ValueError(f"{path}: has {len(values)} entries, but {self.spec.name} '{self.split}' has "
                         f"{len(self)} frames{full}")
