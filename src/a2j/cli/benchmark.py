"""`a2j benchmark data|model`: speed of the data pipeline and of the model, next to baselines.

``data`` lives in ``a2j.data.benchmark``; ``model`` in ``a2j.inference.benchmark``, which is
imported only when ``model`` runs (it pulls in torch and the model zoo): its options are parsed
there, so ``a2j benchmark model --help`` lists them, and a missing module says so instead of
crashing the whole ``a2j`` command.
"""

from __future__ import annotations

import argparse
import importlib
import sys

HELP = "speed benchmarks: the data pipeline (data) and the model (model)"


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
    d.add_argument("--json", dest="json_out", metavar="FILE", help="also write the figures to this JSON file")
    d.add_argument("--no-packed", dest="packed", action="store_false",
                   help="skip the packed-set rows (a2j synth frames on local disk, packed with a2j data pack)")
    d.add_argument("--workers", type=int, help="loader workers of the all-cores rows (default: one per core)")
    d.set_defaults(_bench=_run_data)
    # Options of `model` are defined by a2j.inference.benchmark; collect them raw here ('+' as prefix
    # so that '--x' and '--help' reach that module's own parser unparsed).
    m = sub.add_parser("model", help="model speed per backbone, input size, batch and backend",
                       add_help=False, prefix_chars="+")
    m.add_argument("model_args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    m.set_defaults(_bench=_run_model)
    parser.set_defaults(_bench=None, _parser=parser)


def _run_data(args: argparse.Namespace) -> int:
    from a2j.cli import common
    from a2j.data.benchmark import format_report, run_benchmark
    from a2j.data.specs import get_spec
    from a2j.fileio import write_json_atomic

    if args.frames < 1 or args.repeats < 1:
        raise ValueError("--frames and --repeats must be >= 1")
    if args.json_out:
        common.check_out_file(args.json_out, "--json")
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
    try:
        model_benchmark = importlib.import_module("a2j.inference.benchmark")
    except ImportError as err:
        print(f"a2j benchmark model: not available ({err})", file=sys.stderr)
        return 2
    parser = argparse.ArgumentParser(prog="a2j benchmark model",
                                     description="Model speed per backbone, input size, batch and backend.")
    model_benchmark.add_model_arguments(parser)
    return int(model_benchmark.run_model(parser.parse_args(args.model_args)) or 0)


def run(args: argparse.Namespace) -> int:
    if args._bench is None:
        args._parser.print_help()
        return 0
    return args._bench(args)
