"""`a2j data stats|check`: normalisation statistics and a health check of a dataset folder."""

from __future__ import annotations

import argparse
import sys

from a2j.fileio import write_json_atomic

HELP = "dataset tools: `stats` (crop mean/std for normalisation), `check` (what is wrong in a folder)"


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("root", metavar="ROOT", help="dataset folder in its native layout (docs/datasets.md)")
    p.add_argument("--dataset", required=True,
                   help="nyu, icvl, msra, hands2017, itop-side, itop-top, k2hpd or custom")
    p.add_argument("--split", default="train", help="split to read (default: train)")
    p.add_argument("--centers", help="centre prior file (.mat centre_pixel, .txt 'u v d' lines, .npy)")
    p.add_argument("--boxes", help="box prior file (.mat FRbndbox_test/bndbox, .txt 'x0 y0 x1 y1' lines, .npy)")
    p.add_argument("-o", "--option", action="append", default=[], metavar="KEY=VALUE",
                   help="reader option, e.g. -o test_subject=3 (msra), -o kinect=2 -o joints=all (nyu)")
    p.add_argument("--json", metavar="OUT", help="also write the result as JSON to OUT")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="data_command", metavar="{stats,check}", required=True)
    stats = sub.add_parser("stats", help="mean/std of the crops the network sees (spec §5 normalisation)",
                           description="Crop each frame at its prior and report the mean/std of the crop depth: "
                                       "clamped and centre-subtracted for hands, raw for bodies.")
    _common(stats)
    stats.add_argument("--mode", choices=("a2j", "authors"), default="a2j", help="crop implementation")
    stats.add_argument("--frames", type=int, help="use this many frames drawn at random (default: all)")
    stats.add_argument("--seed", type=int, default=0, help="seed of the frame draw")
    check = sub.add_parser("check", help="frames, missing/corrupt files, depth range, labels outside the image",
                           description="Summarise a dataset and list every problem with its file and field; "
                                       "exit status 1 when problems are found.")
    _common(check)
    check.add_argument("--limit", type=int, help="open only this many depth frames (labels are always all checked)")


def _value(text: str) -> object:
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def reader_options(args: argparse.Namespace) -> dict:
    """``-o KEY=VALUE`` pairs plus ``--centers`` / ``--boxes`` as keyword options of the reader."""
    options: dict = {}
    for item in args.option:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--option expects KEY=VALUE, got {item!r}")
        options[key.strip()] = _value(value.strip())
    if args.centers:
        options["centers"] = args.centers
    if args.boxes:
        options["boxes"] = args.boxes
    return options


def _stats(args: argparse.Namespace) -> int:
    from a2j.data.readers import open_dataset
    from a2j.data.stats import crop_stats

    reader = open_dataset(args.dataset, args.root, args.split, **reader_options(args))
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
    report = check_dataset(args.dataset, args.root, args.split, limit=args.limit,
                           progress=not args.no_progress, **reader_options(args))
    print(report.summary())
    if args.json:
        write_json_atomic(args.json, report.to_dict())
    return 0 if report.ok else 1


def run(args: argparse.Namespace) -> int:
    return _stats(args) if args.data_command == "stats" else _check(args)
