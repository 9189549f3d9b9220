"""`a2j live`: predict continuously from a depth camera (Intel RealSense through pyrealsense2,
Azure Kinect / Orbbec Femto through pyk4a) or from a folder of frames replayed in order, showing
or saving the overlays, logging to the Rerun viewer, and printing FPS.

A source is an iterator of ``(name, depth (H, W) float32, intrinsics or None)``; depth is in
the model's unit (the RealSense source converts with the device's depth scale). A frame that
could not be read comes as a ``ValueError`` in place of the depth, so that the loop can skip it
and go on (a generator that raised could not).
"""

from __future__ import annotations

import contextlib
import json
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from a2j.camera import Intrinsics
from a2j.data.frames import list_frames
from a2j.fileio import atomic_write
from a2j.inference.outputs import check_finite, check_plausible, overlay_image, result_names, safe_name, write_overlay
from a2j.inference.predictor import Predictor
from a2j.inference.tracker import Tracker, TrackFrame

__all__ = ["folder_source", "realsense_source", "k4a_source", "K4A_DEPTH_MODES", "run_live"]

Frame = tuple[str, np.ndarray | ValueError, Intrinsics | None]
# The model's depth unit in metres, to convert the camera's raw units (RealSense: depth_scale m/unit).
_UNIT_IN_METRES = {"mm": 1e-3, "m": 1.0}


def folder_source(path: str | Path, *, loop: bool = False, png_mode: str = "auto",
                  depth_scale: float = 1.0, unit: str | None = None,
                  intrinsics: Intrinsics | None = None) -> Iterator[Frame]:
    """Frames of a folder (or file) in sorted order, once or looping; ``depth_scale`` multiplies values.

    ``unit``: the model's depth unit, to refuse 8-bit PNGs for a metric model (see ``FrameRef.load``);
    ``intrinsics``: the camera of the frames (None: the model's training camera).
    """
    refs = list_frames([path], png_mode=png_mode, defer_errors=True)  # a broken file comes as its error
    names = result_names(refs)  # a.npy and a.png get distinct names, so their overlays do not collide
    while True:
        for ref, name in zip(refs, names, strict=True):
            try:
                depth: np.ndarray | ValueError = ref.load(unit) * np.float32(depth_scale)
            except ValueError as err:  # unreadable file, 8-bit levels for a metric model
                depth = err
            yield name, depth, intrinsics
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


class _Capture:
    """The source read in a thread of its own, so that reading the next frame overlaps with work on
    this one: a loop's speed is then min(source, pipeline), not their sum. ``drop``: a live camera
    keeps only the newest frames (a late pose is worth less than a missed one); a folder drops none."""

    _END = object()

    def __init__(self, frames: Iterator[Frame], *, drop: bool, depth: int = 2) -> None:
        self.frames, self.drop = frames, drop
        self.queue: queue.Queue = queue.Queue(maxsize=depth)
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._run, name="a2j-capture", daemon=True)
        self.thread.start()

    def _put(self, item: object) -> None:
        while not self.stopped.is_set():
            try:
                self.queue.put(item, timeout=0.1)
                return
            except queue.Full:
                if self.drop:
                    with contextlib.suppress(queue.Empty):
                        self.queue.get_nowait()

    def _run(self) -> None:
        try:
            source = iter(self.frames)
            while not self.stopped.is_set():
                t0 = time.perf_counter()
                item = next(source, None)
                if item is None:
                    break
                now = time.perf_counter()
                self._put((item, now, 1000 * (now - t0)))
        except BaseException as err:  # the camera failed: said in the main thread
            self._put(err)
        finally:
            close = getattr(self.frames, "close", None)
            if close is not None:
                with contextlib.suppress(Exception):
                    close()  # a camera generator stops its device
            self._put(self._END)

    def get(self) -> tuple[Frame, float, float] | None:
        """(frame, arrival time, ms spent reading it), or None at the end; the source's error is raised."""
        item = self.queue.get()
        if item is self._END:
            return None
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self) -> None:
        self.stopped.set()
        with contextlib.suppress(queue.Empty):
            while True:
                self.queue.get_nowait()
        self.thread.join(timeout=2.0)


_STAGES = ("read_ms", "find_ms", "crop_ms", "forward_decode_ms", "output_ms", "latency_ms")


