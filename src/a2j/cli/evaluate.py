"""`a2j evaluate`: score one prediction file against the ground truth with the dataset's protocol."""

from __future__ import annotations

import argparse

from a2j.cli import common

HELP = "evaluate a prediction file against ground truth (mean error, success rate, ITOP mAP, K2HPD PDJ)"

_COORDS = ("auto", "uvd", "xyz", "uv")


PARENTS = (common.dataset, common.meta, lambda: common.json_out("also write the metrics as JSON to FILE (atomically)"),
           lambda: common.overwrite("an existing --json file"), common.unit_check)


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
    dataset, gt_coords = common.protocol_dataset(args.dataset, args.meta, args.ground_truth, args.gt_coords)
    result = evaluate_files(dataset, args.predictions, args.ground_truth,
                            pred_coords=args.pred_coords, gt_coords=gt_coords, check_units=args.check_units)
    print(f"predictions:  {args.predictions}\nground truth: {args.ground_truth}")
    print(format_summary(result))
    if args.json:
        write_json_atomic(args.json, result, undefined_as_null=True)  # unlabelled joint: null
        print(f"metrics written to {args.json}")
    return 0
