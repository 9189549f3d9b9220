"""`a2j live`: a live loop from a depth camera (RealSense) or a folder replay.

    a2j live nyu.safetensors --source folder --path frames/ --save overlays/
    a2j live nyu.safetensors --source realsense --show          # pip install 'a2j[realsense]'
"""

from __future__ import annotations

import argparse

HELP = "live prediction from a RealSense camera or a folder replay; shows/saves overlays, prints FPS"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="a2j .safetensors / .ckpt / authors' .pth, or an exported .onnx")
    parser.add_argument("--source", choices=("realsense", "folder"), required=True)
    parser.add_argument("--path", help="folder (or file) of frames for --source folder")
    parser.add_argument("--loop", action="store_true", help="replay the folder forever")
    parser.add_argument("--show", action="store_true", help="show overlays in a window (q or Esc quits)")
    parser.add_argument("--save", metavar="DIR", help="save overlays as PNG here")
    parser.add_argument("--max-frames", type=int, default=None, help="stop after this many predicted frames")
    parser.add_argument("--anchor-joint", default=None, metavar="NAME|INDEX", help="joint whose anchors are drawn")
    parser.add_argument("--backend", default="auto",
                        choices=("auto", "torch", "torchscript", "onnxruntime", "openvino", "fastest"))
    parser.add_argument("--threads", type=int, default=None,
                        help="CPU threads for torch / ONNX Runtime (default: the library's own choice)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dataset", default=None, help="dataset of an authors' .pth checkpoint")
    parser.add_argument("--depth-scale", type=float, default=1.0, help="folder source: multiply frame values")
    parser.add_argument("--width", type=int, default=640, help="realsense stream width")
    parser.add_argument("--height", type=int, default=480, help="realsense stream height")
    parser.add_argument("--fps", type=int, default=30, help="realsense stream rate")
    parser.add_argument("--serial", default=None, help="realsense device serial number")
    parser.add_argument("--stop-on-bad", action="store_true", help="stop at an unusable frame instead of skipping it")


def run(args: argparse.Namespace) -> int:
    from a2j.inference.live import folder_source, realsense_source, run_live
    from a2j.inference.outputs import resolve_joint
    from a2j.inference.predictor import Predictor

    if args.source == "folder" and not args.path:
        raise ValueError("--source folder needs --path DIR")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    predictor = Predictor(args.checkpoint, device=args.device, backend=args.backend,
                          dataset=args.dataset, threads=args.threads)
    joint = resolve_joint(args.anchor_joint, predictor.spec.joint_names)
    if args.source == "folder":
        frames = folder_source(args.path, loop=args.loop, depth_scale=args.depth_scale,
                               unit=predictor.spec.depth_unit if args.depth_scale == 1.0 else None)
    else:
        frames = realsense_source(predictor.spec.depth_unit, width=args.width, height=args.height, fps=args.fps,
                                  serial=args.serial)
    stats = run_live(predictor, frames, show=args.show, save=args.save, joint=joint, max_frames=args.max_frames,
                     skip_bad=not args.stop_on_bad)
    return 0 if stats["frames"] else 1
