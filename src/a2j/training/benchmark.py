"""Training throughput on the CPU: what the frame cache, channels-last and bf16 autocast buy (the demo's settings).

    python -m a2j.training.benchmark [--frames 256] [--steps 24] [--input-size 96] [--batch-size 32]
                                     [--head-channels 256[,128,...]]

Renders a small synthetic NYU-layout set once, then runs real ``a2j train`` steps (Lightning,
data loader with one worker, augmentation, validation off) for each setting in turn and prints
the training samples/s measured between the end of step 4 and the last step. The baseline is
float32 without the cache at the first head width, in the same run; each width runs every
setting. The bf16 rows run only where the CPU computes bfloat16 natively (AVX-512 BF16 / AMX;
elsewhere oneDNN emulates it, several times slower than float32). Prints a JSON line per
setting with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from a2j.data.synth import write_dataset
from a2j.training.loading import load_config, with_values
from a2j.training.run import cpu_precision, train

__all__ = ["measure", "main"]

# name: (precision, frame cache, channels-last)
SETTINGS = {
    "float32, no cache": ("32-true", False, False),
    "float32 + frame cache": ("32-true", True, False),
    "float32 + cache + channels-last": ("32-true", True, True),
    "bf16-mixed + frame cache": ("bf16-mixed", True, False),
    "bf16-mixed + cache + channels-last": ("bf16-mixed", True, True),
}


WARM_STEPS = 4  # first steps (allocations, oneDNN kernel choice) are not timed


def measure(root: Path, run_dir: Path, *, precision: str, cache: bool, steps: int, input_size: int,
            batch_size: int, threads: int, channels_last: bool = False, head_channels: int = 256) -> float:
    """Training samples/s of ``steps`` steps (the first 4 are warm-up)."""
    import torch
    from lightning.pytorch.callbacks import Callback

    class Clock(Callback):
        def __init__(self) -> None:
            self.times: list[float] = []

        def on_train_batch_end(self, *args) -> None:
            self.times.append(time.perf_counter())

    torch.set_num_threads(threads)
    clock = Clock()
    config = with_values(load_config("synth-hand"), {
        "data.root": root, "model.input_size": input_size, "data.batch_size": batch_size, "data.num_workers": 1,
        "data.cache_frames": cache, "data.val_fraction": 0, "model.pretrained": False,
        "trainer.run_dir": run_dir, "trainer.accelerator": "cpu", "trainer.devices": 1, "trainer.precision": precision,
        "trainer.channels_last": channels_last, "trainer.max_steps": steps, "trainer.progress_bar": False,
        "trainer.tensorboard": False, "trainer.export": False, "trainer.checkpoint_every_n_steps": 0,
        "optim.epochs": 1000, "model.head_channels": head_channels,
    })
    train(config, callbacks=(clock,), log=lambda *_: None)
    warm = WARM_STEPS
    return (len(clock.times) - 1 - warm) * batch_size / (clock.times[-1] - clock.times[warm])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=256)
    parser.add_argument("--steps", type=int, default=24)
    parser.add_argument("--input-size", type=int, default=96)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--head-channels", default="256",
                        help="comma-separated widths of the heads' 3x3 convolutions (default 256, the paper's)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        widths = [int(w) for w in args.head_channels.split(",")]
    except ValueError:
        parser.error(f"--head-channels: comma-separated integers, got {args.head_channels!r}")
    if args.steps < WARM_STEPS + 2:  # a rate needs two timed steps after the warm-up
        parser.error(f"--steps must be at least {WARM_STEPS + 2} (the first {WARM_STEPS} are warm-up, not timed)")

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        write_dataset("nyu", root, frames=args.frames, split="train", progress=False)
        native_bf16 = cpu_precision("auto") == "bf16-mixed"
        rates = {}
        for width in widths:
            for i, (name, (precision, cache, channels_last)) in enumerate(SETTINGS.items()):
                if precision.startswith("bf16") and not native_bf16:
                    continue
                rates[f"heads {width}, {name}"] = measure(
                    root, Path(tmp) / f"run{width}-{i}", precision=precision, cache=cache, steps=args.steps,
                    input_size=args.input_size, batch_size=args.batch_size, threads=args.threads,
                    channels_last=channels_last, head_channels=width)
        first = next(iter(rates))  # the baseline: the first setting measured, at the first width
        base = rates[first]
        print(f"A2J ResNet-18 training at {args.input_size}x{args.input_size}, batch {args.batch_size}, "
              f"{args.threads} threads + 1 loader worker, synthetic NYU frames (640x480 PNG)")
        for name, rate in rates.items():
            shown = f"{name} (baseline)" if name == first else name
            print(f"  {shown:<48} {rate:7.1f} samples/s   {rate / base:4.2f}x")
            if args.json:
                print(json.dumps({"setting": shown, "samples_per_s": rate, "speedup": rate / base}))
        if not native_bf16:
            print("  (no bf16 rows: this CPU has no native bfloat16, AVX-512 BF16 or AMX)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
