"""`a2j benchmark people`: several people per frame for a body model, against the labels of a split
that shows two (``a2j synth --two-people``).

Each frame goes through :meth:`Predictor.predict_hands` as ``a2j predict --max-hands`` runs it: the
people's boxes found on the whole frame (:func:`a2j.data.boxes.auto_boxes`), each cropped and run
through the network. A pose is on a labelled person when the midpoint of its joints lies inside that
person's box; each person takes the nearest such pose. On the frames that show two people:

- ``boxes_found``: the share of labelled people with a detected box (without margin) overlapping their
  pixels' box by IoU ≥ 0.5 (the detector alone);
- ``both_found``: the share of frames with a pose on each of the two;
- ``first_error_mm`` / ``second_error_mm``: the mean 3D joint error of the label files' person and of
  the second one, and ``first_map`` / ``second_map`` the share of their joints within 10 cm (ITOP's
  mAP); a person without a pose counts as missed, not in the error;
- with ``alone`` (the same split rendered without the second person, ``a2j synth`` with the same seed
  and no ``--two-people``): ``alone_error_mm`` and ``alone_map``, the first person's figures on those
  frames, so that what the second person costs the first is the difference;
- ``fps``: frames per second of the whole frame's work (finding, crops, network), at batch 1.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from a2j.camera import uvd_to_xyz
from a2j.data.boxes import auto_boxes, box_iou
from a2j.data.priors import center_from_joints
from a2j.data.readers import open_dataset
from a2j.data.specs import MM_PER_UNIT
from a2j.inference.prediction import Prediction
from a2j.inference.predictor import Predictor

__all__ = ["PeopleBenchmarkSettings", "people_benchmark", "format_people"]

_MAP_MM = 100.0


@dataclass(frozen=True)
class PeopleBenchmarkSettings:
    """What ``a2j benchmark people`` measures (its options, parsed by ``a2j.cli.benchmark``)."""

    checkpoint: str
    data_root: str
    dataset: str
    split: str = "test"
    alone: str | None = None    # the same split without the second person
    backend: str = "native"
    threads: int = 1
    frames: int | None = None   # the first N frames of the split (None: all)
    max_hands: int = 2


def _inside(pose: Prediction, box: np.ndarray) -> bool:
    u, v = center_from_joints(pose.joints_uvd)[:2]
    return bool(box[0] <= u < box[2] and box[1] <= v < box[3])


def _errors(pose: Prediction | None, truth_uvd: np.ndarray, intr, scale: float) -> np.ndarray | None:
    """(K,) per-joint 3D error (mm) of ``pose`` against the labels, None without a pose."""
    if pose is None:
        return None
    return np.linalg.norm(uvd_to_xyz(pose.joints_uvd, intr) - uvd_to_xyz(truth_uvd, intr), axis=-1) * scale


def _pose_on(people: list[Prediction], box: np.ndarray) -> Prediction | None:
    on = [p for p in people if _inside(p, box)]
    middle = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
    return min(on, key=lambda p: float(np.linalg.norm(center_from_joints(p.joints_uvd)[:2] - middle)), default=None)


def _figures(errors: list[np.ndarray | None]) -> tuple[float | None, float | None]:
    """Mean error (mm) over the found, and the share of all joints within 10 cm (a miss: none)."""
    found = [e for e in errors if e is not None]
    if not errors:
        return None, None
    within = sum(int((e < _MAP_MM).sum()) for e in found)
    joints = len(errors) * (len(found[0]) if found else 1)
    return (round(float(np.mean([e.mean() for e in found])), 2) if found else None), round(within / joints, 4)


def people_benchmark(settings: PeopleBenchmarkSettings, log: Callable[[str], None] = print) -> dict:
    """The figures of the module docstring, as one row."""
    torch.set_num_threads(settings.threads)
    reader = open_dataset(settings.dataset, settings.data_root, settings.split)
    spec = reader.spec
    if spec.kind != "body" or spec.intrinsics is None or spec.is_2d or reader.joints_uvd is None:
        raise ValueError(f"{settings.data_root}: a2j benchmark people needs a labelled 3D body split with a camera "
                         f"(ITOP); {spec.name} is not one (for hands: a2j benchmark live on a2j synth --two-hands)")
    n = len(reader) if settings.frames is None else min(int(settings.frames), len(reader))
    pairs = [i for i in range(n) if reader.other_people[i]]
    if not pairs:
        raise ValueError(f"{settings.data_root}: no frame of {spec.name} '{settings.split}' shows a second person "
                         "(render one with a2j synth --two-people F)")
    alone = None if settings.alone is None else open_dataset(settings.dataset, settings.alone, settings.split)
    if alone is not None and (len(alone) < n or not np.array_equal(alone.joints_uvd[:n], reader.joints_uvd[:n])):
        raise ValueError(f"--alone {settings.alone}: not the same frames as {settings.data_root} (render it with the "
                         "same seed and frame count, without --two-people)")
    predictor = Predictor(settings.checkpoint, device="cpu", backend=settings.backend, threads=settings.threads,
                          data=spec, batch_size=1)
    scale = MM_PER_UNIT[spec.depth_unit]
    intr = spec.intrinsics
    boxes_found, both, first, second, by_itself, seconds = [], [], [], [], [], 0.0
    for i in pairs:
        depth = reader.load_depth(i)
        truths = [(reader.joints_uvd[i], reader.boxes[i]), (reader.other_people[i][0].joints_uvd,
                                                            reader.other_people[i][0].box)]
        t0 = time.perf_counter()
        people = predictor.predict_hands(depth, max_hands=settings.max_hands, name=reader.names[i])
        seconds += time.perf_counter() - t0
        found = auto_boxes(depth, spec, max_people=settings.max_hands, margin=0)  # tight, as the labels' boxes
        boxes_found += [any(box_iou(box, f) >= 0.5 for f in found) for _, box in truths]
        poses = [_pose_on(people, box) for _, box in truths]
        both.append(all(p is not None for p in poses))
        first.append(_errors(poses[0], truths[0][0], intr, scale))
        second.append(_errors(poses[1], truths[1][0], intr, scale))
        if alone is not None:
            own = predictor.predict_hands(alone.load_depth(i), max_hands=1, name=alone.names[i])
            by_itself.append(_errors(_pose_on(own, alone.boxes[i]), alone.joints_uvd[i], intr, scale))
    log(f"{len(pairs)} of the first {n} frames of {settings.data_root} ({settings.dataset} {settings.split}) show two "
        f"people; {predictor.backend} at batch 1, {settings.threads} thread(s), up to {settings.max_hands} people")
    row = {"frames": len(pairs), "fps": round(len(pairs) / seconds, 2),
           "boxes_found": round(float(np.mean(boxes_found)), 4), "both_found": round(float(np.mean(both)), 4)}
    for key, errors in (("first", first), ("second", second), ("alone", by_itself if alone is not None else None)):
        if errors is not None:
            row[f"{key}_error_mm"], row[f"{key}_map"] = _figures(errors)
    return row


_COLUMNS = (("frames", "frames", "{}", 6), ("fps", "FPS", "{:.1f}", 7), ("boxes_found", "boxes", "{:.1%}", 7),
            ("both_found", "both", "{:.1%}", 7), ("first_error_mm", "first mm", "{:.1f}", 9),
            ("first_map", "first mAP", "{:.1%}", 10), ("second_error_mm", "second mm", "{:.1f}", 10),
            ("second_map", "second mAP", "{:.1%}", 11), ("alone_error_mm", "alone mm", "{:.1f}", 9),
            ("alone_map", "alone mAP", "{:.1%}", 10))


def format_people(row: dict) -> str:
    """Fixed-width text table of a :func:`people_benchmark` row."""
    head = " ".join(f"{title:>{w}}" for _, title, _, w in _COLUMNS)
    body = " ".join(f"{'-' if row.get(k) is None else fmt.format(row[k]):>{w}}" for k, _, fmt, w in _COLUMNS)
    return head + "\n" + body
