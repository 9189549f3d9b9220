"""`a2j benchmark data|model|accuracy|live`: speed of the data pipeline and of the model, next to
baselines, the accuracy of every low-precision backend on trained models, and the whole tracked
frame on labelled sequences.

``data`` lives in ``a2j.data.benchmark``; ``model`` in ``a2j.runtime.benchmark``, ``accuracy``
in ``a2j.runtime.accuracy_report`` and ``live`` in ``a2j.inference.live_benchmark``, imported only
when they run (they pull in torch and the model zoo). Options are parsed here; the libraries take typed settings.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from a2j.cli import common
from a2j.runtime.registry import CPU_BACKENDS, CUDA_BACKENDS, OPENVINO_BACKENDS, RULE_FRAMES

HELP = ("speed benchmarks: the data pipeline (data), the model (model), low-precision accuracy (accuracy) and the "
        "whole tracked frame on labelled sequences (live)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="benchmark", metavar="WHAT")
    d = sub.add_parser(
        "data", help="samples/s per core: reading, cropping, augmenting (a2j vs a plain implementation)",
        description="Samples/s on one core for reading, cropping and crop + full training augmentation, "
                    "a2j's pipeline next to a plain per-sample NumPy/OpenCV one, on synthetic frames.",
    )
    d.add_argument("--dataset", default="nyu", help="dataset whose frame size, crop and normalisation to use "
                                                    "(default: %(default)s)")
    d.add_argument("--frames", type=int, default=200, help="synthetic frames per pass (default: %(default)s)")
    d.add_argument("--repeats", type=int, default=5, help="timed passes; the best is kept (default: %(default)s)")
    d.add_argument("--seed", type=int, default=0, help="seed of frames and draws (default: %(default)s)")
    _json_out(d, "also write the figures to this JSON file")
    d.add_argument("--no-packed", dest="packed", action="store_false",
                   help="skip the packed-set rows (a2j synth frames on local disk, packed with a2j data pack)")
    d.add_argument("--workers", type=int, help="loader workers of the all-cores rows (default: one per core)")
    d.set_defaults(_bench=_run_data)
    _add_model(sub)
    _add_accuracy(sub)
    _add_live(sub)
    _add_people(sub)
    parser.set_defaults(_bench=None, _parser=parser)


def _json_out(parser: argparse.ArgumentParser, help: str) -> None:
    parser.add_argument("--json", dest="json_out", default=None, metavar="FILE", help=help)
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --json file")


_CPU, _OPENVINO, _CUDA = (", ".join(names) for names in (CPU_BACKENDS, OPENVINO_BACKENDS, CUDA_BACKENDS))


def _csv(cast=str):
    def parse(text: str) -> tuple:
        items = [t.strip() for t in text.split(",") if t.strip()]
        try:
            return tuple(cast(t) for t in items)
        except ValueError as err:
            raise argparse.ArgumentTypeError(f"could not parse {text!r} as a comma-separated list: {err}") from None

    return parse


def _add_model(sub) -> None:
    m = sub.add_parser("model", help="model speed per backbone, input size, batch and backend",
                       description="Model speed per backbone, input size, batch and backend.")
    m.add_argument("--backbones", type=_csv(), default=("resnet18", "resnet50"),
                   help="comma-separated (default: resnet18,resnet50)")
    m.add_argument("--sizes", type=_csv(int), default=(176, 288), help="input sizes S (default: 176,288)")
    m.add_argument("--batches", type=_csv(int), default=(1, 8), help="batch sizes (default: 1,8)")
    m.add_argument("--backends", type=_csv(), default=None,
                   help=f"comma-separated from {_CPU}, {_OPENVINO} (with a2j[openvino]), {_CUDA} (default: every "
                        "CPU backend installed, CUDA ones with a GPU; CUDA backends are skipped without one)")
    m.add_argument("--joints", type=int, default=None,
                   help="K (default: that of the first dataset with this input size: 14 at 176, 15 at 288)")
    m.add_argument("--checkpoint", default=None,
                   help="benchmark this trained checkpoint (its backbone, size and K) instead of random weights")
    m.add_argument("--threads", type=int, default=1, help="CPU threads for torch, ONNX Runtime, OpenVINO (default: 1)")
    m.add_argument("--warmup", type=int, default=3, help="untimed runs per row (default: %(default)s)")
    m.add_argument("--iters", type=int, default=10, help="timed runs per row, median reported (default: 10)")
    m.add_argument("--eval-crops", type=int, default=16,
                   help="rendered test frames on which each backend is compared with eager (default: %(default)s)")
    m.add_argument("--calibration", type=int, default=32, help="rendered frames calibrating int8 (default: 32)")
    _json_out(m, "write {\"rows\": [...]} to this file")
    m.set_defaults(_bench=_run_model)


def _add_accuracy(sub) -> None:
    a = sub.add_parser(
        "accuracy", help="every low-precision backend of trained models, judged by the accuracy rule",
        description="Trains small A2J models on synthetic hands (or takes --checkpoint) and reports, per backend "
                    "and precision, on rendered labelled test frames against eager float32: the growth of the "
                    "mean and 95th-percentile error against the labels (the accuracy rule), the joint change, "
                    "the batch-1 speed, and the rule's verdict.", parents=[common.accuracy_rule()])
    a.add_argument("--checkpoint", action="append", default=[], metavar="FILE",
                   help="a trained checkpoint (repeatable); without one, --train models are trained first")
    a.add_argument("--train", type=_csv(), default=("resnet50:176", "resnet18:64"), metavar="BACKBONE:SIZE,...",
                   help="models to train on synthetic NYU hands when no --checkpoint is given "
                        "(default: resnet50:176,resnet18:64; the paper's model is resnet50:176)")
    a.add_argument("--frames", type=int, default=300, help="synthetic training frames (default: %(default)s)")
    a.add_argument("--epochs", type=int, default=3, help="training epochs per model (default: %(default)s)")
    a.add_argument("--workdir", default="a2j-accuracy", help="training runs go here (default: %(default)s)")
    a.add_argument("--backends", type=_csv(), default=None,
                   help=f"comma-separated from {_CPU}, {_OPENVINO} (default: every low-precision CPU backend "
                        "installed)")
    a.add_argument("--test-frames", type=int, default=RULE_FRAMES,
                   help="rendered, labelled frames the rule is judged on (default: %(default)s)")
    a.add_argument("--calibration", type=int, default=64,
                   help="rendered frames calibrating int8 (default: %(default)s)")
    a.add_argument("--threads", type=int, default=1, help="CPU threads (default: 1)")
    _json_out(a, "also write the rows to this JSON file")
    a.set_defaults(_bench=_run_accuracy)


def _add_live(sub) -> None:
    v = sub.add_parser(
        "live", help="the whole frame on labelled sequences: per-frame detection, tracking, tracking + filter",
        description="End-to-end a2j live on a labelled split in sequence order (a2j synth --motion), read into "
                    "memory first: FPS of the whole loop next to the network alone, mean error, error on fast "
                    "frames, jitter, crops off the hand, re-acquisition, detections and latency, for per-frame "
                    "detection, tracking, and tracking with the One Euro filter.",
        parents=[common.dataset(required=False, help=common.DATASET_OF_HELP), common.data_root(), common.backend()])
    common.flag_or_positional(v, "--checkpoint", metavar="CHECKPOINT", help=common.CHECKPOINT_HELP)
    v.add_argument("--split", default="test", help="split to replay (default: test)")
    v.add_argument("--frames", type=common.positive_int, default=None, help="the first N frames only (default: all)")
    v.add_argument("--rate", type=common.positive_float, default=30.0,
                   help="frames per second of the sequence: the filter's clock (default: 30)")
    v.add_argument("--threads", type=common.positive_int, default=1, help="CPU threads (default: 1)")
    v.add_argument("--max-hands", type=common.positive_int, default=None, metavar="N",
                   help="hands followed at once (default: as a2j live: 2 for a model with a presence head, else 1); "
                        "a split of a2j synth --two-hands adds the pair's columns")
    _json_out(v, "also write the rows to this JSON file")
    v.set_defaults(_bench=_run_live)


def _add_people(sub) -> None:
    p = sub.add_parser(
        "people", help="several people per frame for a body model, on a split of a2j synth --two-people",
        description="Each frame of a labelled body split that shows two people (a2j synth --two-people) through "
                    "a2j predict's --max-hands path: the share of people the detector boxes, of frames with a "
                    "pose on both, each person's mean error and mAP (10 cm), and with --alone the first "
                    "person's figures when alone in the frame.",
        parents=[common.dataset(required=False, help=common.DATASET_OF_HELP), common.data_root(), common.backend()])
    common.flag_or_positional(p, "--checkpoint", metavar="CHECKPOINT", help=common.CHECKPOINT_HELP)
    p.add_argument("--split", default="test", help="split to read (default: test)")
    p.add_argument("--alone", default=None, metavar="DIR",
                   help="the same split rendered without the second person (a2j synth with the same seed and "
                        "frames, no --two-people): adds the first person's figures alone")
    p.add_argument("--frames", type=common.positive_int, default=None, help="the first N frames only (default: all)")
    p.add_argument("--threads", type=common.positive_int, default=1, help="CPU threads (default: 1)")
    p.add_argument("--max-hands", type=common.positive_int, default=2, metavar="N",
                   help="people found at once (default: 2)")
    _json_out(p, "also write the row to this JSON file")
    p.set_defaults(_bench=_run_people)


def _run_people(args: argparse.Namespace) -> int:
    import dataclasses

    from a2j.fileio import write_json_atomic
    from a2j.inference.people_benchmark import PeopleBenchmarkSettings, format_people, people_benchmark

    if args.json_out:
        common.check_out_file(args.json_out, "--json", overwrite=args.overwrite)
    settings = PeopleBenchmarkSettings(checkpoint=args.checkpoint, data_root=args.data_root,
                                       dataset=common.dataset_of(args), split=args.split, alone=args.alone,
                                       backend=args.backend, threads=args.threads, frames=args.frames,
                                       max_hands=args.max_hands)
    row = people_benchmark(settings)
    print(format_people(row))
    if args.json_out:
        write_json_atomic(args.json_out, {"row": row, "command": "a2j benchmark people",
                                          "settings": dataclasses.asdict(settings)})
    return 0


def _run_live(args: argparse.Namespace) -> int:
    from a2j.inference.live_benchmark import LiveBenchmarkSettings, live_benchmark, write_json

    if args.json_out:
        common.check_out_file(args.json_out, "--json", overwrite=args.overwrite)
    dataset = common.dataset_of(args)
    settings = LiveBenchmarkSettings(checkpoint=args.checkpoint, data_root=args.data_root, dataset=dataset,
                                     split=args.split, backend=args.backend, threads=args.threads,
                                     frames=args.frames, rate=args.rate, max_hands=args.max_hands)
    rows = live_benchmark(settings)
    if args.json_out:
        write_json(args.json_out, rows, settings)
    return 0


def _run_data(args: argparse.Namespace) -> int:
    from a2j.data.benchmark import format_report, run_benchmark
    from a2j.data.specs import get_spec
    from a2j.fileio import write_json_atomic

    if args.frames < 1 or args.repeats < 1:
        raise ValueError("--frames and --repeats must be >= 1")
    if args.json_out:
        common.check_out_file(args.json_out, "--json", overwrite=args.overwrite)
    spec = get_spec(args.dataset)
    result = run_benchmark(spec, frames=args.frames, repeats=args.repeats, seed=args.seed)
    if args.packed:
        from a2j.data.benchmark import packed_benchmark

        result["packed"] = packed_benchmark(spec, frames=args.frames, repeats=args.repeats, seed=args.seed,
                                            workers=args.workers)
    result["command"] = "a2j benchmark data " + " ".join(
        f"--{k} {v}" for k, v in (("dataset", args.dataset), ("frames", args.frames), ("repeats", args.repeats),
                                  ("seed", args.seed))) + ("" if args.packed else " --no-packed")
    print(format_report(result))
    if args.json_out:
        write_json_atomic(args.json_out, result)
        print(f"wrote {args.json_out}")
    return 0


def _run_model(args: argparse.Namespace) -> int:
    from a2j.runtime.benchmark import ModelBenchmarkSettings, benchmark_rows, write_json

    if args.json_out:
        common.check_out_file(args.json_out, "--json", overwrite=args.overwrite)
    settings = ModelBenchmarkSettings(
        backbones=args.backbones, sizes=args.sizes, batches=args.batches, backends=args.backends,
        joints=args.joints, checkpoint=args.checkpoint, threads=args.threads, warmup=args.warmup, iters=args.iters,
        eval_crops=args.eval_crops, calibration=args.calibration)
    rows = benchmark_rows(settings)
    if args.json_out:
        write_json(args.json_out, rows, settings)
        print(f"wrote {len(rows)} rows to {args.json_out}")
    return 0


def _demo_trainer(backbone: str, input_size: int, frames: int, epochs: int, threads: int, folder: Path) -> Path:
    """The models `a2j benchmark accuracy` measures: the demo's pipeline (synthetic hands, a fixed
    number of epochs) at ``backbone`` and ``input_size``, with the paper's 256-channel heads."""
    from a2j.demo import DemoSettings
    from a2j.demo.run import run_demo

    run_demo(DemoSettings(out=folder, frames=frames, test_frames=32, input_size=input_size, epochs=epochs,
                          backbone=backbone, head_channels=256, threads=threads, progress=False))
    return folder / "a2j_demo.safetensors"


def _run_accuracy(args: argparse.Namespace) -> int:
    from a2j.fileio import write_json_atomic
    from a2j.runtime.accuracy_report import AccuracySettings, accuracy_report, format_accuracy

    if args.json_out:
        common.check_out_file(args.json_out, "--json", overwrite=args.overwrite)
    settings = AccuracySettings(
        checkpoints=tuple(args.checkpoint), train=args.train, frames=args.frames, epochs=args.epochs,
        workdir=args.workdir, backends=args.backends, test_frames=args.test_frames, calibration=args.calibration,
        rule=common.rule_of(args), threads=args.threads)
    rows = accuracy_report(settings, train=_demo_trainer)
    print(format_accuracy(rows))
    if args.json_out:
        write_json_atomic(args.json_out, {"rows": rows, "command": "a2j benchmark accuracy"})
        print(f"wrote {len(rows)} rows to {args.json_out}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args._bench is None:
        args._parser.print_help()
        return 0
    return args._bench(args)
