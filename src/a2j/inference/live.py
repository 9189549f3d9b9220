"""`a2j live`: predict continuously from a depth camera (Intel RealSense through pyrealsense2,
Azure Kinect / Orbbec Femto through pyk4a) or from a folder of frames replayed in order, showing
or saving the overlays, logging to the Rerun viewer, and printing FPS.

A source is an iterator of ``(name, depth (H, W) float32, intrinsics or None)``; depth is in
the model's unit (the RealSense source converts with the device's depth scale). A frame that
could not be read comes as a ``ValueError`` in place of the depth, so that the loop can skip it
and go on (a generator that raised could not).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from a2j.camera import Intrinsics
from a2j.data.frames import list_frames
from a2j.inference.draw import write_png
from a2j.inference.outputs import check_finite, check_plausible, overlay_image, result_names, safe_name

if TYPE_CHECKING:
    from a2j.inference.predictor import Predictor

__all__ = ["folder_source", "realsense_source", "k4a_source", "K4A_DEPTH_MODES", "run_live"]

Frame = tuple[str, np.ndarray | ValueError, Intrinsics | None]
# The model's depth unit in metres, to convert the camera's raw units (RealSense: depth_scale m/unit).
_UNIT_IN_METRES = {"mm": 1e-3, "m": 1.0}


def folder_source(path: str | Path, *, loop: bool = False, png_mode: str = "auto",
                  depth_scale: float = 1.0, unit: str | None = None) -> Iterator[Frame]:
    """Frames of a folder (or file) in sorted order, once or looping; ``depth_scale`` multiplies values.

    ``unit``: the model's depth unit, to refuse 8-bit PNGs for a metric model (see ``FrameRef.load``).
    """
    refs = list_frames([path], png_mode=png_mode, defer_errors=True)  # a broken file comes as its error
    names = result_names(refs)  # a.npy and a.png get distinct names, so their overlays do not collide
    while True:
        for ref, name in zip(refs, names, strict=True):
            try:
                depth: np.ndarray | ValueError = ref.load(unit) * np.float32(depth_scale)
            except ValueError as err:  # unreadable file, 8-bit levels for a metric model
                depth = err
            yield name, depth, None
        if not loop:
            return


def realsense_source(depth_unit: str, *, width: int = 640, height: int = 480, fps: int = 30,
                     serial: str | None = None) -> Iterator[Frame]:
    """Depth frames from a RealSense camera, converted to ``depth_unit``; intrinsics from the stream profile."""
    try:
        import pyrealsense2 as rs
    except ImportError as err:
        # a missing package or device is the machine's state, not bad input (exit 1, like OSError)
        raise OSError("the realsense source needs pyrealsense2: pip install 'a2j[realsense]'") from err
    if depth_unit not in _UNIT_IN_METRES:
        raise ValueError(f"a RealSense camera gives metric depth; a model in {depth_unit!r} cannot use it")
    pipeline, config = rs.pipeline(), rs.config()
    if serial:
        config.enable_device(serial)
    config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
    try:
        profile = pipeline.start(config)
    except RuntimeError as err:
        raise OSError(f"no RealSense camera streaming depth {width}x{height}@{fps} (plugged in? serial "
                      f"{serial or 'any'}): {err}") from err
    try:
        scale = profile.get_device().first_depth_sensor().get_depth_scale() / _UNIT_IN_METRES[depth_unit]
        intr = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        # RealSense image y points down, like ICVL/HANDS2017: positive fy
        intrinsics = Intrinsics(intr.fx, intr.fy, intr.ppx, intr.ppy)
        index = 0
        while True:
            frame = pipeline.wait_for_frames().get_depth_frame()
            if not frame:
                continue
            depth = np.asanyarray(frame.get_data()).astype(np.float32) * np.float32(scale)
            yield f"realsense_{index:06d}", depth, intrinsics
            index += 1
    finally:
        pipeline.stop()


# pyk4a depth modes (Azure Kinect; Orbbec Femto through Orbbec's K4A wrapper): narrow / wide field of view.
K4A_DEPTH_MODES = ("NFOV_UNBINNED", "NFOV_2X2BINNED", "WFOV_2X2BINNED", "WFOV_UNBINNED")


def k4a_source(depth_unit: str, *, depth_mode: str = "NFOV_UNBINNED", fps: int = 30,
               device: int = 0) -> Iterator[Frame]:
    """Depth frames from an Azure Kinect or Orbbec Femto (pyk4a), converted to ``depth_unit``.

    The device gives uint16 millimetres; the intrinsics are the depth camera's own calibration
    (its camera matrix, y down: positive fy). Missing package or SDK, or no device: OSError, one line.
    """
    try:
        import pyk4a
    except ImportError as err:  # also raised when pyk4a is installed but the K4A SDK (libk4a) is not
        raise OSError(f"the k4a source needs pyk4a and the Azure Kinect Sensor SDK: pip install 'a2j[k4a]' "
                      f"({err})") from err
    if depth_unit not in _UNIT_IN_METRES:
        raise ValueError(f"an Azure Kinect gives metric depth; a model in {depth_unit!r} cannot use it")
    if depth_mode not in K4A_DEPTH_MODES:
        raise ValueError(f"--k4a-mode {depth_mode!r}: use one of {', '.join(K4A_DEPTH_MODES)}")
    rates = {5: "FPS_5", 15: "FPS_15", 30: "FPS_30"}
    if fps not in rates:
        raise ValueError(f"--fps {fps}: an Azure Kinect streams at 5, 15 or 30 fps")
    camera = pyk4a.PyK4A(pyk4a.Config(color_resolution=pyk4a.ColorResolution.OFF,
                                      depth_mode=getattr(pyk4a.DepthMode, depth_mode),
                                      camera_fps=getattr(pyk4a.FPS, rates[fps]), synchronized_images_only=False),
                         device_id=device)
    try:
        camera.start()
    except Exception as err:  # pyk4a.K4AException: no device, busy, or the SDK cannot open it
        raise OSError(f"no Azure Kinect / Orbbec Femto device {device} could be opened (plugged in? in use?): "
                      f"{err}") from err
    try:
        k = np.asarray(camera.calibration.get_camera_matrix(pyk4a.CalibrationType.DEPTH), dtype=np.float64)
        intrinsics = Intrinsics(k[0, 0], k[1, 1], k[0, 2], k[1, 2])
        scale = np.float32(1e-3 / _UNIT_IN_METRES[depth_unit])  # device millimetres -> the model's unit
        index = 0
        while True:
            depth = camera.get_capture().depth
            if depth is None:
                continue
            yield f"k4a_{index:06d}", depth.astype(np.float32) * scale, intrinsics
            index += 1
    finally:
        camera.stop()


def run_live(predictor: Predictor, frames: Iterator[Frame], *, show: bool = False, save: str | Path | None = None,
             joint: int = 0, max_frames: int | None = None, skip_bad: bool = True,
             report_every: float = 1.0, log: Callable[[str], None] = print, viewer: Any = None,
             strict: bool = False) -> dict:
    """Predict frame by frame; overlays shown in a window and/or saved as PNG, frames logged to
    ``viewer`` (an ``a2j.inference.viewer.RerunViewer``); FPS printed.

    Returns ``{"frames", "skipped", "fps", "read_ms", "crop_ms", "forward_decode_ms", "interrupted"}``
    (per-frame means; fps counts the whole loop: reading, prediction, drawing and saving). Ctrl-C
    ends the loop with the summary printed and ``interrupted`` True.
    """
    cv2 = None
    if show:
        import cv2

        if not _has_gui(cv2):
            raise OSError("--show needs OpenCV with a GUI backend (opencv-python, not -headless); use --save DIR")
    out = Path(save) if save else None  # created by the first overlay written (write_png)
    done = skipped = window = 0
    totals = {"read_ms": 0.0, "crop_ms": 0.0, "forward_decode_ms": 0.0}
    start = last = time.perf_counter()
    frames = iter(frames)
    interrupted = False
    try:  # Ctrl-C ends the loop like the last frame: the summary is still printed
        while max_frames is None or done < max_frames:
            t0 = time.perf_counter()
            item = next(frames, None)
            if item is None:
                break
            name, depth, intrinsics = item
            read_ms = 1000 * (time.perf_counter() - t0)
            try:
                if isinstance(depth, ValueError):
                    raise depth
                result = predictor.predict(depth, intrinsics=intrinsics, name=name)
                check_finite(result, name)  # a NaN pose is skipped like an unusable frame, never drawn
                warning = check_plausible(result, name, strict)  # strict: skipped (or stops) like a NaN pose
            except ValueError as err:
                if not skip_bad:
                    raise
                skipped += 1
                log(f"skipped: {err}" if str(err).startswith(name) else f"skipped {name}: {err}")
                continue
            if warning:
                log(f"warning: {warning}")
            done += 1
            window += 1
            totals["read_ms"] += read_ms
            totals["crop_ms"] += predictor.last_timing["crop_ms"]
            totals["forward_decode_ms"] += predictor.last_timing["forward_decode_ms"]
            if viewer is not None:
                viewer.log(depth, result, intrinsics, index=done - 1)
            if out or show:
                image = overlay_image(depth, result, predictor.spec, joint)
                if out:
                    write_png(out / f"{safe_name(name)}.png", image)
                if show:
                    cv2.imshow("a2j live", image)
                    if cv2.waitKey(1) & 0xFF in (27, ord("q")):
                        break
            now = time.perf_counter()
            if now - last >= report_every:
                log(f"{done} frames  {window / (now - last):.1f} FPS  " + _split(totals, done))
                last, window = now, 0
    except KeyboardInterrupt:
        interrupted = True
    elapsed = time.perf_counter() - start
    if cv2 is not None:
        cv2.destroyAllWindows()
    stats = {"frames": done, "skipped": skipped, "fps": done / elapsed if elapsed > 0 else 0.0,
             **{k: v / max(done, 1) for k, v in totals.items()}, "interrupted": interrupted}
    log(("interrupted: " if interrupted else "") + f"{done} frames ({skipped} skipped) in {elapsed:.2f} s: "
        f"{stats['fps']:.1f} FPS overall " + _split(totals, done))
    return stats


def _split(totals: dict[str, float], done: int) -> str:
    n = max(done, 1)
    return (f"(read {totals['read_ms'] / n:.1f} ms, prior+crop {totals['crop_ms'] / n:.1f} ms, "
            f"forward+decode {totals['forward_decode_ms'] / n:.1f} ms per frame)")


def _has_gui(cv2) -> bool:
    info = cv2.getBuildInformation()
    gui = [line for line in info.splitlines() if line.strip().startswith("GUI:")]
    return bool(gui) and "NONE" not in gui[0].upper()


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use `a2j live`")
