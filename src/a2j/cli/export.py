"""`a2j export`: a checkpoint to ONNX, TorchScript or OpenVINO IR, decoding included, checked against PyTorch.

    a2j export nyu.safetensors --format onnx --out nyu.onnx
    a2j export nyu.safetensors --format openvino --precision int8 --out nyu-int8.xml
    a2j export nyu.safetensors --format onnx --precision int8 --data-root /data/nyu --out nyu-int8.onnx

The exported graph maps crops (B, 1, S, S) with a dynamic batch B to ``joints`` (B, K, 3) and
``anchor_weights`` (B, A, K); the checkpoint metadata rides along, so ``a2j predict nyu.onnx ...``
and ``Predictor("nyu.onnx", backend="onnxruntime")`` work with the file alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from a2j.cli import common
from a2j.runtime.registry import INT8_SCHEMES, RULE_FRAMES

HELP = "export a checkpoint to ONNX, TorchScript or OpenVINO (dynamic batch, decoding included) and check it"


PARENTS = (lambda: common.dataset(required=False, help="dataset of an authors' .pth checkpoint (e.g. nyu); with "
                                                      "--data-root, the layout to read (default: the checkpoint's)"),
           lambda: common.data_root(required=False), common.reader, common.priors, common.threads,
           common.accuracy_rule, lambda: common.overwrite("an existing --out file"))

#: Largest |joints(exported) - joints(PyTorch)| accepted (crop pixels / depth units): float32
#: reordering gives ~1e-4; anything near a pixel means the exported graph computes something else.
TOLERANCE = 1e-2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common.flag_or_positional(parser, "--checkpoint", metavar="CHECKPOINT", help=common.CHECKPOINT_HELP)
    common.flag_or_positional(parser, "--out", metavar="FILE",
                              help="output file (.onnx, .pt, or .xml for OpenVINO: the weights go beside it as .bin)")
    parser.add_argument("--format", choices=("onnx", "torchscript", "openvino"), required=True)
    parser.add_argument("--opset", type=int, default=None,
                        help="ONNX opset: 18 to 23, or 11 to 20 with --legacy-onnx (default: the exporter's)")
    parser.add_argument("--legacy-onnx", action="store_true",
                        help="use the TorchScript-based ONNX exporter (dynamo=False) instead of torch.export")
    parser.add_argument("--no-check", action="store_true", help="skip the comparison with PyTorch")
    parser.add_argument("--tolerance", type=common.non_negative_float, default=TOLERANCE,
                        help="ONNX / TorchScript: largest accepted |joints(export) - joints(PyTorch)|; above it "
                             "the file is not written (what --out held is kept) and the exit status is 1 (default: "
                             "%(default)g). OpenVINO and int8 files are judged by the accuracy rule instead")
    low = parser.add_argument_group(
        "low precision (checked: written only within the accuracy rule; OpenVINO needs a2j[openvino])")
    low.add_argument("--precision", choices=("f32", "bf16", "int8"), default="f32",
                     help="f32; bf16 (OpenVINO, AMX / AVX-512 BF16 CPUs); int8 (OpenVINO through NNCF, or ONNX "
                          "Runtime QDQ with --format onnx), by the --int8 scheme")
    low.add_argument("--int8", choices=INT8_SCHEMES, default="mixed",
                     help="mixed: every convolution int8 if that keeps the rule, else the layer groups that move "
                          "the joints most kept in float, the fewest that keep it (default); every-conv; "
                          "accuracy-control: NNCF's own (OpenVINO)")
    low.add_argument("--frames", type=common.positive_int, default=RULE_FRAMES, metavar="N",
                     help="held-out frames the rule is judged on: the --data-root --split frames (evenly spaced), "
                          "else frames rendered like the model's dataset (default %(default)s)")
    low.add_argument("--calibration", type=common.positive_int, default=64, metavar="N",
                     help="frames calibrating int8: from --calibration-split of --data-root, else rendered "
                          "(default 64)")
    low.add_argument("--calibration-split", default="train", metavar="SPLIT",
                     help="--data-root split whose crops calibrate int8 (default: train)")


# Opsets each ONNX exporter writes A2J at (the dynamo exporter's first is 18; the TorchScript-based
# one's last is torch's ONNX_TORCHSCRIPT_EXPORTER_MAX_OPSET, 20 in torch 2.14).
OPSETS = {"dynamo": (18, 23), "legacy": (11, 20)}


def _check_options(args: argparse.Namespace) -> None:
    """Every option checked before the checkpoint is loaded (exit 2, naming the option)."""
    suffixes = {"onnx": (".onnx",), "openvino": (".xml",)}.get(args.format, ())
    common.check_out_file(args.out, suffixes=suffixes, overwrite=args.overwrite)
    if args.format == "torchscript" and Path(args.out).suffix.lower() in (".onnx", ".xml", ".bin", ".safetensors"):
        raise ValueError(f"--out {args.out}: a {Path(args.out).suffix} name for a TorchScript file; use .pt")
    if args.precision != "f32" and args.format not in ("openvino", "onnx"):
        raise ValueError(f"--precision {args.precision}: only for --format openvino or onnx")
    if args.precision == "bf16" and args.format != "openvino":
        raise ValueError("--precision bf16: only for --format openvino (ONNX Runtime's CPU kernels have no bf16)")
    if args.int8 == "accuracy-control" and args.format != "openvino":
        raise ValueError("--int8 accuracy-control: only for --format openvino (it is NNCF's)")
    if args.data_root is not None:
        common.check_input_dir(args.data_root)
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

    if args.threads:
        torch.set_num_threads(args.threads)
    from a2j.checkpoint import load_checkpoint
    from a2j.fileio import staged
    from a2j.runtime.export import check_export, export_onnx, export_torchscript

    _check_options(args)
    torch.manual_seed(0)
    model, meta = load_checkpoint(args.checkpoint, dataset=args.dataset)
    if args.precision != "f32" or args.format == "openvino":
        # a missing extra is said before any frame is rendered
        import onnx  # noqa: F401 - every checked export goes through a2j's ONNX graph

        from a2j.runtime.lowprec import export_checked

        if args.format == "openvino":
            from a2j.checkpoint.exported import openvino_module

            openvino_module()
        else:
            import onnxruntime  # noqa: F401 - judges and quantises the ONNX file

        frames, calibration = _frames(args, meta)
        out = export_checked(model, meta, args.out, fmt=args.format, precision=args.precision, scheme=args.int8,
                             rule=common.rule_of(args), frames=frames, calibration=calibration,
                             threads=args.threads)[0]
    else:  # written beside --out and checked there: only a file that passes replaces what --out holds
        try:
            with staged(args.out) as tmp:
                if args.format == "onnx":
                    export_onnx(model, meta, tmp, opset=args.opset, dynamo=not args.legacy_onnx)
                else:
                    export_torchscript(model, meta, tmp)
                if not args.no_check:
                    runtime = "ONNX Runtime" if args.format == "onnx" else "reloaded TorchScript"
                    diff = check_export(tmp, model, args.format, int(meta["input_size"]), batches=(1, 3))
                    print(f"max |joints({runtime}) - joints(PyTorch)| = {diff:.3g} (crop px / depth units, "
                          "batches 1 and 3)")
                    if not diff <= args.tolerance:  # also NaN
                        raise _Rejected(diff)
        except _Rejected as rejected:
            print(f"a2j export: error: {args.out}: the exported model differs from PyTorch by {rejected.diff:.3g} > "
                  f"--tolerance {args.tolerance:g}; not written (what --out held is kept)", file=sys.stderr)
            return 1
        out = Path(args.out)
    print(f"wrote {out} ({args.format}, input crop (B, 1, {meta['input_size']}, {meta['input_size']}), dynamic B)")
    return 0


class _Rejected(Exception):
    def __init__(self, diff: float) -> None:
        super().__init__(diff)
        self.diff = diff


def _frames(args: argparse.Namespace, meta: dict):
    """(rule frames, calibration frames): from --data-root when given, else rendered like the model's data."""
    from a2j.checkpoint.metadata import preprocessing_of, spec_from_metadata
    from a2j.runtime.evalset import reader_eval_set, synthetic_eval_set

    spec = spec_from_metadata(meta, source=args.checkpoint)
    mode = preprocessing_of(meta)
    if args.data_root is None:
        try:
            return (synthetic_eval_set(spec, args.frames, seed=2, mode=mode),
                    synthetic_eval_set(spec, args.calibration, seed=1, mode=mode))
        except ValueError as err:  # a dataset a2j.data.synth cannot render
            raise ValueError(f"{args.checkpoint}: cannot render frames to judge the {args.precision} file on ({err});"
                             " pass --data-root with the model's data") from None
    from a2j.data.readers import open_dataset

    name = args.dataset or meta.get("dataset")
    test = open_dataset(name, args.data_root, split=args.split,
                        **common.parse_options(args.option, args.centers, args.boxes))
    if len(test) == 0:
        raise ValueError(f"{args.data_root}: the {args.split!r} split of {name} has no frames")
    frames = reader_eval_set(test, meta, args.frames, source=f"{args.data_root} {args.split}")
    if len(frames.crops) < RULE_FRAMES:
        print(f"a2j export: note: only {len(frames.crops)} frames to judge on (the rule's p95 wants {RULE_FRAMES})")
    train = open_dataset(name, args.data_root, split=args.calibration_split, **common.parse_options(args.option))
    if len(train) == 0:
        raise ValueError(f"{args.data_root}: the --calibration-split {args.calibration_split!r} of {name} has no "
                         "frames")
    return frames, reader_eval_set(train, meta, args.calibration, source=f"{args.data_root} {args.calibration_split}")
