"""`a2j folds`: a dataset's cross-validation protocol in one command (MSRA: 9 folds, one subject out each)."""

from __future__ import annotations

import argparse
import sys

from a2j import signals
from a2j.cli import common

HELP = "train and test every fold of a cross-validated dataset (MSRA: leave one subject out); resumable"

_EPILOG = """\
examples:
  a2j folds --config msra --data-root /data/msra --out runs/msra-folds
  a2j folds --config msra --data-root /data/msra --out runs/msra-folds --folds 0,1 trainer.devices=2
Each fold trains in OUT/fold-F (as a2j train would, with --option test_subject=F) and is tested on its
held-out subject; OUT/folds.json holds each fold and the means. Run the same command again after an
interruption: finished folds are kept, an interrupted training resumes exactly.
"""


def _folds(text: str) -> list[int]:
    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected fold numbers separated by commas, e.g. 0,3, got {text!r}") from None


PARENTS = (common.device,)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = _EPILOG
    parser.add_argument("--config", "-c", required=True, metavar="CONFIG",
                        help="training preset (e.g. msra) or YAML/JSON config, as for a2j train")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides of the config, as for a2j train")
    parser.add_argument("--data-root", metavar="DIR", help="the dataset folder: shorthand for data.root=DIR")
    parser.add_argument("--out", required=True, metavar="OUT", help="folder of the folds' runs and results "
                        "(new, or one to continue)")
    parser.add_argument("--folds", type=_folds, metavar="F,F", help="only these folds (default: all)")
    parser.add_argument("--batch-size", type=common.positive_int, default=32, help="test batch size")
    parser.add_argument("--workers", type=int, default=0, help="test data loader worker processes")


def run(args: argparse.Namespace) -> int:
    from a2j.data.specs import get_spec
    from a2j.training.loading import load_config

    if args.data_root:
        args.overrides = [*args.overrides, f"data.root={args.data_root}"]
    common.check_out_dir(args.out)
    config = load_config(args.config, args.overrides)
    device = common.resolve_device(args.device)
    if config.data.dataset != "custom":  # refused before the training stack loads
        from a2j.crossval import fold_plan

        fold_plan(get_spec(config.data.dataset), args.folds)
    if not config.data.root:
        raise ValueError("data.root is not set: pass --data-root DIR (the dataset folder in its native layout)")
    common.check_input_dir(config.data.root, "--data-root")

    from a2j.crossval import run_folds
    from a2j.training.callbacks import TrainingInterrupted
    try:
        summary = run_folds(config, args.out, folds=args.folds, device=device, batch_size=args.batch_size,
                            workers=args.workers)
    except TrainingInterrupted:
        print("a2j folds: interrupted; finished folds are kept; run the same command to continue", file=sys.stderr)
        return signals.exit_status()
    key = summary["fold_option"]
    print(f"{'fold':<16} {'frames':>7} {'mean error':>11}")
    for f in summary["folds"]:
        print(f"{key + '=' + str(f['fold']):<16} {f['frames']:>7} {f['mean_error_mm']:>8.2f} mm")
    part = ("" if summary["folds_done"] == summary["folds_total"]
            else f" ({summary['folds_done']} of {summary['folds_total']} folds)")
    print(f"a2j folds: {summary['dataset']} mean error {summary['mean_error_mm']:.2f} mm, the mean over folds{part}; "
          f"{summary['mean_error_mm_frames']:.2f} mm over all {summary['frames']} held-out frames")
    print(f"a2j folds: written to {args.out}/folds.json")
    return 0
