"""`a2j export`: a checkpoint to ONNX or TorchScript, decoding included, checked against PyTorch.

    a2j export nyu.safetensors --format onnx --out nyu.onnx

The exported graph maps crops (B, 1, S, S) with a dynamic batch B to ``joints`` (B, K, 3) and
``anchor_weights`` (B, A, K); the checkpoint metadata rides along, so ``a2j predict nyu.onnx ...``
and ``Predictor("nyu.onnx", backend="onnxruntime")`` work with the file alone.
"""

from __future__ import annotations

import argparse
import sys

from a2j.cli import common

HELP = "export a checkpoint to ONNX or TorchScript (dynamic batch, decoding included) and check it"


PARENTS = (lambda: common.dataset(required=False, help="dataset of an authors' .pth checkpoint (e.g. nyu)"),)

#: Largest |joints(exported) - joints(PyTorch)| accepted (crop pixels / depth units): float32
#: reordering gives ~1e-4; anything near a pixel means the exported graph computes something else.
TOLERANCE = 1e-2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="a2j .safetensors / Lightning .ckpt / authors' .pth")
    common.flag_or_positional(parser, "--out", metavar="FILE", help="output file (.onnx or .pt)")
    parser.add_argument("--format", choices=("onnx", "torchscript"), required=True)
    parser.add_argument("--opset", type=int, default=None, help="ONNX opset (default: the exporter's)")
    parser.add_argument("--legacy-onnx", action="store_true",
                        help="use the TorchScript-based ONNX exporter (dynamo=False) instead of torch.export")
    parser.add_argument("--no-check", action="store_true", help="skip the comparison with PyTorch")
    parser.add_argument("--tolerance", type=float, default=TOLERANCE,
                        help="largest accepted |joints(export) - joints(PyTorch)|; above it the file is removed "
                             "and the exit status is 1 (default: %(default)g)")


def run(args: argparse.Namespace) -> int:
    import torch

    from a2j.checkpoint import load_checkpoint
    from a2j.inference.export import check_export, export_model

    common.check_out_file(args.out, suffixes=(".onnx",) if args.format == "onnx" else ())
    torch.manual_seed(0)
    model, meta = load_checkpoint(args.checkpoint, dataset=args.dataset)
    options = {"opset": args.opset, "dynamo": not args.legacy_onnx} if args.format == "onnx" else {}
    out = export_model(model, meta, args.out, args.format, **options)
    print(f"wrote {out} ({args.format}, input crop (B, 1, {meta['input_size']}, {meta['input_size']}), dynamic B)")
    if not args.no_check:
        runtime = "ONNX Runtime" if args.format == "onnx" else "reloaded TorchScript"
        diff = check_export(out, model, args.format, int(meta["input_size"]), batches=(1, 3))
        print(f"max |joints({runtime}) - joints(PyTorch)| = {diff:.3g} (crop px / depth units, batches 1 and 3)")
        if not diff <= args.tolerance:  # also NaN
            out.unlink(missing_ok=True)
            print(f"a2j export: error: {out}: the exported model differs from PyTorch by {diff:.3g} > "
                  f"--tolerance {args.tolerance:g}; file removed", file=sys.stderr)
            return 1
    return 0
