"""`a2j export`: a checkpoint to ONNX, TorchScript or OpenVINO IR, decoding included, checked against PyTorch.

    a2j export nyu.safetensors --format onnx --out nyu.onnx
    a2j export nyu.safetensors --format openvino --precision int8 --out nyu-int8.xml

The exported graph maps crops (B, 1, S, S) with a dynamic batch B to ``joints`` (B, K, 3) and
``anchor_weights`` (B, A, K); the checkpoint metadata rides along, so ``a2j predict nyu.onnx ...``
and ``Predictor("nyu.onnx", backend="onnxruntime")`` work with the file alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from a2j.cli import common

HELP = "export a checkpoint to ONNX, TorchScript or OpenVINO (dynamic batch, decoding included) and check it"


PARENTS = (lambda: common.dataset(required=False, help="dataset of an authors' .pth checkpoint (e.g. nyu)"),)

#: Largest |joints(exported) - joints(PyTorch)| accepted (crop pixels / depth units): float32
#: reordering gives ~1e-4; anything near a pixel means the exported graph computes something else.
TOLERANCE = 1e-2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="a2j .safetensors / Lightning .ckpt / authors' .pth")
    common.flag_or_positional(parser, "--out", metavar="FILE",
                              help="output file (.onnx, .pt, or .xml for OpenVINO: the weights go beside it as .bin)")
    parser.add_argument("--format", choices=("onnx", "torchscript", "openvino"), required=True)
    parser.add_argument("--opset", type=int, default=None,
                        help="ONNX opset: 18 to 23, or 11 to 20 with --legacy-onnx (default: the exporter's)")
    parser.add_argument("--legacy-onnx", action="store_true",
                        help="use the TorchScript-based ONNX exporter (dynamo=False) instead of torch.export")
    parser.add_argument("--no-check", action="store_true", help="skip the comparison with PyTorch")
    parser.add_argument("--tolerance", type=common.non_negative_float, default=TOLERANCE,
                        help="ONNX / TorchScript: largest accepted |joints(export) - joints(PyTorch)|; above it the "
                             "file is removed and the exit status is 1 (default: %(default)g). OpenVINO files are "
                             "checked against --max-mean-change / --max-joint-change instead")
    ov = parser.add_argument_group("OpenVINO (--format openvino; needs a2j[openvino])")
    ov.add_argument("--precision", choices=("f32", "bf16", "int8"), default="f32",
                    help="f32; bf16 (AMX / AVX-512 BF16 CPUs); int8 (NNCF post-training quantisation, falling "
                         "back to a mixed-precision file through NNCF accuracy control when over budget)")
    ov.add_argument("--accuracy-control", action="store_true",
                    help="int8: go straight to NNCF accuracy control (keeps layers that move joints in float)")
    ov.add_argument("--max-mean-change", type=float, default=0.3, metavar="MM",
                    help="budget of every OpenVINO precision: mean joint change vs PyTorch float32 on the calibration "
                         "frames; over it nothing is written, exit 2 (default 0.3 mm)")
    ov.add_argument("--max-joint-change", type=float, default=2.0, metavar="MM",
                    help="budget: largest single-joint change (default 2 mm)")
    ov.add_argument("--calibration", type=common.positive_int, default=64, metavar="N",
                    help="rendered frames of the model's dataset calibrating int8 and checking the budget (default 64)")


# Opsets each ONNX exporter writes A2J at (the dynamo exporter's first is 18; the TorchScript-based
# one's last is torch's ONNX_TORCHSCRIPT_EXPORTER_MAX_OPSET, 20 in torch 2.14).
OPSETS = {"dynamo": (18, 23), "legacy": (11, 20)}


def _check_options(args: argparse.Namespace) -> None:
    """Every option checked before the checkpoint is loaded (exit 2, naming the option)."""
    suffixes = {"onnx": (".onnx",), "openvino": (".xml",)}.get(args.format, ())
    common.check_out_file(args.out, suffixes=suffixes)
    if args.format == "torchscript" and Path(args.out).suffix.lower() in (".onnx", ".xml", ".bin", ".safetensors"):
        raise ValueError(f"--out {args.out}: a {Path(args.out).suffix} name for a TorchScript file; use .pt")
    if args.opset is not None or args.legacy_onnx:
        if args.format != "onnx":
            flag = "--opset" if args.opset is not None else "--legacy-onnx"
            raise ValueError(f"{flag}: only for --format onnx")
    if args.opset is not None:
        exporter = "legacy" if args.legacy_onnx else "dynamo"
        low, high = OPSETS[exporter]
        if not low <= args.opset <= high:
            which = "the legacy (--legacy-onnx) exporter" if args.legacy_onnx else "the default exporter"
            raise ValueError(f"--opset {args.opset}: {which} writes opsets {low} to {high}")


def run(args: argparse.Namespace) -> int:
    import torch

    from a2j.checkpoint import load_checkpoint
    from a2j.inference.export import check_export, export_onnx, export_torchscript

    _check_options(args)
    torch.manual_seed(0)
    model, meta = load_checkpoint(args.checkpoint, dataset=args.dataset)
    if args.format == "onnx":
        out = export_onnx(model, meta, args.out, opset=args.opset, dynamo=not args.legacy_onnx)
    elif args.format == "torchscript":
        out = export_torchscript(model, meta, args.out)
    else:
        from a2j.inference.accuracy import AccuracyBudget
        from a2j.inference.openvino import export_checked

        out = export_checked(model, meta, args.out, precision=args.precision, accuracy_control=args.accuracy_control,
                             budget=AccuracyBudget(args.max_mean_change, args.max_joint_change),
                             calibration=args.calibration)[0]
    print(f"wrote {out} ({args.format}, input crop (B, 1, {meta['input_size']}, {meta['input_size']}), dynamic B)")
    if not args.no_check and args.format != "openvino":  # the OpenVINO export checks itself (printed above)
        runtime = "ONNX Runtime" if args.format == "onnx" else "reloaded TorchScript"
        diff = check_export(out, model, args.format, int(meta["input_size"]), batches=(1, 3))
        print(f"max |joints({runtime}) - joints(PyTorch)| = {diff:.3g} (crop px / depth units, batches 1 and 3)")
        if not diff <= args.tolerance:  # also NaN
            out.unlink(missing_ok=True)
            print(f"a2j export: error: {out}: the exported model differs from PyTorch by {diff:.3g} > "
                  f"--tolerance {args.tolerance:g}; file removed", file=sys.stderr)
            return 1
    return 0
