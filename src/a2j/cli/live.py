"""`a2j live`: a live loop from a depth camera (RealSense, Azure Kinect / Orbbec Femto) or a folder replay.

    a2j live nyu.safetensors --source folder frames/ --out overlays/ --jsonl poses.jsonl
    a2j live nyu.safetensors --source realsense --show          # pip install 'a2j[realsense]'
    a2j live my_hands.onnx --source k4a --rerun                 # pip install 'a2j[k4a,viewer]'
"""

from __future__ import annotations

import argparse

from a2j import signals
from a2j.cli import common

HELP = ("live prediction from a RealSense or Azure Kinect / Orbbec Femto camera or a folder replay; shows/saves "
        "overlays or logs to the Rerun 3D viewer, prints FPS")


PARENTS = (lambda: common.dataset(required=False, help="dataset of an authors' .pth checkpoint"),
           common.device, common.threads, common.backend, common.strict, common.presence,
           lambda: common.bad_frames(skip=True),
           lambda: common.tracking(default=True),
           lambda: common.overwrite("an existing --jsonl or --rerun file, or the overlays in --out"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common.flag_or_positional(parser, "--checkpoint", metavar="CHECKPOINT", before="inputs",
                              help=common.CHECKPOINT_HELP)
    parser.add_argument("--source", choices=("realsense", "k4a", "folder"), required=True,
                        help="realsense (pyrealsense2), k4a (Azure Kinect / Orbbec Femto through pyk4a), or folder")
    parser.add_argument("inputs", nargs="?", metavar="INPUT", default=None,
                        help="--source folder: the folder (or file) of frames, replayed in sorted order")
    parser.add_argument("--path", help="the same as INPUT (its older spelling)")
    parser.add_argument("--intrinsics", metavar="FX,FY,CX,CY",
                        help="--source folder: the camera's intrinsics in pixels (fy < 0: y up); the cameras give "
                             "their own (default: the checkpoint's training camera)")
    parser.add_argument("--jsonl", metavar="FILE",
                        help="write one JSON line per frame (frame, index, timestamp, hands: id, score, joints_uvd, "
                             "joints_xyz in mm, plausible, redetected) to FILE, or to standard output with -")
    parser.add_argument("--loop", action="store_true", help="replay the folder forever")
    parser.add_argument("--show", action="store_true", help="show overlays in a window (q or Esc quits)")
    parser.add_argument("--out", "--save", dest="save", metavar="DIR", help="save overlays as PNG here")
    parser.add_argument("--max-frames", type=common.positive_int, default=None,
                        help="stop after this many predicted frames")
    parser.add_argument("--anchor-joint", "--joint", dest="anchor_joint", default=None, metavar="NAME|INDEX",
                        help="joint whose informative anchors are drawn and shown in the viewer")
    parser.add_argument("--rerun", nargs="?", const="", default=None, metavar="FILE.rrd",
                        help="log every frame to the Rerun 3D viewer: to FILE.rrd, or without a file to a viewer "
                             "spawned now (pip install 'a2j[viewer]')")
    parser.add_argument("--depth-scale", type=common.positive_float, default=1.0,
                        help="folder source: multiply frame values")
    parser.add_argument("--width", type=int, default=640, help="realsense stream width")
    parser.add_argument("--height", type=int, default=480, help="realsense stream height")
    parser.add_argument("--fps", type=int, default=30, help="camera stream rate (k4a: 5, 15 or 30)")
    parser.add_argument("--serial", default=None, help="realsense device serial number")
    parser.add_argument("--k4a-device", type=int, default=0, help="k4a device index (default 0)")
    parser.add_argument("--k4a-mode", default="NFOV_UNBINNED",
                        help="k4a depth mode: NFOV_UNBINNED (default), NFOV_2X2BINNED, WFOV_2X2BINNED, WFOV_UNBINNED")


def run(args: argparse.Namespace) -> int:
    from a2j.camera import Intrinsics
    from a2j.inference.live import folder_source, k4a_source, realsense_source, run_live
    from a2j.inference.outputs import resolve_joint
    from a2j.inference.predictor import Predictor

    if args.inputs and args.path and args.inputs != args.path:
        raise ValueError(f"frames given twice (INPUT {args.inputs!r} and --path {args.path!r})")
    path = args.inputs or args.path
    if args.source == "folder" and not path:
        raise ValueError("--source folder needs the folder of frames (INPUT or --path DIR)")
    if args.intrinsics and args.source != "folder":
        raise ValueError(f"--intrinsics: the {args.source} camera gives its own; the flag is for --source folder")
    if args.rerun is not None:
        from a2j.inference.viewer import check_target

        check_target(args.rerun or None)  # before the model is loaded: no viewer can open here
        if args.rerun:
            common.check_out_file(args.rerun, "--rerun", overwrite=args.overwrite)
    if args.jsonl and args.jsonl != "-":
        common.check_out_file(args.jsonl, "--jsonl", overwrite=args.overwrite)
    if args.source in ("realsense", "k4a"):
        # the camera's package first: before backends are probed and a viewer is spawned for nothing
        import importlib

        importlib.import_module({"realsense": "pyrealsense2", "k4a": "pyk4a"}[args.source])
    if args.save:
        common.check_out_dir(args.save, "--save")
        common.refuse_earlier(args.save, args.overwrite, "--out")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    predictor = Predictor(args.checkpoint, device=common.resolve_device(args.device), backend=args.backend,
                          dataset=args.dataset, strict_camera=args.strict, threads=args.threads,
                          presence_threshold=args.presence_threshold)
    unit = predictor.spec.depth_unit
    joint = resolve_joint(args.anchor_joint, predictor.spec.joint_names)
    if args.source == "folder":
        intrinsics = Intrinsics.parse(args.intrinsics) if args.intrinsics else None
        frames = folder_source(path, loop=args.loop, depth_scale=args.depth_scale,
                               unit=unit if args.depth_scale == 1.0 else None, intrinsics=intrinsics)
    elif args.source == "k4a":
        frames = k4a_source(unit, depth_mode=args.k4a_mode, fps=args.fps, device=args.k4a_device)
    else:
        frames = realsense_source(unit, width=args.width, height=args.height, fps=args.fps, serial=args.serial)
    viewer = None
    if args.rerun is not None:
        from a2j.inference.viewer import RerunViewer

        viewer = RerunViewer(predictor.spec, path=args.rerun or None, joint=joint)
    try:
        stats = run_live(predictor, frames, show=args.show, save=args.save, joint=joint, max_frames=args.max_frames,
                         skip_bad=args.skip_bad, viewer=viewer, strict=args.strict,
                         tracker=common.make_tracker(args, predictor), jsonl=args.jsonl,
                         realtime=args.source != "folder", log=_log_to(args.jsonl))
    finally:
        if viewer is not None:
            viewer.close()
    if stats["interrupted"]:
        return signals.exit_status()
    if not stats["hands"]:
        where = path if args.source == "folder" else "the camera"
        raise ValueError(f"{where}: no frame could be predicted ({stats['skipped']} unusable, "
                         f"{stats['frames'] - stats['hands']} without a hand)")
    return 0


def _log_to(jsonl: str | None):
    """Where the progress lines go: standard error when the poses go to standard output."""
    import sys

    if jsonl == "-":
        return lambda line: print(line, file=sys.stderr)
    return print