def run_live(predictor: Predictor, frames: Iterator[Frame], *, show: bool = False, save: str | Path | None = None,
             joint: int = 0, max_frames: int | None = None, skip_bad: bool = True,
             report_every: float = 1.0, log: Callable[[str], None] = print, viewer: Any = None,
             strict: bool = False, tracker: Tracker | None = None, jsonl: str | Path | None = None,
             realtime: bool = False, on_frame: Callable[[TrackFrame], None] | None = None) -> dict:
    """Follow the hand (or body) frame by frame with ``tracker`` (default: a :class:`Tracker` with its
    filter); overlays shown in a window and/or saved as PNG, frames logged to ``viewer`` (an
    ``a2j.inference.viewer.RerunViewer``), one JSON line per frame to ``jsonl`` (a file, written
    atomically, or ``-`` for standard output); FPS printed. ``realtime``: a camera (timestamps are
    arrival times, and a frame that waits while a newer one arrives is dropped); ``on_frame``: called with
    each frame's result, as it is written.

    Returns ``{"frames", "skipped", "hands", "redetections", "fps", "read_ms", "find_ms", "crop_ms",
    "forward_decode_ms", "output_ms", "latency_ms", "interrupted"}`` (per-frame means; ``latency_ms``
    from a frame's arrival — a replayed file's: from when the loop takes it — to its pose written; fps
    counts the whole loop). Ctrl-C ends the loop
    with the summary printed and ``interrupted`` True.
    """
    cv2 = None
    if show:
        import cv2

        if not _has_gui(cv2):
            raise OSError("--show needs OpenCV with a GUI backend (opencv-python, not -headless); use --out DIR")
    tracker = tracker or Tracker(predictor)
    unit = predictor.spec.depth_unit
    out = Path(save) if save else None  # created by the first overlay written (write_overlay)
    done = skipped = window = hands = 0
    totals = dict.fromkeys(_STAGES, 0.0)
    capture = _Capture(frames, drop=realtime)
    start = last = time.perf_counter()
    interrupted = False
    with contextlib.ExitStack() as stack:
        sink = None
        if jsonl is not None:
            sink = sys.stdout if str(jsonl) == "-" else stack.enter_context(atomic_write(jsonl, "w"))
        try:  # Ctrl-C ends the loop like the last frame: the summary is still printed
            while max_frames is None or done < max_frames:
                got = capture.get()
                if got is None:
                    break
                (name, depth, intrinsics), arrival, read_ms = got
                if not realtime:  # a replayed file has no arrival time: its latency starts when it is taken
                    arrival = time.perf_counter()
                try:
                    if isinstance(depth, ValueError):
                        raise depth
                    frame = tracker.update(depth, intrinsics=intrinsics, name=name,
                                           timestamp=arrival - start if realtime else None)
                    warnings = []
                    for hand in frame.hands:
                        check_finite(hand.prediction, name)  # a NaN pose is skipped like an unusable frame
                        warnings.append(check_plausible(hand.prediction, name, strict))
                except ValueError as err:
                    if not skip_bad:
                        raise
                    skipped += 1
                    log(f"skipped: {err}" if str(err).startswith(name) else f"skipped {name}: {err}")
                    continue
                for warning in filter(None, warnings):
                    log(f"warning: {warning}")
                t0 = time.perf_counter()
                if sink is not None:
                    sink.write(json.dumps(frame.to_record(unit)) + "\n")
                    sink.flush()
                if on_frame is not None:
                    on_frame(frame)
                latency = 1000 * (time.perf_counter() - arrival)
                shown = frame.pose()
                if shown is not None and viewer is not None:
                    viewer.log(depth, shown, intrinsics, index=done)
                if shown is not None and (out or show):
                    image = overlay_image(depth, shown, predictor.spec, joint)
                    if out:
                        write_overlay(out / f"{safe_name(name)}.png", image)
                    if show:
                        cv2.imshow("a2j live", image)
                        if cv2.waitKey(1) & 0xFF in (27, ord("q")):
                            break
                done += 1
                window += 1
                hands += bool(frame.hands)
                timing = tracker.last_timing
                for key, value in (("read_ms", read_ms), ("find_ms", timing["find_ms"]),
                                   ("crop_ms", timing["crop_ms"]), ("forward_decode_ms", timing["forward_decode_ms"]),
                                   ("output_ms", 1000 * (time.perf_counter() - t0)), ("latency_ms", latency)):
                    totals[key] += value
                now = time.perf_counter()
                if now - last >= report_every:
                    log(f"{done} frames  {window / (now - last):.1f} FPS  " + _split(totals, done))
                    last, window = now, 0
        except KeyboardInterrupt:
            interrupted = True
        finally:
            capture.close()
    elapsed = time.perf_counter() - start
    if cv2 is not None:
        cv2.destroyAllWindows()
    stats = {"frames": done, "skipped": skipped, "hands": hands, "redetections": tracker.redetections,
             "fps": done / elapsed if elapsed > 0 else 0.0, **{k: v / max(done, 1) for k, v in totals.items()},
             "interrupted": interrupted}
    log(("interrupted: " if interrupted else "") + f"{done} frames ({skipped} skipped, {hands} with a hand, "
        f"{tracker.redetections} detections) in {elapsed:.2f} s: {stats['fps']:.1f} FPS overall "
        + _split(totals, done))
    return stats


def _split(totals: dict[str, float], done: int) -> str:
    n = max(done, 1)
    return (f"(read {totals['read_ms'] / n:.1f} ms in its own thread, find {totals['find_ms'] / n:.1f} ms, crop "
            f"{totals['crop_ms'] / n:.1f} ms, network+decode {totals['forward_decode_ms'] / n:.1f} ms, output "
            f"{totals['output_ms'] / n:.1f} ms per frame; latency {totals['latency_ms'] / n:.1f} ms from arrival to "
            "pose written)")


def _has_gui(cv2) -> bool:
    info = cv2.getBuildInformation()
    gui = [line for line in info.splitlines() if line.strip().startswith("GUI:")]
    return bool(gui) and "NONE" not in gui[0].upper()


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use `a2j live`")
