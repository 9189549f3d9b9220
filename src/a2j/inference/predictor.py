"""`a2j.Predictor`: a trained A2J applied to a user's own depth frames.

    >>> from a2j import Predictor
    >>> p = Predictor("nyu.safetensors")
    >>> result = p.predict(depth)                 # (H, W) in mm; centre found automatically
    >>> result.joints_uvd, result.joints_xyz      # (K, 3) image px + mm, (K, 3) camera mm

Per frame: check the depth unit → localisation prior (given, or ``a2j.data.priors``' automatic
one: the nearest object for hands, the foreground box for bodies) → crop → a runner of
``a2j.runtime.runners`` (network + in-graph decoding) → the codec maps the joints back to image
pixels, then camera coordinates, and picks the informative anchors (weight > 0.02).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from a2j.camera import Intrinsics, uvd_to_xyz
from a2j.checkpoint import open_model_file, preprocessing_of
from a2j.codec import A2JCodec, joint_confidence
from a2j.data.crop import CropInfo, crop_matrix, prepare_input, warp_depth
from a2j.data.priors import NoPriorError, detect_prior, detect_priors
from a2j.data.readers.files import finite_depth
from a2j.data.specs import DatasetSpec
from a2j.inference.plausible import implausibility
from a2j.inference.prediction import PRESENCE_THRESHOLD, Prediction, one_object
from a2j.runtime.runner import run_batched
from a2j.runtime.runners import backend_for, open_runner

__all__ = ["Predictor", "Prediction", "PRESENCE_THRESHOLD", "backend_for", "check_depth_units", "candidates"]

# Plausible median depth of a scene per depth unit: outside it, the frame is in another unit.
_UNIT_RANGE = {"mm": (40.0, 20000.0), "m": (0.04, 20.0), "uint8": (0.0, 255.0)}
_UNIT_HINT = {"mm": "millimetres", "m": "metres", "uint8": "8-bit depth (0-255)"}
_UNIT_MAX = {"mm": 1e6, "m": 1e3, "uint8": 255.0}  # no single pixel of a frame in that unit exceeds this
_UNIT_SAMPLES = 5000
# Fraction of the crop that must hold the object (valid depth, within the cube for hands).
_MIN_OBJECT_FRACTION = 0.005
def check_depth_units(depth: np.ndarray, spec: DatasetSpec, name: str = "frame") -> np.ndarray:
    """Raise ValueError when ``depth`` (H, W) is empty or not in ``spec.depth_unit``; returns the valid mask."""
    if depth.ndim != 2:
        raise ValueError(f"{name}: expected an (H, W) depth frame, got shape {depth.shape}")
    if min(depth.shape) < 16:  # no hand or body fits; a crop of it would still give a (meaningless) pose
        raise ValueError(f"{name}: frame {depth.shape[1]}x{depth.shape[0]} is too small (at least 16x16 pixels)")
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        raise ValueError(f"{name}: the frame holds no depth (all pixels 0 or invalid)")
    lo, hi = _UNIT_RANGE[spec.depth_unit]
    # the median of a regular sample of about 5,000 pixels: units lie orders of magnitude apart, so
    # the sample tells them apart at a small part of the cost (every 7th pixel of a 640x480 frame)
    step = max(1, int(np.sqrt(depth.size / _UNIT_SAMPLES)))
    sample = depth[::step, ::step][valid[::step, ::step]]
    median = float(np.median(sample if sample.size else depth[valid]))
    unit = _UNIT_HINT[spec.depth_unit]
    largest = float(np.max(depth, where=valid, initial=-np.inf))
    if lo <= median <= hi and largest > _UNIT_MAX[spec.depth_unit]:  # name what is wrong: the maximum
        raise ValueError(f"{name}: maximum depth {largest:g} is implausible in {unit} (at most "
                         f"{_UNIT_MAX[spec.depth_unit]:g}; median {median:g}); the frame holds values no sensor gives")
    if not lo <= median <= hi:
        guess = next((_UNIT_HINT[u] for u, (a, b) in _UNIT_RANGE.items() if u != spec.depth_unit and a <= median <= b),
                     "another unit")
        raise ValueError(
            f"{name}: median depth {median:g} is implausible in {unit} (expected {lo:g}..{hi:g}); the frame "
            f"looks like {guess}. The {spec.name} model expects {unit}: rescale it (CLI: --depth-scale)"
        )
    return valid


#: Candidates beyond ``max_hands`` that :meth:`Predictor.predict_hands` runs the network on.
SPARE_CANDIDATES = 2


def candidates(max_hands: int) -> int:
    """How many whole-frame candidates a search for ``max_hands`` hands takes: ``SPARE_CANDIDATES`` more
    when there are several (a forearm or a ball nearer than a hand takes a candidate), else the one."""
    return max_hands + SPARE_CANDIDATES if max_hands > 1 else 1


class Predictor:
    """Run a trained A2J on depth frames.

    ``checkpoint``: an a2j ``.safetensors``, a Lightning ``.ckpt`` or an authors' ``.pth`` (backend
    "torch"), an exported ``.onnx`` ("onnxruntime"), TorchScript ``.pt`` ("torchscript") or OpenVINO
    ``.xml`` ("openvino"); the default "native" picks the backend from the file (:func:`backend_for`);
    "auto" probes the runtimes for a PyTorch checkpoint and keeps the fastest within the accuracy
    rule; any other name of :mod:`a2j.runtime.registry` runs a PyTorch checkpoint converted to it.
    ``dataset`` is needed only for the authors' files. ``threshold``: informative-anchor weight.
    ``data``: the spec of the frames to come (e.g. a reader's, at test time): joints and camera
    from it, crop and normalisation from the checkpoint; default: all from the checkpoint.
    ``device``: "auto" (CUDA when available), "cpu", "cuda:1", ...
    ``presence_threshold``: the presence score at or above which a crop holds a hand (person), for a
    model with a presence head (``Prediction.present``).
    """

    def __init__(self, checkpoint: str | Path, device: str = "auto", backend: str = "native", *,
                 dataset: str | None = None, threshold: float = 0.02, batch_size: int = 16,
                 threads: int | None = None, data: DatasetSpec | None = None, strict_camera: bool = False,
                 warn: Callable[[str], None] | None = None, presence_threshold: float = PRESENCE_THRESHOLD) -> None:
        file = open_model_file(checkpoint)
        # a frame of another size than the training camera's, without its intrinsics: warned once
        # (``warn``, default standard error), or refused under ``strict_camera``
        self.strict_camera = strict_camera
        self._warn = warn or (lambda text: print(f"warning: {text}", file=sys.stderr))
        self._camera_warned = False
        self.path = file.path
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.threshold = threshold
        if not 0.0 <= presence_threshold <= 1.0:
            raise ValueError(f"--presence-threshold must lie in [0, 1], got {presence_threshold}")
        self.presence_threshold = float(presence_threshold)
        self.batch_size = max(1, int(batch_size))
        self.last_timing: dict[str, float] = {}
        self._find_s = 0.0
        runner, meta, self.spec = open_runner(file, backend, dataset=dataset, data=data, device=self.device,
                                              threads=threads)
        self._run = runner.fn
        self.backend = runner.name
        self.metadata = meta
        self.mode = preprocessing_of(meta)
        self.codec = A2JCodec(self.spec.input_size)
        # One blank crop through the network now (also a warm-up): a graph that disagrees with its
        # metadata is refused before any output is written.
        size = self.spec.input_size
        try:
            outputs = self._run(np.zeros((1, 1, size, size), np.float32))
        except Exception as err:
            if not runner.from_file:
                raise  # a2j's own network code failed: a bug, with its traceback
            # the graph came from the file: a changed byte can leave it loadable but unrunnable
            raise ValueError(f"{self.path}: its {runner.name} graph fails on a blank (1, 1, {size}, {size}) crop "
                             f"({str(err).strip().splitlines()[0][:300]}); the file is corrupt or was not "
                             "written by a2j export") from err
        self._check_outputs(*outputs)

    @property
    def has_presence(self) -> bool:
        """Whether the model has a presence head (``model.presence`` in its metadata)."""
        return bool((self.metadata.get("model") or {}).get("presence"))

    @property
    def knows_left_hands(self) -> bool:
        """Whether the presence head was taught mirrored hands as no hand (``loss.mirror_negatives`` > 0
        in the training config the checkpoint carries): only then can it tell which view of a crop, as
        it is or mirrored, shows a right hand, and :meth:`predict_hands` looks at both."""
        loss = ((self.metadata.get("config") or {}).get("loss") or {})
        return self.has_presence and self.spec.kind == "hand" and float(loss.get("mirror_negatives") or 0) > 0

    @property
    def anchors(self) -> np.ndarray:
        """The anchors (A, 2) as (u, v) crop pixels."""
        return self.codec.anchors

    # ------------------------------------------------------------------ network
    def run_crops(self, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Network + decoding on normalised crops (B, 1, S, S) -> joints (B, K, 3|2) crop coords, weights
        (B, A, K), presence (B,) (NaN without a presence head), joint spread (B, K) crop px (NaN for a
        file exported before it; :func:`a2j.codec.joint_spread`)."""
        outputs = run_batched(self._run, crops, self.batch_size)
        self._check_outputs(*outputs)
        return outputs

    def _check_outputs(self, joints: np.ndarray, weights: np.ndarray, presence: np.ndarray,
                       spread: np.ndarray) -> None:
        """The network must give what its metadata describes (an exported file's graph and its JSON
        could disagree): K joints with 3 (3D) or 2 (2D) coordinates, A = len(anchors) weights."""
        k, c = self.spec.num_joints, 2 if self.spec.is_2d else 3
        if joints.shape[1:] != (k, c) or weights.shape[1:] != (len(self.anchors), k):
            raise ValueError(
                f"{self.path}: the network gives joints {tuple(joints.shape[1:])} and anchor weights "
                f"{tuple(weights.shape[1:])} per crop, but its metadata describes ({k}, {c}) and "
                f"({len(self.anchors)}, {k}) (field 'num_joints' / 'depth' / 'input_size')"
            )
        # Finite crops in, so NaN/inf out means the weights (e.g. of an exported file, whose tensors
        # are not checked when read) are corrupt; the blank warm-up crop catches it at load time.
        if not (np.isfinite(joints).all() and np.isfinite(weights).all()):
            raise ValueError(f"{self.path}: the network gives NaN or infinite outputs; its weights are corrupt")
        if self.has_presence and not (np.isfinite(presence).all() and ((presence >= 0) & (presence <= 1)).all()):
            raise ValueError(f"{self.path}: the presence head gives scores outside [0, 1]; its weights are corrupt")
        usable = np.isnan(spread).all() or (np.isfinite(spread) & (spread >= 0)).all()
        if spread.shape != joints.shape[:2] or not usable:
            raise ValueError(f"{self.path}: the joint spread output is not (B, K) distances; the graph is not a2j's")

    # ------------------------------------------------------------------ frames
    def check_frame(self, depth: np.ndarray, *, intrinsics: Intrinsics | None = None,
                    name: str = "frame") -> np.ndarray:
        """A frame (H, W) as every crop reads it: float32, each NaN/inf 0 (no measurement, as in every
        reader). Raises ValueError naming ``name`` when it is not depth in the model's unit; without
        ``intrinsics``, a frame of another size than the training camera's is warned about once. The
        methods below take ``checked=True`` for a frame from here, so that a frame cropped many times
        (several hands, a tracker's crops and searches) is checked once."""
        depth = finite_depth(depth)
        check_depth_units(depth, self.spec, name)
        if intrinsics is None:
            self._check_camera(depth.shape, name)
        return depth

    def prepare(self, depth: np.ndarray, *, intrinsics: Intrinsics | None = None, center: np.ndarray | None = None,
                box: np.ndarray | None = None, name: str = "frame",
                checked: bool = False) -> tuple[np.ndarray, CropInfo, np.ndarray]:
        """One frame -> (normalised crop (S, S) float32, CropInfo, prior used (3,) or (4,))."""
        spec = self.spec
        if not checked:
            depth = self.check_frame(depth, intrinsics=intrinsics, name=name)
        intr = intrinsics or spec.intrinsics
        if spec.kind == "hand" and box is not None and center is None:
            raise ValueError(f"{name}: the {spec.name} model crops around a centre (u, v, d), not a box")
        if spec.kind == "body" and center is not None and box is None:
            raise ValueError(f"{name}: the {spec.name} model crops a box (x0, y0, x1, y1), not a centre")
        given = center if spec.kind == "hand" else box
        prior = np.asarray(given, np.float64) if given is not None else self.find(depth, intrinsics=intr, name=name,
                                                                               checked=True)
        try:
            image, crop = prepare_input(depth, spec, prior, intrinsics=intr, mode=self.mode)
        except ValueError as err:  # a2j.data.crop names the dataset; the user needs the frame too
            raise ValueError(f"{name}: {err}") from err
        self._check_object(depth, crop, name)
        return image, crop, prior

    def _check_camera(self, shape: tuple[int, ...], name: str) -> None:
        """A frame whose size is not the training camera's, cropped with that camera's intrinsics, gets a
        crop of the wrong size and a wrong pose: say so once (refuse under ``strict_camera``)."""
        size = self.spec.image_size
        if not size or self.spec.intrinsics is None or (shape[1], shape[0]) == tuple(size):
            return
        text = (f"{name}: the frame is {shape[1]}x{shape[0]}, but the model's training camera is {size[0]}x{size[1]} "
                "and no intrinsics were given, so the crop uses that camera's: give the frames' own "
                "(--intrinsics FX,FY,CX,CY)")
        if self.strict_camera:
            raise ValueError(text + "; refused under --strict")
        if not self._camera_warned:
            self._camera_warned = True
            self._warn(text)

    def find(self, depth: np.ndarray, *, intrinsics: Intrinsics | None = None, name: str = "frame",
             checked: bool = False) -> np.ndarray:
        """The automatic prior of a frame (H, W): hands the centre (3,) of the nearest hand, searched on every
        ``detection_step``-th pixel; bodies the foreground box (4,). ``NoPriorError`` when there is none.
        ``checked``: the depth is already finite and in the model's unit."""
        spec = self.spec
        if not checked:
            depth = finite_depth(depth)
            check_depth_units(depth, spec, name)
        t0 = time.perf_counter()
        try:
            return detect_prior(depth, spec, intrinsics, name=name)
        finally:
            self._find_s += time.perf_counter() - t0

    def find_all(self, depth: np.ndarray, *, intrinsics: Intrinsics | None = None, max_hands: int = 1,
                 name: str = "frame", checked: bool = False) -> list[np.ndarray]:
        """Up to ``max_hands`` automatic priors of a frame (H, W), nearest first: hand centres
        (:func:`a2j.data.priors.auto_centers`) or people's boxes (:func:`a2j.data.boxes.auto_boxes`).
        [] when there is none."""
        if not checked:
            depth = self.check_frame(depth, intrinsics=intrinsics, name=name)
        t0 = time.perf_counter()
        try:
            return detect_priors(depth, self.spec, intrinsics, max_objects=max_hands, name=name)
        except NoPriorError:
            return []
        finally:
            self._find_s += time.perf_counter() - t0

    def predict_hands(self, depth: np.ndarray, *, intrinsics: Intrinsics | None = None, max_hands: int = 2,
                      name: str = "frame", priors: Sequence[np.ndarray] | None = None,
                      checked: bool = False) -> list[Prediction]:
        """Every hand of a frame (H, W), up to ``max_hands``, nearest first: the candidates of
        :meth:`find_all` (``SPARE_CANDIDATES`` more than ``max_hands`` when there are several, since a
        forearm or a ball nearer than a hand takes a candidate; or ``priors``), run as one batch. With a
        presence head taught mirrored hands (:attr:`knows_left_hands`) each candidate also runs mirrored
        left to right, and keeps the view the head scores higher: the datasets label right hands, and a
        left hand seen in a mirror is one (its joints are mapped back, ``Prediction.mirrored``). A
        candidate is kept when the presence head (if the model has one) says it is a hand, and -- after
        the first -- when its pose is plausible and is not of a hand (person) kept before it
        (:func:`a2j.inference.prediction.one_object`). A body model counts people."""
        self._find_s = 0.0
        if not checked:
            depth = self.check_frame(depth, intrinsics=intrinsics, name=name)
        wanted = candidates(max_hands)
        found = list(priors) if priors is not None else self.find_all(depth, intrinsics=intrinsics,
                                                                     max_hands=wanted, name=name, checked=True)
        if not found:
            return []
        key = "centers" if self.spec.kind == "hand" else "boxes"
        find_s = self._find_s
        views = 2 if self.knows_left_hands else 1
        results = self.predict_batch([depth] * len(found) * views, intrinsics=intrinsics,
                                     names=[name] * len(found) * views, mirror=[False] * len(found) + [True] * (
                                         len(found) * (views - 1)), checked=True, **{key: found * views})
        if views == 2:  # per candidate the view the presence head scores higher
            n = len(found)
            results = [max(results[k], results[k + n], key=lambda r: r.presence) for k in range(n)]
        # one frame: its timing is the sum over its crops, and the search that found them
        self.last_timing = {k: v * len(found) * views for k, v in self.last_timing.items()}
        self.last_timing["find_ms"] += 1000 * find_s
        intr = intrinsics or self.spec.intrinsics
        kept: list[Prediction] = []
        for k, result in enumerate(results):
            if not result.present or (k and not result.plausible):
                continue
            if any(one_object(result, h, self.spec, intr) for h in kept):
                continue
            kept.append(result)
        return kept[:max_hands]

    def _check_object(self, depth: np.ndarray, crop: CropInfo, name: str) -> None:
        """A crop with (almost) nothing in range would give a pose of noise: refuse it."""
        raw = warp_depth(depth, crop_matrix(crop), crop.size)
        inside = raw > 0
        if self.spec.kind == "hand":
            inside &= np.abs(raw - crop.center_depth) < self.spec.cube_depth
        fraction = float(inside.mean())
        if fraction < _MIN_OBJECT_FRACTION:
            where = (f"within ±{self.spec.cube_depth:g} of depth {crop.center_depth:g}" if self.spec.kind == "hand"
                     else "with valid depth")
            raise NoPriorError(f"{name}: no object in range: only {100 * fraction:.2f}% of the crop box "
                             f"{[round(v, 1) for v in (crop.x0, crop.y0, crop.x1, crop.y1)]} is {where}")

    def predict(self, depth: np.ndarray, *, intrinsics: Intrinsics | None = None, center: np.ndarray | None = None,
                box: np.ndarray | None = None, name: str = "frame", mirror: bool = False,
                checked: bool = False) -> Prediction | list[Prediction]:
        """(H, W) depth -> Prediction; (N, H, W) -> list (then ``center`` (N, 3) / ``box`` (N, 4));
        ``mirror``: the network sees the crop mirrored left to right (a left hand for a right-hand model);
        ``checked``: the frame comes from :meth:`check_frame`."""
        depth = np.asarray(depth)
        if depth.ndim == 3:
            n = len(depth)
            return self.predict_batch(list(depth), intrinsics=intrinsics, centers=center, boxes=box,
                                      names=[f"{name}_{i:06d}" for i in range(n)], mirror=[mirror] * n,
                                      checked=checked)
        return self.predict_batch([depth], intrinsics=intrinsics, centers=None if center is None else [center],
                                  boxes=None if box is None else [box], names=[name], mirror=[mirror],
                                  checked=checked)[0]

    def predict_batch(self, depths: Sequence[np.ndarray], *, intrinsics: Intrinsics | None = None,
                      centers: Sequence | np.ndarray | None = None, boxes: Sequence | np.ndarray | None = None,
                      names: Sequence[str] | None = None, mirror: Sequence[bool] | None = None,
                      checked: bool = False) -> list[Prediction]:
        """Many frames (each (H, W)); priors per frame or found automatically; the network runs batched.
        ``mirror`` (per frame): the crop goes through the network mirrored left to right, and its joints
        (crop u -> S - 1 - u, as the columns flip) and anchor weights are mapped back."""
        n = len(depths)
        names = list(names) if names is not None else [f"frame_{i:06d}" for i in range(n)]
        for what, given in (("centers", centers), ("boxes", boxes)):
            if given is not None and len(given) != n:
                raise ValueError(f"predict_batch: {len(given)} {what} for {n} frames")
        t0 = time.perf_counter()
        self._find_s = 0.0
        prepared = [self.prepare(d, intrinsics=intrinsics, name=names[i],
                                 center=None if centers is None else centers[i],
                                 box=None if boxes is None else boxes[i], checked=checked)
                    for i, d in enumerate(depths)]
        t1 = time.perf_counter()
        crops = np.stack([p[0] for p in prepared])[:, None]
        flip = np.zeros(n, dtype=bool) if mirror is None else np.asarray(mirror, dtype=bool)
        if flip.any():
            crops[flip] = crops[flip][..., ::-1]
        joints_crop, weights, presence, spread = self.run_crops(crops)
        if flip.any():
            joints_crop, weights = joints_crop.copy(), weights.copy()
            joints_crop[flip, :, 0] = (self.spec.input_size - 1) - joints_crop[flip, :, 0]
            weights[flip] = weights[flip][:, self._mirror_anchors]
        t2 = time.perf_counter()
        # per-frame means of this call: prior + crop, and network + decoding
        self.last_timing = {"find_ms": 1000 * self._find_s / max(n, 1),
                            "crop_ms": 1000 * (t1 - t0 - self._find_s) / max(n, 1),
                            "forward_decode_ms": 1000 * (t2 - t1) / max(n, 1)}
        results = self._results(names, prepared, joints_crop, weights, presence, spread, intrinsics)
        for result, flipped in zip(results, flip, strict=True):
            result.mirrored = bool(flipped)
        return results

    @functools.cached_property
    def _mirror_anchors(self) -> np.ndarray:
        """(A,) the anchor each anchor is mirrored onto (crop u -> S - 1 - u): weights of a mirrored crop
        taken in this order are the crop's own."""
        a = self.anchors
        mirror = np.stack([(self.spec.input_size - 1) - a[:, 0], a[:, 1]], axis=1)
        return np.argmin(((mirror[:, None] - a[None]) ** 2).sum(-1), axis=1)

    def _results(self, names: Sequence[str], prepared: Sequence[tuple[np.ndarray, CropInfo, np.ndarray]],
                 joints_crop: np.ndarray, weights: np.ndarray, presence: np.ndarray, spread: np.ndarray,
                 intrinsics: Intrinsics | None) -> list[Prediction]:
        """Network outputs joints_crop (B, K, 3|2), weights (B, A, K), presence (B,), spread (B, K) -> one
        Prediction per frame."""
        rows = np.stack([p[1].to_array() for p in prepared])                         # (B, 6)
        joints_uvd = self.codec.decode(joints_crop, rows)                            # (B, K, C)
        intr = intrinsics or self.spec.intrinsics
        xyz = uvd_to_xyz(joints_uvd, intr) if joints_uvd.shape[-1] == 3 and intr is not None else None
        anchors = self.codec.informative(weights, rows, self.threshold)
        confidence = joint_confidence(spread)                                        # (B, K), NaN: none
        return [Prediction(
            name=name, joints_uvd=joints_uvd[b], joints_xyz=None if xyz is None else xyz[b],
            joints_crop=joints_crop[b], crop=prepared[b][1], prior=prepared[b][2], anchor_joint=anchors[b].joint,
            anchor_uv=anchors[b].uv, anchor_weight=anchors[b].weight, threshold=self.threshold,
            implausible=implausibility(joints_crop[b], joints_uvd[b], prepared[b][1], self.spec),
            presence=None if np.isnan(presence[b]) else float(presence[b]), presence_threshold=self.presence_threshold,
            joint_confidence=None if np.isnan(confidence[b]).any() else confidence[b],
        ) for b, name in enumerate(names)]
