"""`a2j train`: train A2J with a preset or a config file, on one or many GPUs, resumable."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from a2j import signals
from a2j.cli import common

HELP = "train A2J with a paper preset or a config file (one GPU, several, several nodes); resumable"

_EPILOG = """\
examples:
  a2j train --config nyu data.root=/data/nyu_hand_dataset_v2
  a2j train --config itop-side data.root=/data/itop trainer.devices=4 trainer.strategy=ddp
  a2j train --config my.yaml optim.lr=1e-4 trainer.run_dir=runs/exp2
  a2j train --config msra --data-root /data/msra --option test_subject=3   # one fold; all nine: a2j folds
  a2j train --config nyu data.root=/data/nyu --resume        # continue runs/nyu after a crash
  a2j train --resume runs/nyu                                 # the same, config from runs/nyu/config.json
  a2j train --list-presets
See docs/training.md for multi-GPU, torchrun and SLURM commands.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = _EPILOG
    parser.add_argument("--config", "-c", metavar="CONFIG",
                        help="a preset name (see --list-presets) or a YAML/JSON config file")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                        help="dotted overrides, e.g. optim.lr=1e-3 data.root=/data/nyu (unknown keys are errors)")
    parser.add_argument("--data-root", metavar="DIR", help="the dataset folder: shorthand for data.root=DIR")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="reader option, as for a2j test, e.g. --option test_subject=3 (msra's fold): shorthand "
                             "for data.reader_options.KEY=VALUE; stored in the checkpoint; repeatable")
    parser.add_argument("--resume", nargs="?", const=True, default=False, metavar="RUN_DIR",
                        help="continue from the run folder's checkpoints/last.ckpt (the config's "
                             "trainer.run_dir, or RUN_DIR with its saved config.json)")
    parser.add_argument("--list-presets", nargs="?", const="all", default=None, metavar="PRESET",
                        help="print the presets, value by value with where each value comes from, and exit "
                             "(one preset when named)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config as JSON and exit")


