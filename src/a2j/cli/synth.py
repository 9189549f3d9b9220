"""`a2j synth`: write a synthetic dataset in a dataset's native layout."""

from __future__ import annotations

import argparse

from a2j.cli import common

HELP = "generate synthetic depth frames (articulated hand or body) in a dataset's native layout"

PARENTS = (common.progress,)

_DATASETS = ("nyu", "icvl", "msra", "hands2017", "itop-side", "itop-top", "k2hpd", "custom")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common.flag_or_positional(parser, "--out", metavar="DIR", help="output folder (created if missing)")
    parser.add_argument("--dataset", required=True, choices=_DATASETS, help="native layout to write")
    parser.add_argument("--frames", type=int, default=100, help="frames per split (default 100)")
    parser.add_argument("--test-frames", type=int, default=None, help="frames of the test split (default: --frames)")
    parser.add_argument("--seed", type=int, default=0, help="random seed; same seed, same bytes (default 0)")
    parser.add_argument("--split", choices=("train", "test", "both"), default="both",
                        help="which split(s) to write (default both; MSRA has none and writes one set)")
    parser.add_argument("--kind", choices=("hand", "body"), default="hand",
                        help="custom layout only: a hand (21 joints) or a body (ITOP's 15 joints)")
    parser.add_argument("--workers", type=int, default=None,
                        help="rendering processes (default: one per CPU core, at most 8; any number gives the "
                             "same bytes)")
    parser.add_argument("--motion", action="store_true",
                        help="render continuous sequences in frame order, for tracking: a hand that moves, turns and "
                             "articulates (sometimes a ball beside it, or the hand leaving the image and coming "
                             "back), or a person who steps, turns and moves the limbs (sometimes walking out of "
                             "the image and back)")
    parser.add_argument("--sequence-frames", type=common.positive_int, default=100,
                        help="with --motion: frames per sequence (default 100)")
    parser.add_argument("--two-hands", type=float, default=0.0, metavar="F",
                        help="share F of the frames (with --motion: of the sequences) that show a left hand beside the "
                             "right one, labelled in a2j_hands_<split>.json (hand layouts; default: 0)")
    parser.add_argument("--two-people", type=float, default=0.0, metavar="F",
                        help="share F of the frames (with --motion: of the sequences) that show a second person beside "
                             "the first, labelled in a2j_people_<split>.json (body layouts; default: 0)")
    parser.add_argument("--empty-frames", type=float, default=0.0, metavar="F",
                        help="render this share of the frames (0 <= F < 1) without the hand or person: the scene "
                             "and a forearm, ball or box where it would be; named in a2j_empty_<split>.txt, which "
                             "every reader reads (the negatives a presence score learns from; default 0)")
    # the shared --no-progress comes from PARENTS; --quiet is its older spelling, kept, hidden
    parser.add_argument("--quiet", dest="no_progress", action="store_true", help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    from a2j.data.synth import write_dataset
    from a2j.data.synth.generate import default_workers, layout_kind

    common.check_out_dir(args.out)
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    kind = layout_kind(args.dataset, args.kind)
    wrong = ("--two-people" if kind == "hand" and args.two_people
             else "--two-hands" if kind == "body" and args.two_hands else None)
    if wrong:
        right = "--two-hands" if kind == "hand" else "--two-people"
        raise ValueError(f"{wrong} is for {'body' if kind == 'hand' else 'hand'} layouts; {args.dataset} is a {kind} "
                         f"layout: give {right}")

    summary = write_dataset(args.dataset, args.out, args.frames, seed=args.seed, split=args.split,
                            test_frames=args.test_frames, kind=args.kind, progress=not args.no_progress,
                            workers=default_workers() if args.workers is None else args.workers,
                            sequence_frames=args.sequence_frames if args.motion else 0,
                            empty_fraction=args.empty_frames,
                            second_fraction=args.two_hands if kind == "hand" else args.two_people)
    print(summary.line())
    return 0
