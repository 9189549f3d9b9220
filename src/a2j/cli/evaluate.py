"""`a2j evaluate`: score one prediction file against the ground truth with the dataset's protocol."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from a2j.cli import common

if TYPE_CHECKING:
    from a2j.data.specs import DatasetSpec

HELP = "evaluate a prediction file against ground truth (mean error, success rate, ITOP mAP, K2HPD PDJ)"

_COORDS = ("auto", "uvd", "xyz", "uv")


def protocol_dataset(name: str, meta_file: str | None, ground_truth: str | os.PathLike,
                     gt_coords: str) -> tuple[str | DatasetSpec, str]:
    """``--dataset`` and ``--gt-coords`` for scoring: a dataset name, or for ``custom`` the spec from
    ``--meta`` or from the meta.json beside ``ground_truth`` (a custom split file
    ``ROOT/<split>.txt``: its frames also give the image size that meta.json may leave out), whose
    label lines are u, v, d ("auto" reads them so; they look like HANDS2017's camera-space lines)."""
    if name != "custom":
        if meta_file:
            raise ValueError(f"--meta belongs to --dataset custom; {name} has its own protocol")
        return name, gt_coords
    gt_coords = "uvd" if gt_coords == "auto" else gt_coords
    from a2j.data.readers.custom import CustomReader, load_meta

    gt = Path(ground_truth)
    meta_path = Path(meta_file) if meta_file else gt.parent / "meta.json"
    if not meta_path.is_file():
        raise ValueError(f"--dataset custom: {meta_path}: file not found; pass --meta FILE, your dataset's "
                         "meta.json (docs/custom_data.md)")
    if meta_path.name == "meta.json" and gt.parent.resolve() == meta_path.parent.resolve() and gt.suffix == ".txt":
        return CustomReader(gt.parent, gt.stem, label_priors=False).spec, gt_coords
    return load_meta(meta_path.parent), gt_coords


def unit_check() -> argparse.ArgumentParser:
    """``--no-unit-check``: score predictions whatever their depth values look like."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--no-unit-check", dest="check_units", action="store_false",
                   help="score the predictions as they are, without the check that their depths are in the "
                        "dataset's unit (files a2j wrote are never checked: a model's output is what it is)")
    return p


PARENTS = (common.dataset, common.meta, lambda: common.json_out("also write the metrics as JSON to FILE (atomically)"),
           lambda: common.overwrite("an existing --json file"), lambda: unit_check())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("predictions", help="community u v d .txt, HANDS2017 lines, resultUVD .mat or a2j .npz")
    common.flag_or_positional(parser, "--ground-truth", metavar="GT",
                              help="same formats, the authors' keypoints .mat, or ITOP *_labels.h5 (also as the "
                                   "second positional)")
    parser.add_argument("--pred-coords", choices=_COORDS, default="auto",
                        help="coordinates in the prediction file (default: as the format states)")
    parser.add_argument("--gt-coords", choices=_COORDS, default="auto",
                        help="coordinates in the ground-truth file (default: as the format states)")


def run(args: argparse.Namespace) -> int:
    from a2j.evaluation.protocol import evaluate_files
    from a2j.evaluation.tables import format_summary
    from a2j.fileio import write_json_atomic

    if args.json:
        common.check_out_file(args.json, "--json", overwrite=args.overwrite)
    dataset, gt_coords = protocol_dataset(args.dataset, args.meta, args.ground_truth, args.gt_coords)
    result = evaluate_files(dataset, args.predictions, args.ground_truth,
                            pred_coords=args.pred_coords, gt_coords=gt_coords, check_units=args.check_units)
    print(f"predictions:  {args.predictions}\nground truth: {args.ground_truth}")
    print(format_summary(result))
    if args.json:
        write_json_atomic(args.json, result, undefined_as_null=True)  # unlabelled joint: null
        print(f"metrics written to {args.json}")
    return 0
