"""`a2j demo`: synthetic hands, a small A2J trained on the CPU, test numbers against a baseline."""

from __future__ import annotations

import argparse
import sys

HELP = "the tour: synthetic NYU-layout hands, train a small A2J on the CPU for fixed epochs, evaluate, draw"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from a2j.demo import DemoSettings

    d = DemoSettings()
    parser.add_argument("--out", default=str(d.out), help=f"output folder (default: {d.out})")
    parser.add_argument("--frames", type=int, default=d.frames, help=f"synthetic training frames (default {d.frames})")
    parser.add_argument("--test-frames", type=int, default=d.test_frames,
                        help=f"held-out synthetic test frames (default {d.test_frames})")
    parser.add_argument("--epochs", type=int, default=d.epochs,
                        help=f"training epochs, always all of them: the figure does not depend on the "
                             f"machine's speed (default {d.epochs})")
    parser.add_argument("--input-size", type=int, default=d.input_size,
                        help=f"crop side in pixels, a multiple of 16 (default {d.input_size}; the paper: 176)")
    parser.add_argument("--backbone", default=d.backbone, help=f"trunk (default {d.backbone})")
    parser.add_argument("--pretrained", action="store_true",
                        help="start the trunk from torchvision's ImageNet weights, as the paper does "
                             "(downloaded once; default: from scratch, nothing to download)")
    parser.add_argument("--batch-size", type=int, default=d.batch_size)
    parser.add_argument("--schedule", choices=("cosine", "step"), default=d.schedule,
                        help=f"learning rate: cosine to 0 over the run, or one x0.1 step at 80%% of it "
                             f"(default {d.schedule})")
    parser.add_argument("--lr", type=float, default=d.lr,
                        help=f"Adam's learning rate at the start (default {d.lr:g}); it falls on the schedule")
    parser.add_argument("--threads", type=int, default=d.threads,
                        help=f"CPU threads (default {d.threads}; 1 is faster on a machine busy with other "
                             "work); the same seed and threads give the same figure")
    parser.add_argument("--precision", default=d.precision,
                        help="auto (bf16-mixed where the CPU has native bfloat16, else 32-true), 32-true, bf16-mixed")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars (logs only)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from a2j.demo import DemoSettings
    from a2j.demo.run import run_demo

    settings = DemoSettings(
        out=Path(args.out), frames=args.frames, test_frames=args.test_frames, epochs=args.epochs,
        input_size=args.input_size, batch_size=args.batch_size, schedule=args.schedule, lr=args.lr,
        threads=args.threads, backbone=args.backbone, pretrained=args.pretrained, precision=args.precision,
        seed=args.seed,
        progress=not args.no_progress,
    )
    from a2j.training.callbacks import TrainingInterrupted

    try:
        run_demo(settings)
    except TrainingInterrupted:
        print(f"a2j demo: interrupted during training; the rendered frames in {settings.out / 'data'} are kept, "
              "and the same command trains again from the start", file=sys.stderr)
        return 130
    return 0
