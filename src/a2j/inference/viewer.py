"""A 3D viewer of predictions with Rerun (``pip install 'a2j[viewer]'``): ``a2j predict … --rerun FILE.rrd``,
``a2j live … --rerun [FILE.rrd]`` (no file: the viewer is spawned).

Per frame (timeline ``frame``), entities:

- ``world/camera`` — the pinhole (the frame's intrinsics; ``camera_xyz`` RDF for y-down cameras,
  RUF for y-up ones such as NYU and ITOP, whose ``fy`` is negative), and under it, in image pixels:
  ``world/camera/depth`` (the depth image), ``world/camera/skeleton`` (2D joints, connected by the
  skeleton through an annotation context), ``world/camera/anchors`` (the informative anchors of
  the chosen joint, radius growing with the weight);
- ``world/skeleton`` — the 3D joints in camera coordinates, millimetres (a2j's ``joints_xyz``
  converted to mm), connected like the 2D ones;
- ``world/points`` — the point cloud of the crop (its valid pixels, within the cube for hands), mm.

2D-only models (K2HPD) and frames without intrinsics log the image entities only.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from a2j.camera import Intrinsics, uvd_to_xyz
from a2j.data.specs import MM_PER_UNIT

if TYPE_CHECKING:
    from a2j.data.specs import DatasetSpec
    from a2j.inference.prediction import Prediction

__all__ = ["RerunViewer", "MAX_POINTS", "can_spawn_viewer", "check_target"]

MAX_POINTS = 20_000  # point cloud subsampled to at most this many points per frame


def can_spawn_viewer() -> bool:
    """Whether a viewer window can open here: on Linux only with an X11 or Wayland display."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def check_target(path: str | Path | None) -> None:
    """ValueError (one line, before any work) when ``--rerun`` has no file and no viewer can be spawned here."""
    if path is None and not can_spawn_viewer():
        raise ValueError("--rerun without a file spawns a viewer window, and this machine has no display "
                         "(DISPLAY and WAYLAND_DISPLAY are unset): give --rerun FILE.rrd and open the file "
                         "with `rerun FILE.rrd` where there is a screen")


def _import_rerun():
    try:
        import rerun as rr
    except ImportError as err:
        # a missing optional package is the machine's state, not bad input (exit 1, like OSError)
        raise OSError("the 3D viewer needs the Rerun SDK: pip install 'a2j[viewer]' (rerun-sdk)") from err
    return rr


class RerunViewer:
    """Log predictions to a Rerun recording: a ``.rrd`` file (``path``) or a spawned viewer (``path=None``).

    ``joint``: index of the joint whose informative anchors are shown. Use as a context manager or
    call :meth:`close` so that the file is complete.
    """

    def __init__(self, spec: DatasetSpec, *, path: str | Path | None = None, joint: int = 0,
                 application_id: str = "a2j") -> None:
        rr = self.rr = _import_rerun()
        self.spec, self.joint = spec, joint
        self.path = None if path is None else Path(path)
        self.rec = rr.RecordingStream(application_id)
        if self.path is not None:
            if self.path.is_dir():
                raise ValueError(f"--rerun {self.path}: is a folder; give a file name ending in .rrd")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(self.path))
        else:
            check_target(None)
            self.rec.spawn()
        names = [rr.AnnotationInfo(id=j, label=name) for j, name in enumerate(spec.joint_names)]
        context = rr.AnnotationContext([rr.ClassDescription(
            info=rr.AnnotationInfo(id=0, label=spec.name), keypoint_annotations=names,
            keypoint_connections=[tuple(e) for e in spec.skeleton])])
        self.rec.log("world", context, static=True)
        self._index = 0

    def __enter__(self) -> RerunViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Flush everything to the file / viewer."""
        self.rec.flush()
        self.rec.disconnect()

    def log(self, depth: np.ndarray, result: Prediction, intrinsics: Intrinsics | None = None,
            index: int | None = None) -> None:
        """One frame: depth (H, W) in the model's unit, its prediction, the intrinsics used (default: the spec's)."""
        rr, rec, spec = self.rr, self.rec, self.spec
        index = self._index if index is None else index
        self._index = index + 1
        rec.set_time("frame", sequence=index)
        intr = intrinsics or spec.intrinsics
        h, w = depth.shape
        meter = {"mm": 1000.0, "m": 1.0}.get(spec.depth_unit)
        if intr is not None:
            rec.log("world/camera", rr.Pinhole(
                focal_length=[intr.fx, abs(intr.fy)], principal_point=[intr.cx, intr.cy], resolution=[w, h],
                camera_xyz=rr.ViewCoordinates.RDF if intr.fy > 0 else rr.ViewCoordinates.RUF))
        image = rr.DepthImage(depth.astype(np.float32), meter=meter) if meter else rr.DepthImage(depth)
        rec.log("world/camera/depth", image)
        k = len(result.joints_uvd)
        rec.log("world/camera/skeleton", rr.Points2D(result.joints_uvd[:, :2], class_ids=0, keypoint_ids=range(k),
                                                      radii=3.0))
        uv, weight = result.anchors_of(self.joint)
        rec.log("world/camera/anchors", rr.Points2D(uv, radii=1.0 + 6.0 * np.sqrt(weight / max(weight.max(), 1e-9))
                                                    if len(weight) else 1.0, colors=[255, 200, 0]))
        scale = MM_PER_UNIT.get(spec.depth_unit)
        if result.joints_xyz is None or intr is None or scale is None:
            return
        rec.log("world/skeleton", rr.Points3D(result.joints_xyz * scale, class_ids=0, keypoint_ids=range(k),
                                              radii=4.0))
        rec.log("world/points", rr.Points3D(self._crop_points(depth, result, intr) * scale, radii=1.0,
                                            colors=[150, 150, 150]))

    def _crop_points(self, depth: np.ndarray, result: Prediction, intr: Intrinsics) -> np.ndarray:
        """(N, 3) camera coordinates (depth unit) of the crop box's valid pixels (hands: within the cube)."""
        c = result.crop
        h, w = depth.shape
        x0, y0 = max(int(np.floor(c.x0)), 0), max(int(np.floor(c.y0)), 0)
        x1, y1 = min(int(np.ceil(c.x1)), w), min(int(np.ceil(c.y1)), h)
        patch = depth[y0:y1, x0:x1]
        keep = np.isfinite(patch) & (patch > 0)
        if self.spec.kind == "hand" and self.spec.cube_depth:
            keep &= np.abs(patch - c.center_depth) < self.spec.cube_depth
        v, u = np.nonzero(keep)
        if len(u) > MAX_POINTS:  # even subsampling keeps the shape
            step = int(np.ceil(len(u) / MAX_POINTS))
            u, v = u[::step], v[::step]
        uvd = np.column_stack([u + x0, v + y0, patch[v, u]]).astype(np.float64)
        return uvd_to_xyz(uvd, intr)
