"""`a2j data stats|check|pack`: normalisation statistics, a health check of a dataset folder, and
a packed, streamable training set (LitData) of it."""

from __future__ import annotations

import argparse
import sys

from a2j.cli import common
from a2j.fileio import write_json_atomic

HELP = ("dataset tools: `stats` (crop mean/std for normalisation), `check` (what is wrong in a folder), "
        "`pack` (a streamable training set), `priors` (the automatic detector's centres or boxes)")


def _parents() -> list[argparse.ArgumentParser]:
    return [common.dataset(), common.data_root(), common.reader(split="train"), common.priors(exclusive=False),
            common.json_out("also write the result as JSON to FILE"), common.progress(),
            common.overwrite("an existing --json file")]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="data_command", metavar="{stats,check,pack,priors}", required=True)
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
    _pack_arguments(sub)
    priors = sub.add_parser(
        "priors", help="the automatic detector's centre (hands) or box (bodies) of every frame, as a prior file",
        description="Find each frame's hand centre or body box as `a2j predict` does without --center/--box, "
                    "and write them as a prior file (one 'u v d' or 'x0 y0 x1 y1' line per frame). Train on it "
                    "(`a2j train ... data.centers=FILE`) and test on it (`a2j test --centers FILE`) so that the "
                    "model sees the crops that per-frame detection gives it (docs/training.md).",
        parents=[common.dataset(), common.data_root(), common.reader(split="train"), common.progress(),
                 common.overwrite("an existing --out file")])
    priors.add_argument("--out", required=True, metavar="FILE", help="the prior file to write (.txt or .npy)")


_PACK_EPILOG = """\
examples:
  a2j data pack --dataset nyu --data-root /data/nyu --out /data/nyu-pack --config nyu
  a2j train --config nyu data.packed=/data/nyu-pack
  aws s3 sync /data/nyu-pack s3://bucket/nyu-pack && a2j train --config nyu data.packed=s3://bucket/nyu-pack
Re-running the same command resumes an interrupted pack. See docs/training.md.
"""


