"""`a2j data stats|check`: normalisation statistics and a health check of a dataset folder."""

from __future__ import annotations

import argparse
import sys

from a2j.cli import common
from a2j.fileio import write_json_atomic

HELP = "dataset tools: `stats` (crop mean/std for normalisation), `check` (what is wrong in a folder)"


def _parents() -> list[argparse.ArgumentParser]:
    return [common.dataset(), common.data_root(), common.reader(split="train"), common.priors(exclusive=False),
            common.json_out("also write the result as JSON to FILE"), common.progress()]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="data_command", metavar="{stats,check}", required=True)
    stats = sub.add_parser("stats", help="mean/std of the crops the network sees (spec §5 normalisation)",
                           description="Crop each frame at its prior and report the mean/std of the crop depth: "
                                       "clamped and centre-subtracted for hands, raw for bodies.",
                           parents=_parents())
    stats.add_argument("--mode", choices=("a2j", "authors"), default="a2j", help="crop implementation")
    stats.add_argument("--frames", type=int, help="use this many frames drawn at random (default: all)")
    stats.add_argument("--seed", type=int, default=0, help="seed of the frame draw")
    check = sub.add_parser("check", help="frames, missing/corrupt files, depth range, labels outside the image",
                           description="Summarise a dataset and list every problem with its file and field; "
                                       "exit status 1 when problems are found.",
                           parents=_parents())
    check.add_argument("--limit", type=int, help="open only this many depth frames (labels are always all checked)")


def reader_options(args: argparse.Namespace) -> dict:
    """``--option KEY=VALUE`` pairs plus ``--centers`` / ``--boxes`` as keyword options of the reader."""
    return common.parse_options(args.option, args.centers, args.boxes)


def _check_paths(args: argparse.Namespace) -> None:
    common.check_input_dir(args.data_root, "--data-root")
    if args.json:
        common.check_out_file(args.json, "--json")


def _stats(args: argparse.Namespace) -> int:
    from a2j.data.readers import open_dataset
    from a2j.data.stats import crop_stats

    _check_paths(args)
    reader = open_dataset(args.dataset, args.data_root, args.split, **reader_options(args))
    result = crop_stats(reader, mode=args.mode, limit=args.frames, seed=args.seed, progress=not args.no_progress)
    what = "clamped, centre-subtracted crop depth" if reader.spec.kind == "hand" else "crop depth"
    print(f"{result.dataset} '{result.split}' ({what}, {reader.spec.depth_unit}, priors: {reader.prior_source})")
    print(f"  frames: {result.frames}   pixels: {result.pixels}")
    print(f"  mean: {result.mean:.8f}")
    print(f"  std:  {result.std:.8f}")
    if reader.spec.mean is not None:
        print(f"  (current spec: mean {reader.spec.mean:g}, std {reader.spec.std:g})")
    print(f'  for meta.json: "mean": {result.mean:.8f}, "std": {result.std:.8f}')
    if result.failed:
        print(f"  {len(result.failed)} frame(s) left out; first: {result.failed[0]}", file=sys.stderr)
    if args.json:
        write_json_atomic(args.json, result.to_dict())
    return 0


def _check(args: argparse.Namespace) -> int:
    import cv2.utils.logging

    from a2j.data.check import check_dataset

    # Corrupt files are expected here and reported once each; OpenCV's own warnings would repeat them.
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    _check_paths(args)
    report = check_dataset(args.dataset, args.data_root, args.split, limit=args.limit,
                           progress=not args.no_progress, **reader_options(args))
    print(report.summary())
    if args.json:
        write_json_atomic(args.json, report.to_dict())
    return 0 if report.ok else 1


def run(args: argparse.Namespace) -> int:
    return _stats(args) if args.data_command == "stats" else _check(args)