def _stored_config(run_dir: str | Path):
    """The config a run folder holds (``config.json``, else the copy inside ``checkpoints/last.ckpt``),
    or None when the folder holds no run."""
    from a2j.training.config import TrainConfig
    from a2j.training.run import config_from_checkpoint, last_checkpoint_path

    saved = Path(run_dir) / "config.json"
    if saved.is_file():
        try:
            values = json.loads(saved.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as err:
            raise ValueError(f"--resume {run_dir}: {saved} is not a JSON config ({err})") from None
    else:
        saved = last_checkpoint_path(run_dir)
        if not saved.is_file():
            return None
        values = config_from_checkpoint(saved)
    return TrainConfig.from_dict(values, source=str(saved))


def _resolve(args: argparse.Namespace):
    from a2j.training.loading import apply_overrides, load_config

    if isinstance(args.resume, str) and common.is_override(args.resume) and not Path(args.resume).exists():
        # `--resume optim.epochs=40`: argparse gave the override to --resume's optional RUN_DIR
        args.overrides, args.resume = [args.resume, *args.overrides], True
    resume_dir = args.resume if isinstance(args.resume, str) else None
    if args.config:
        config = load_config(args.config, args.overrides)
        if resume_dir is not None and Path(config.trainer.run_dir) != Path(resume_dir):
            # The folder named on the command line wins over the config's default.
            config.trainer.run_dir = resume_dir
        if args.resume and not config.data.root:
            # `--config nyu --resume`: the data folder the run was started with
            stored = _stored_config(config.trainer.run_dir)
            if stored is not None and stored.data.root:
                config.data.root = stored.data.root
    elif resume_dir is not None:
        config = _stored_config(resume_dir)
        if config is None:
            raise FileNotFoundError(f"--resume {resume_dir}: no run here (neither config.json nor "
                                    "checkpoints/last.ckpt)")
        config.trainer.run_dir = resume_dir
        config = apply_overrides(config, args.overrides)
    else:
        raise ValueError("--config is required (a preset such as nyu, or a YAML/JSON file); see --list-presets")
    return config


def run(args: argparse.Namespace) -> int:
    if args.list_presets is not None:
        print_presets(None if args.list_presets == "all" else args.list_presets)
        return 0
    if args.data_root:
        args.overrides = [*args.overrides, f"data.root={args.data_root}"]
    args.overrides = [*args.overrides, *option_overrides(args.option)]
    config = _resolve(args)
    if args.print_config:
        print(json.dumps(config.to_dict(), indent=2))
        return 0

    from a2j.training.callbacks import TrainingInterrupted
    from a2j.training.run import train

    try:
        result = train(config, resume=bool(args.resume))
    except TrainingInterrupted as stop:
        run_dir = config.trainer.run_dir
        where = (f"at step {stop.step}, last.ckpt saved" if stop.saved
                 else "at once; last.ckpt is the last scheduled one")
        print(f"a2j train: interrupted {where}; continue with `a2j train --resume {run_dir}`", file=sys.stderr)
        return signals.exit_status()
    except RuntimeError as err:
        if "DataLoader worker" not in str(err):
            raise
        # torch: "DataLoader worker (pid 123) is killed by signal: Killed." (the OOM killer, most often)
        why = str(err).split(":", 1)[1].strip().rstrip(".") if "by signal:" in str(err) else "it exited"
        print(f"a2j train: error: a data-loading worker was killed ({why}), most likely for memory: lower "
              f"data.num_workers or data.batch_size; last.ckpt is kept; continue with `a2j train --resume "
              f"{config.trainer.run_dir}`", file=sys.stderr)
        return 1
    best = (f"best {result.monitor} = {result.best_score:.4g} ({result.best_checkpoint})" if result.best_score
            is not None else "no validation ran (no held-out frames, or the run ended inside its first epoch), so "
            "there is no best checkpoint")
    where = (f"after {result.epoch} full epoch(s) and {result.stopped_in[1]} of {result.stopped_in[2]} batches of "
             f"epoch {result.stopped_in[0]}" if result.stopped_in else f"after {result.epoch} epoch(s)")
    print(f"a2j train: done {where}, step {result.global_step}; {best}")
    for kind, path in result.exported.items():
        print(f"a2j train: {kind} weights: {path}")
    return 0


def option_overrides(items: list[str]) -> list[str]:
    """``--option KEY=VALUE`` as the config overrides ``data.reader_options.KEY=VALUE``."""
    from a2j.training.loading import parse_override

    return [f"data.reader_options.{k}={v}" for k, v in (parse_override(i, "--option", "test_subject=1")
                                                         for i in items)]


def print_presets(name: str | None = None) -> None:
    """The presets' summary, then each preset's settings with their source (``a2j.training.presets``)."""
    from a2j.data.specs import get_spec
    from a2j.training.config import TrainConfig
    from a2j.training.presets import PRESETS, SOURCES, preset_dict, provenance

    names = list(PRESETS) if name is None else [name]
    print(f"{'preset':<16} {'dataset':<10} {'model':<9} {'input':>5} {'batch':>5} {'epochs':>6} {'decay':>14}  loss")
    for n in names:
        c = TrainConfig.from_dict(preset_dict(n), source=f"preset {n!r}")
        size = c.model.input_size or get_spec(c.data.dataset).input_size
        decay = f"x{c.optim.decay_factor:g}/{c.optim.decay_every}ep"
        print(f"{n:<16} {c.data.dataset:<10} {c.model.backbone:<9} {size!s:>5} {c.data.batch_size:>5} "
              f"{c.optim.epochs:>6} {decay:>14}  {c.loss.variant} (alpha {c.loss.alpha:g}, lambda {c.loss.lam:g})")
    print("\nsources: " + "; ".join(f"[{k}] {v}" for k, v in SOURCES.items()))
    for n in names:
        print(f"\n{n}:")
        for s in provenance(n):
            value = ",".join(f"{v:g}" for v in s.value) if isinstance(s.value, list) else s.value
            note = f"  {s.note}" if s.note else ""
            print(f"  {s.key:<26} {value!s:<12} [{s.source}]{note}")
        print("  (every other key: TrainConfig's default; see --config NAME --print-config)")