def _pack_arguments(sub) -> None:
    p = sub.add_parser(
        "pack", help="write the depth regions training can read as a LitData set (local or object storage)",
        description="Read a dataset once in its native layout and write, per frame, only the depth region the "
                    "training recipe can read (crop box grown by its reach), raw, with labels, prior and crop, "
                    "as LitData chunks; `a2j train data.packed=OUT` streams it. The recipe (--config and "
                    "KEY=VALUE overrides, as for a2j train) fixes the reach and the validation hold-out.",
        epilog=_PACK_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True, help="nyu, icvl, msra, hands2017, itop-side, itop-top, k2hpd or custom")
    p.add_argument("--data-root", required=True, metavar="ROOT", help="dataset folder in its native layout")
    p.add_argument("--out", required=True, metavar="OUT", help="new (or interrupted) local pack folder")
    p.add_argument("--split", default="train", help="split to pack (default: train)")
    p.add_argument("--config", "-c", metavar="CONFIG",
                   help="training preset or YAML/JSON file whose recipe the pack serves (default: the preset "
                        "named as the dataset, else the defaults)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides of the config, as for a2j train")
    p.add_argument("--centers", help="centre prior file (.mat centre_pixel, .txt 'u v d' lines, .npy)")
    p.add_argument("--boxes", help="box prior file (.mat FRbndbox_test/bndbox, .txt 'x0 y0 x1 y1' lines, .npy)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="reader option, e.g. --option test_subject=3 (msra's fold); repeatable")
    p.add_argument("--depth-dtype", default="auto", choices=("auto", "uint16", "float16", "float32", "uint8"),
                   help="raw storage type (default: uint16 for mm, float16 for metres; checked lossless)")
    p.add_argument("--compression", choices=("none", "zstd"), default="none",
                   help="LitData chunk compression (zstd needs the `zstd` package; default: none)")
    p.add_argument("--shard-frames", type=int, default=1000,
                   help="frames per resumable shard (default: %(default)s)")
    p.add_argument("--workers", type=int, default=1, help="LitData writer processes (default: %(default)s)")
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def reader_options(args: argparse.Namespace) -> dict:
    """``--option KEY=VALUE`` pairs plus ``--centers`` / ``--boxes`` as keyword options of the reader."""
    return common.parse_options(args.option, args.centers, args.boxes)


def _check_paths(args: argparse.Namespace) -> None:
    from a2j.data.synth.generate import check_synth_complete

    common.check_input_dir(args.data_root, "--data-root")
    check_synth_complete(args.data_root)
    if args.json:
        common.check_out_file(args.json, "--json", overwrite=args.overwrite)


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


def pack_config(args: argparse.Namespace):
    """The training config whose recipe (reach, validation hold-out) the pack serves."""
    from a2j.training.config import TrainConfig
    from a2j.training.loading import apply_overrides, load_config
    from a2j.training.presets import PRESETS

    if args.config:
        return load_config(args.config, args.overrides)
    key = args.dataset.strip().lower().replace("_", "-")
    if key in PRESETS:
        return load_config(key, args.overrides)
    return apply_overrides(TrainConfig(), args.overrides)


def _pack(args: argparse.Namespace) -> int:
    import cv2.utils.logging

    from a2j.data.pack import pack_dataset
    from a2j.data.reach import reach_for
    from a2j.training.datamodule import augment_config, check_training_priors, training_reader_options

    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # bad frames are reported once each
    if args.json:
        common.check_out_file(args.json, "--json", overwrite=args.overwrite)
    config = pack_config(args)
    reach = reach_for(augment_config(config), config.data.preprocessing)
    # the recipe's reader options and priors (as unpacked training reads them), then the command line's
    options = {**training_reader_options(config), **reader_options(args)}
    summary = pack_dataset(
        args.dataset, args.data_root, args.split, args.out, reach=reach, val_fraction=config.data.val_fraction,
        val_seed=config.data.val_seed, reader_options=options, recipe=config.name,
        check_reader=lambda reader: check_training_priors(reader, args.split, args.dataset),
        depth_dtype=args.depth_dtype, shard_frames=args.shard_frames,
        compression=None if args.compression == "none" else args.compression, num_workers=args.workers,
        progress=not args.no_progress, log=lambda line: print(line, file=sys.stderr))
    print(summary.line())
    print(f"  reach: {reach}; validation: data.val_fraction={config.data.val_fraction} "
          f"data.val_seed={config.data.val_seed}")
    if args.json:
        write_json_atomic(args.json, {"out": str(summary.out), "frames": summary.frames, "bytes": summary.bytes,
                                      "seconds": summary.seconds, "skipped": summary.skipped,
                                      "reach": reach.to_dict()})
    written = sum(summary.frames.values())
    if summary.skipped:
        print(f"warning: {len(summary.skipped)} unreadable frame(s) left out (listed above)", file=sys.stderr)
    return 2 if written == 0 else 0


def _priors(args: argparse.Namespace) -> int:
    import numpy as np

    from a2j.data.priors import detect_split
    from a2j.data.readers import open_dataset
    from a2j.fileio import atomic_write, write_text

    common.check_input_dir(args.data_root, "--data-root")
    out = common.check_out_file(args.out, "--out", suffixes=(".txt", ".npy"), overwrite=args.overwrite)
    reader = open_dataset(args.dataset, args.data_root, args.split, **common.parse_options(args.option))
    rows, kept = detect_split(reader, progress=not args.no_progress)
    what = "centre (u v d)" if reader.spec.kind == "hand" else "box (x0 y0 x1 y1)"
    if out.suffix.lower() == ".npy":
        with atomic_write(out) as f:
            np.save(f, rows)
    else:
        lines = [f"# a2j data priors: the automatic {what} of each frame of {reader.spec.name}/{args.split}, in order"]
        write_text(out, "\n".join([*lines, *(" ".join(f"{v:.4f}" for v in row) for row in rows)]) + "\n")
    print(f"a2j data priors: {len(rows)} frame(s) of {reader.spec.name}/{args.split} -> {out}"
          + (f"; {len(kept)} where nothing was found keep the dataset's own prior (first: {kept[0]})" if kept else ""))
    return 0


def run(args: argparse.Namespace) -> int:
    return {"stats": _stats, "check": _check, "pack": _pack, "priors": _priors}[args.data_command](args)
