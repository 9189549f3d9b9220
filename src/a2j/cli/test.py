"""`a2j test`: run a checkpoint over a dataset's test split, write the prediction file, print the metrics."""

from __future__ import annotations

import argparse
import sys

from a2j.cli import common

HELP = "run a checkpoint (a2j or the authors' .pth) over a test split; write predictions and print metrics"

_EPILOG = """\
examples:
  a2j test --dataset nyu --data-root /data/nyu --checkpoint NYU.pth --centers nyu_center_test.mat --out nyu.txt
  a2j test --dataset itop-side --data-root /data/itop --checkpoint runs/itop-side/best.safetensors \\
      --boxes itop_side_bndbox_test.mat --out itop_side.mat
  a2j test --dataset hands2017 --data-root /data/hands2017 --checkpoint HANDS2017.pth --format hands2017 \\
      --out results.txt
Formats (--format, default from the suffix: .txt uvd-txt, .mat result-mat, .npz a2j-npz):
  uvd-txt     one line per frame, u v d per joint (the community format of the hand datasets)
  hands2017   frame name<TAB>x y z per joint (the HANDS2017 submission)
  result-mat  the authors' resultUVD .mat (ITOP)
  a2j-npz     a2j's own .npz
"""


PARENTS = (lambda: common.dataset(required=False, help=common.DATASET_OF_HELP), common.data_root, common.reader,
           common.priors, common.device, common.threads,
           common.backend, lambda: common.json_out("also write the metrics as JSON to FILE"),
           lambda: common.overwrite("an existing --out or --json file"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = _EPILOG
    common.flag_or_positional(parser, "--checkpoint", metavar="CHECKPOINT", help=common.CHECKPOINT_HELP)
    parser.add_argument("--out", required=True, help="prediction file to write (atomically)")
    parser.add_argument("--format", default="auto", help="uvd-txt, hands2017, result-mat, a2j-npz (see below)")
    parser.add_argument("--batch-size", type=common.positive_int, default=32)
    parser.add_argument("--workers", type=int, default=2, help="data loader worker processes")


def run(args: argparse.Namespace) -> int:
    from a2j.data.readers import open_dataset
    from a2j.evaluation.tables import format_summary
    from a2j.fileio import write_json_atomic
    from a2j.inference.predictor import Predictor
    from a2j.inference.split import predict_split, resolve_format, score_split, write_predictions

    common.check_out_file(args.out)
    common.refuse_earlier(args.out, args.overwrite)
    fmt = resolve_format(args.out, args.format)  # fail before the slow part
    if args.json:
        common.check_out_file(args.json, "--json", overwrite=args.overwrite)
    common.check_input_dir(args.data_root)
    common.dataset_of(args)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    device = common.resolve_device(args.device)
    options = common.parse_options(args.option, args.centers, args.boxes)

    def open_predictor(data):
        # Any checkpoint kind (a2j, Lightning, authors' .pth, exported ONNX/TorchScript); the frames'
        # facts come from the reader, the crop and normalisation from the checkpoint.
        return Predictor(args.checkpoint, device=device, backend=args.backend, dataset=args.dataset,
                         batch_size=args.batch_size, data=data, threads=args.threads)

    predictor = fold_from_checkpoint(args, options, open_predictor)
    reader = open_dataset(args.dataset, args.data_root, split=args.split, **options)
    if len(reader) == 0:
        raise ValueError(f"{args.data_root}: the {args.split!r} split of {args.dataset} has no frames")
    predictor = predictor or open_predictor(reader.spec)
    meta = predictor.metadata
    prior = getattr(reader, "prior_source", "unknown")
    print(f"a2j test: {len(reader)} frames of {args.dataset}/{args.split}; {meta.get('architecture')} checkpoint, "
          f"{meta.get('preprocessing', 'a2j')} preprocessing at {meta.get('input_size')} px; priors: {prior}")
    if prior == "labels":
        print("a2j test: note: no centre/box file: crops are placed from the ground-truth labels, which makes "
              "the numbers optimistic; pass --centers/--boxes for the published protocol")
    preds = predict_split(predictor, meta, reader, batch_size=args.batch_size, num_workers=args.workers,
                          source=args.checkpoint, spec=predictor.spec)
    write_predictions(args.out, preds, fmt)
    print(f"a2j test: predictions ({fmt}) written to {args.out}")
    scored = score_split(preds, reader)
    if scored is None:
        print("a2j test: this split has no labels; no metrics (submit the file to the benchmark)")
        return 0
    result, gt, mask = scored
    print(format_summary(result))
    _baseline(args, options, reader, preds.spec, result, gt, mask)
    if args.json:
        write_json_atomic(args.json, result, undefined_as_null=True)  # unlabelled joint: null
        print(f"a2j test: metrics written to {args.json}")
    return 0


def fold_from_checkpoint(args: argparse.Namespace, options: dict, open_predictor):
    """For a dataset tested fold by fold (MSRA's ``test_subject``): the fold the checkpoint's training
    held out, put into ``options`` when ``--option`` names none; a different one is said. Returns the
    predictor opened to read it (None when the dataset has no folds)."""
    from a2j.data.specs import DATASETS

    spec = DATASETS.get(args.dataset.strip().lower().replace("_", "-"))
    if spec is None or spec.folds is None or args.split == "all":
        return None
    key = spec.folds[0]
    predictor = open_predictor(spec)
    config = predictor.metadata.get("config") or {}
    stored = ((config.get("data") or {}).get("reader_options") or {}).get(key)
    if key not in options:
        if stored is None:
            raise ValueError(f"--checkpoint {args.checkpoint}: records no {key} (it was not trained by a2j train on "
                             f"one {args.dataset} fold); pass --option {key}=N")
        options[key] = stored
        print(f"a2j test: fold {key}={stored}, the one the checkpoint's training held out")
    elif stored is not None and str(stored) != str(options[key]):
        print(f"a2j test: warning: the checkpoint's training held out {key}={stored}; the frames of --option "
              f"{key}={options[key]} were among its training frames, so these numbers are no test", file=sys.stderr)
    return predictor


def _baseline(args, options, reader, spec, result: dict, gt, mask) -> None:
    """Score the mean-pose baseline beside the model (into ``result``): the mean pose of the
    data root's training split, else of the test frames themselves (then said)."""
    from a2j.data.readers import open_dataset
    from a2j.evaluation.baseline import BASELINE_TEXT, mean_pose_baseline
    from a2j.evaluation.protocol import evaluate

    source, train = "train", reader
    if args.split != "train":
        try:
            train = open_dataset(args.dataset, args.data_root, split="train",
                                 **{k: v for k, v in options.items() if k not in ("centers", "boxes")})
            if getattr(train, "joints_uvd", None) is None:
                raise ValueError("no training labels")
        except (ValueError, OSError):
            train, source = reader, args.split  # e.g. a test-only folder: the test frames' own mean pose
    try:
        base = evaluate(spec, mean_pose_baseline(train, reader, spec)[..., : gt.shape[-1]], gt,
                        mask=None if mask.all() else mask, check_units=False)
    except ValueError as err:  # e.g. no priors to place crops: no baseline, the metrics stand
        print(f"a2j test: no mean-pose baseline ({err})")
        return
    key = "mean_error_mm" if "mean_error_mm" in base else "mean_error_px"
    unit = key.rsplit("_", 1)[1]
    result["baseline_" + key] = base[key]
    result["baseline"] = BASELINE_TEXT + ("" if source == "train" else f" (of the '{source}' frames themselves: no "
                                          "training labels found)")
    verdict = (f"{base[key] / result[key]:.1f}x better" if 0 < result[key] <= base[key]
               else "no better than the baseline: it does not fit these frames" if result[key] > base[key]
               else "exact")
    if "map" in base:  # ITOP's own figure
        result["baseline_map"] = base["map"]
        verdict += f"; mAP {100 * result['map']:.2f} % against the baseline's {100 * base['map']:.2f} %"
    print(f"a2j test: mean-pose baseline {base[key]:.2f} {unit} ({result['baseline']}); "
          f"the model {result[key]:.2f} {unit}, {verdict}")
