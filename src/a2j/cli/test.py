"""`a2j test`: run a checkpoint over a dataset's test split, write the prediction file, print the metrics."""

from __future__ import annotations

import argparse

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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = _EPILOG
    parser.add_argument("--dataset", required=True,
                        help="nyu, icvl, msra, hands2017, itop-side, itop-top, k2hpd or custom")
    parser.add_argument("--data-root", required=True, help="the dataset folder in its native layout")
    parser.add_argument("--checkpoint", required=True,
                        help="a2j .safetensors, a Lightning .ckpt from `a2j train`, an exported .onnx / TorchScript "
                        "file, or the authors' .pth")
    prior = parser.add_mutually_exclusive_group()
    prior.add_argument("--centers", help="hand centre file (e.g. nyu_center_test.mat); default: the usual "
                       "file in the data root, else centres from the labels")
    prior.add_argument("--boxes", help="body box file (e.g. itop_side_bndbox_test.mat)")
    parser.add_argument("--out", required=True, help="prediction file to write (atomically)")
    parser.add_argument("--format", default="auto", help="uvd-txt, hands2017, result-mat, a2j-npz (see below)")
    parser.add_argument("--split", default="test", help="split to run over (default: test)")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="reader option, e.g. --option kinect=1 or --option test_subject=3 (repeatable)")
    parser.add_argument("--metrics-json", metavar="FILE", help="also write the metrics as JSON")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--workers", type=int, default=2, help="data loader worker processes")
    parser.add_argument("--device", default="auto", help="cpu, cuda, cuda:1 ... (default: cuda when available)")


def _reader_options(items: list[str]) -> dict:
    import yaml

    options = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--option {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        options[key.strip()] = yaml.safe_load(value)
    return options


def run(args: argparse.Namespace) -> int:
    import json

    from a2j.data.readers import open_dataset
    from a2j.evaluation.predictions import atomic_write
    from a2j.evaluation.protocol import evaluate
    from a2j.evaluation.report import format_summary
    from a2j.inference.predictor import Predictor
    from a2j.inference.split import predict_split, resolve_format, write_predictions

    fmt = resolve_format(args.out, args.format)  # fail before the slow part
    options = _reader_options(args.option)
    if args.centers:
        options["centers"] = args.centers
    if args.boxes:
        options["boxes"] = args.boxes
    reader = open_dataset(args.dataset, args.data_root, split=args.split, **options)
    if len(reader) == 0:
        raise ValueError(f"{args.data_root}: the {args.split!r} split of {args.dataset} has no frames")
    # Any checkpoint kind (a2j, Lightning, authors' .pth, exported ONNX/TorchScript); the frames'
    # facts come from the reader, the crop and normalisation from the checkpoint.
    predictor = Predictor(args.checkpoint, device=args.device, dataset=args.dataset, batch_size=args.batch_size,
                          data=reader.spec)
    meta = predictor.metadata
    prior = getattr(reader, "prior_source", "unknown")
    print(f"a2j test: {len(reader)} frames of {args.dataset}/{args.split}; {meta.get('architecture')} checkpoint, "
          f"{meta.get('preprocessing', 'a2j')} preprocessing at {meta.get('input_size')} px; priors: {prior}")
    if prior == "labels":
        print("a2j test: note: no centre/box file: crops are placed from the ground-truth labels, which makes "
              "the numbers optimistic; pass --centers/--boxes for the published protocol")
    preds = predict_split(predictor, meta, reader, batch_size=args.batch_size, num_workers=args.workers,
                          source=args.checkpoint)
    write_predictions(args.out, preds, fmt)
    print(f"a2j test: predictions ({fmt}) written to {args.out}")
    gt = getattr(reader, "joints_uvd", None)
    if gt is None:
        print("a2j test: this split has no labels; no metrics (submit the file to the benchmark)")
        return 0
    result = evaluate(preds.spec, preds.uvd, gt[..., : preds.uvd.shape[-1]])
    print(format_summary(result))
    if args.metrics_json:
        with atomic_write(args.metrics_json, "w") as f:
            json.dump(result, f, indent=1)
        print(f"a2j test: metrics written to {args.metrics_json}")
    return 0
