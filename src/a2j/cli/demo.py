"""`a2j demo`: synthetic hands, a small A2J trained on the CPU, test numbers against a baseline."""

from __future__ import annotations

import argparse
import sys

from a2j import signals

HELP = "the tour: synthetic NYU-layout hands, train a small A2J on the CPU for fixed epochs, evaluate, draw"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from a2j.demo import DemoSettings

    d, long = DemoSettings(), DemoSettings.long()

    def default(name: str, unit: str = "") -> str:
        a, b = getattr(d, name), getattr(long, name)
        return f"default {a}{unit}" + (f"; --long: {b}{unit}" if a != b else "")

    # Defaults are None: a flag left out takes the recipe's value (the ten-minute one, or --long's).
    parser.add_argument("--out", default=str(d.out), help=f"output folder (default: {d.out})")
    parser.add_argument("--long", action="store_true",
                        help="the longer recipe: 3,000 frames, 20 epochs (1,700 steps) at 64x64 with the paper's "
                             "256-channel heads, about 22 mm in 20 minutes on 2 cores; flags beside it override it")
    parser.add_argument("--frames", type=int, help=f"synthetic training frames ({default('frames')})")
    parser.add_argument("--test-frames", type=int, help=f"held-out synthetic test frames ({default('test_frames')})")
    parser.add_argument("--epochs", type=int,
                        help=f"training epochs, always all of them: the figure does not depend on the "
                             f"machine's speed ({default('epochs')})")
    parser.add_argument("--input-size", type=int,
                        help=f"crop side in pixels, a multiple of 16 ({default('input_size')}; the paper: 176)")
    parser.add_argument("--head-channels", type=int,
                        help=f"width of each head's 3x3 convolutions ({default('head_channels')}; the paper: 256)")
    parser.add_argument("--backbone", help=f"trunk ({default('backbone')})")
    parser.add_argument("--pretrained", action="store_true", default=None,
                        help="start the trunk from torchvision's ImageNet weights, as the paper does "
                             "(downloaded once; default: from scratch, nothing to download)")
    parser.add_argument("--batch-size", type=int, help=f"training frames per step ({default('batch_size')})")
    parser.add_argument("--schedule", choices=("cosine", "step"),
                        help=f"learning rate: cosine to 0 over the run, or one x0.1 step at 80%% of it "
                             f"({default('schedule')})")
    parser.add_argument("--lr", type=float,
                        help=f"Adam's learning rate at the start ({default('lr')}); it falls on the schedule")
    parser.add_argument("--threads", type=int,
                        help=f"CPU threads ({default('threads')}; 1 is faster on a machine busy with other "
                             "work); the same seed and threads give the same figure")
    parser.add_argument("--precision",
                        help="auto (bf16-mixed where the CPU has native bfloat16, else 32-true; the default), "
                             "32-true, bf16-mixed")
    parser.add_argument("--seed", type=int,
                        help=f"seed of the rendering, the split, the initialisation and the augmentation "
                             f"({default('seed')})")
    parser.add_argument("--presence", action="store_true", default=None,
                        help="also render a quarter more frames without a hand (a forearm, a ball, a box or the "
                             "scene alone), train the presence head on them, and report its ROC AUC and false "
                             "positives on the test frames (about a third longer)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars (logs only)")


def run(args: argparse.Namespace) -> int:
    from dataclasses import fields
    from pathlib import Path

    from a2j.demo import DemoSettings
    from a2j.demo.run import run_demo

    # the settings this command has a flag for and was given (out and progress are set below)
    given = {f.name: getattr(args, f.name) for f in fields(DemoSettings)
             if f.name not in ("out", "progress") and getattr(args, f.name, None) is not None}
    recipe = DemoSettings.long if args.long else DemoSettings
    settings = recipe(out=Path(args.out), progress=not args.no_progress, **given)
    from a2j.training.callbacks import TrainingInterrupted

    try:
        run_demo(settings)
    except TrainingInterrupted:
        print(f"a2j demo: interrupted during training; the rendered frames in {settings.out / 'data'} are kept, "
              "and the same command trains again from the start", file=sys.stderr)
        return signals.exit_status()
    return 0
