"""`a2j compare`: tables and figures comparing several methods' predictions on one test set."""

from __future__ import annotations

import argparse

from a2j.cli import common
from a2j.cli.evaluate import protocol_dataset, unit_check

HELP = "compare several methods' predictions: markdown tables, success-rate and per-joint figures"


PARENTS = (common.dataset, common.meta, lambda: common.overwrite("an earlier report in --out"), unit_check)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ground-truth", required=True, metavar="GT", help="ground-truth file (as for a2j evaluate)")
    parser.add_argument("methods", nargs="+", metavar="METHOD=FILE",
                        help="prediction files; a bare FILE takes its name from <venue><year>_<DATASET>_<method>.txt")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="folder for report.md, results.json and PNGs (all written, or none)")
    parser.add_argument("--gt-coords", choices=("auto", "uvd", "xyz", "uv"), default="auto",
                        help="coordinates in the ground-truth file (default: as the format states)")
    parser.add_argument("--highlight", action="append", default=[], metavar="METHOD",
                        help="emphasise this method in the figures (repeatable)")


def run(args: argparse.Namespace) -> int:
    from a2j.evaluation.report import compare
    from a2j.evaluation.tables import parse_methods

    common.check_out_dir(args.out)
    common.refuse_earlier(args.out, args.overwrite)
    dataset, gt_coords = protocol_dataset(args.dataset, args.meta, args.ground_truth, args.gt_coords)
    paths = compare(dataset, args.ground_truth, parse_methods(args.methods), args.out,
                    gt_coords=gt_coords, highlight=args.highlight, check_units=args.check_units)
    for kind, path in paths.items():
        print(f"{kind:<11} {path}")
    return 0
