"""Option groups shared by the ``a2j`` commands, as argparse parent parsers, and the checks of
the paths a user names, so that the same thing has the same flag, help and refusal everywhere.

A command module lists its groups in ``PARENTS`` (``a2j.cli.build_parser`` passes them to its
subparser); commands with their own subcommands (``a2j data stats``) pass ``parents=`` themselves.
Each factory returns a fresh parser, so ``required=`` may differ per command.

Flags (one name per thing, no short aliases):

``--dataset NAME``   a dataset spec (also: the dataset of an authors' ``.pth`` checkpoint)
``--data-root DIR``  a dataset folder in its native layout
``CHECKPOINT``       the model: the first positional (`a2j test` also takes ``--checkpoint``)
``--out PATH``       what the command writes (folder or file, as its help says)
``--json FILE``      also write the numbers as JSON
``--device DEV``     ``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda``, ``cuda:1``
``--threads N``      CPU threads of torch / ONNX Runtime
``--option K=V``     a reader option (repeatable)
"""

from __future__ import annotations

import argparse
import errno
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from a2j.cli.argtypes import non_negative_float, positive_float, positive_int
from a2j.runtime.registry import CHOICES

if TYPE_CHECKING:
    pass

__all__ = ["DATASETS_HELP", "dataset", "data_root", "device", "threads", "json_out", "reader", "priors",
           "progress", "strict", "presence", "meta", "positive_int", "positive_float",
           "non_negative_float",
           "resolve_device", "parse_options", "check_out_dir", "check_out_file", "check_input_dir",
           "flag_or_positional", "merge_either", "usage_formatter", "is_override"]

DATASETS_HELP = "nyu, icvl, msra, hands2017, itop-side, itop-top, k2hpd or custom"
DATASET_OF_HELP = f"{DATASETS_HELP} (default: the one the checkpoint was made for)"


def _parent() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(add_help=False)


def dataset(*, required: bool = True, help: str | None = None) -> argparse.ArgumentParser:
    """``--dataset NAME``."""
    p = _parent()
    p.add_argument("--dataset", required=required, metavar="NAME", help=help or DATASETS_HELP)
    return p


def dataset_of(args: argparse.Namespace) -> str:
    """``--dataset``, or where it is left out the one ``--checkpoint`` was made for (its metadata, an
    authors' file name); a usage error when neither names one."""
    from a2j.checkpoint import stored_dataset

    args.dataset = args.dataset or stored_dataset(args.checkpoint)
    if not args.dataset:
        raise ValueError(f"--dataset: required, since {args.checkpoint} names no dataset ({DATASETS_HELP})")
    return args.dataset


def data_root(*, required: bool = True) -> argparse.ArgumentParser:
    """``--data-root DIR``."""
    p = _parent()
    p.add_argument("--data-root", required=required, metavar="DIR",
                   help="the dataset folder in its native layout (docs/datasets.md)")
    return p


def device() -> argparse.ArgumentParser:
    """``--device`` (default ``auto``: CUDA when available, else the CPU)."""
    p = _parent()
    p.add_argument("--device", default="auto",
                   help="auto (cuda when available, else cpu), cpu, cuda, cuda:1 ... (default: auto)")
    return p


def backend() -> argparse.ArgumentParser:
    """``--backend`` (default ``native``: the runtime the file needs)."""
    p = _parent()
    p.add_argument("--backend", default="native", choices=CHOICES, metavar="BACKEND",
                   help="native: the file's runtime (openvino for an IR .xml, onnxruntime for .onnx, torchscript "
                        "for an exported .pt, else torch); auto: for a PyTorch checkpoint, a short timed probe "
                        "of torch, ONNX Runtime and OpenVINO (fp32, and bf16 where native) that keeps the "
                        "fastest within the accuracy rule and says what it picked; any other runtime of "
                        "`a2j benchmark model` runs a PyTorch checkpoint converted to it (default: native)")
    return p


def threads() -> argparse.ArgumentParser:
    """``--threads N``."""
    p = _parent()
    p.add_argument("--threads", type=positive_int, default=None,
                   help="CPU threads for torch / ONNX Runtime (default: the library's own choice)")
    return p


def json_out(help: str = "also write the numbers as JSON to FILE (atomically)") -> argparse.ArgumentParser:
    """``--json FILE``."""
    p = _parent()
    p.add_argument("--json", metavar="FILE", help=help)
    return p


def reader(split: str = "test") -> argparse.ArgumentParser:
    """``--split`` and ``--option KEY=VALUE``: how a dataset folder is read."""
    p = _parent()
    p.add_argument("--split", default=split, help=f"split to read (default: {split})")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="reader option, e.g. --option test_subject=3 (msra's fold), --option kinect=2 (nyu); "
                        "repeatable")
    return p


def priors(*, exclusive: bool = True) -> argparse.ArgumentParser:
    """``--centers FILE`` / ``--boxes FILE``: prior files."""
    p = _parent()
    group = p.add_mutually_exclusive_group() if exclusive else p
    group.add_argument("--centers", metavar="FILE",
                       help="hand centre file (.mat centre_pixel, .txt 'u v d' lines, .npy); default: the usual "
                            "file in the data root, else centres from the labels")
    group.add_argument("--boxes", metavar="FILE",
                       help="body box file (.mat FRbndbox_test/bndbox, .txt 'x0 y0 x1 y1' lines, .npy)")
    return p


def accuracy_rule() -> argparse.ArgumentParser:
    """The accuracy rule of low-precision files (``a2j.runtime.accuracy.AccuracyRule``)."""
    p = _parent()
    g = p.add_argument_group("accuracy rule (a low-precision file against the float32 model it came from)")
    g.add_argument("--max-mean-increase", type=non_negative_float, default=0.3, metavar="MM",
                   help="labelled frames: largest growth of the mean 3D error against the labels (default 0.3 mm)")
    g.add_argument("--max-p95-increase", type=non_negative_float, default=1.0, metavar="MM",
                   help="labelled frames: largest growth of the 95th-percentile per-joint error (default 1 mm)")
    g.add_argument("--max-mean-change", type=non_negative_float, default=3.0, metavar="MM",
                   help="unlabelled frames or 2D models: largest mean joint change against float32 (mm; crop px "
                        "in 2D; default 3)")
    g.add_argument("--max-p95-change", type=non_negative_float, default=10.0, metavar="MM",
                   help="unlabelled frames or 2D models: largest 95th-percentile joint change (default 10)")
    return p


def rule_of(args: argparse.Namespace):
    """The ``AccuracyRule`` of the :func:`accuracy_rule` options."""
    from a2j.runtime.accuracy import AccuracyRule

    return AccuracyRule(args.max_mean_increase, args.max_p95_increase, args.max_mean_change, args.max_p95_change)


def progress() -> argparse.ArgumentParser:
    """``--no-progress``."""
    p = _parent()
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def meta() -> argparse.ArgumentParser:
    """``--meta FILE``: the meta.json that makes ``--dataset custom`` a protocol."""
    p = _parent()
    p.add_argument("--meta", metavar="FILE", help="--dataset custom: your dataset's meta.json (default: the "
                   "meta.json beside the ground-truth file)")
    return p


def presence() -> argparse.ArgumentParser:
    """``--presence-threshold``: where a model with a presence head says a hand (person) is in the crop."""
    p = _parent()
    p.add_argument("--presence-threshold", type=float, default=0.5, metavar="P",
                   help="for a model with a presence head (model.presence): a crop whose presence score is under P "
                        "holds no hand (person): \"hands\": [] for the frame, and a tracker detects again "
                        "(default 0.5; models without the head are not affected)")
    return p


def strict() -> argparse.ArgumentParser:
    """``--strict``: an implausible pose (:mod:`a2j.inference.plausible`) is an error, not a warning."""
    p = _parent()
    p.add_argument("--strict", action="store_true",
                   help="an implausible pose (joints far outside their crop or its depth range), or a frame of "
                        "another size than the model's training camera without --intrinsics, stops the run "
                        "with exit 2 (with --skip-bad: skips the frame) instead of a warning (and \"plausible\": "
                        "false in its JSON)")
    return p


def tracking(default: bool) -> argparse.ArgumentParser:
    """The tracker's options (:class:`a2j.inference.tracker.Tracker`): ``--track`` / ``--no-track``,
    ``--no-smooth``, ``--smooth-min-cutoff``, ``--smooth-beta``; ``default``: whether it tracks unasked."""
    from a2j.inference.smoothing import SMOOTH_BETA, SMOOTH_MIN_CUTOFF

    p = _parent()
    g = p.add_mutually_exclusive_group()
    g.add_argument("--track", dest="track", action="store_true", default=default,
                   help="follow the hand: each crop from the previous frame's pose, detection on the whole frame "
                        "only at the start and when the track is lost (frames in sorted order: a sequence)"
                        + (" (default)" if default else ""))
    g.add_argument("--no-track", dest="track", action="store_false",
                   help="find the hand on every frame from scratch (the paper's per-frame protocol)"
                        + ("" if default else " (default)"))
    p.add_argument("--no-smooth", dest="smooth", action="store_false", default=True,
                   help="with tracking: no One Euro filter on the joints")
    p.add_argument("--smooth-min-cutoff", type=positive_float, default=SMOOTH_MIN_CUTOFF, metavar="HZ",
                   help=f"One Euro filter: cutoff of a still hand, Hz (default {SMOOTH_MIN_CUTOFF:g}; lower: "
                        "less jitter, more lag)")
    p.add_argument("--smooth-beta", type=non_negative_float, default=SMOOTH_BETA, metavar="BETA",
                   help=f"One Euro filter: cutoff rise per mm/s of the joints' speed, whatever the model's depth "
                        f"unit (default {SMOOTH_BETA:g}; higher: less lag on fast moves)")
    p.add_argument("--max-hands", type=positive_int, default=None, metavar="N",
                   help="hands (people, for a body model) found at once, each with its own crop and id (default: 2 "
                        "for a hand model with a presence head, which tells a hand from a forearm or a ball, else 1)")
    return p


def bad_frames(skip: bool) -> argparse.ArgumentParser:
    """``--skip-bad`` / ``--stop-on-bad``: what an unusable frame does; ``skip``: the command's default."""
    p = _parent()
    g = p.add_mutually_exclusive_group()
    g.add_argument("--skip-bad", dest="skip_bad", action="store_true", default=skip,
                   help="report an unusable frame (wrong units, no object, unreadable) and go on"
                        + (" (default)" if skip else ""))
    g.add_argument("--stop-on-bad", dest="skip_bad", action="store_false",
                   help="stop at the first unusable frame (exit 2)" + ("" if skip else " (default)"))
    return p


def make_tracker(args: argparse.Namespace, predictor):
    """The Tracker of the options of :func:`tracking`."""
    from a2j.inference.tracker import Tracker, default_max_hands

    return Tracker(predictor, track=args.track, smooth=args.smooth, min_cutoff=args.smooth_min_cutoff,
                   beta=args.smooth_beta, max_hands=args.max_hands or default_max_hands(predictor))


#: What ``--checkpoint`` (or the positional checkpoint) takes, in every command.
CHECKPOINT_HELP = ("a2j .safetensors, a Lightning .ckpt from `a2j train`, an exported .onnx / TorchScript / OpenVINO "
                   ".xml file, or the authors' .pth (NYU.pth, ..., K2HPD.pth: the dataset from its name, else "
                   "--dataset) or its weights enum name (A2J_ResNet50_Weights.NYU: the file in the torch hub cache)")


def flag_or_positional(parser: argparse.ArgumentParser, flag: str, *, metavar: str, help: str,
                       required: bool = True, before: str | None = None) -> None:
    """``flag`` (``--out``, ``--checkpoint``: the same word in every command), whose value may also come
    as a positional (e.g. ``a2j export IN OUT``, ``a2j predict CKPT FRAMES``). :func:`a2j.cli.main`
    merges the two and enforces ``required``. ``before``: the list positional that follows (e.g.
    ``inputs``): with the flag given, the first positional word is that list's first item."""
    dest = flag.lstrip("-").replace("-", "_")
    parser.add_argument(f"_positional_{dest}", nargs="?", metavar=metavar, help=argparse.SUPPRESS)
    action = parser.add_argument(flag, dest=dest, metavar=metavar, help=help + (" (required)" if required else ""))
    action.shown_required = required  # the usage line shows it without brackets (usage_formatter)
    parser.set_defaults(_either=[*(parser.get_default("_either") or []), (dest, flag, required, before)])


def usage_formatter(base: type[argparse.HelpFormatter]) -> type[argparse.HelpFormatter]:
    """``base`` whose usage line shows :func:`flag_or_positional`'s required flags as required
    (argparse itself must treat them as optional: the positional may give the value instead)."""

    class Formatter(base):
        def _format_usage(self, usage, actions, groups, prefix):
            shown = [a for a in actions if getattr(a, "shown_required", False)]
            for a in shown:
                a.required = True
            try:
                return super()._format_usage(usage, actions, groups, prefix)
            finally:
                for a in shown:
                    a.required = False

    return Formatter


_OVERRIDE = re.compile(r"^[a-z_]+(\.[a-z_0-9]+)+=")


def is_override(text: str) -> bool:
    """Whether a command-line word is a config override ``section.key=value``."""
    return bool(_OVERRIDE.match(text))


def merge_either(args: argparse.Namespace, extra: Sequence[str] = ()) -> None:
    """Resolve :func:`flag_or_positional` options in ``args``; a usage error is a ValueError.

    Every word given as a positional (argparse's, then ``extra``: positionals it could not place) is
    taken in order: first by the options whose flag was not given, the rest by the ``before``
    positional that follows (``a2j predict --checkpoint M a b``: frames a, b); a word left over
    means an option was given twice."""
    entries = getattr(args, "_either", None) or ()
    words = []
    for dest, flag, _, _ in entries:
        positional = getattr(args, f"_positional_{dest}")
        delattr(args, f"_positional_{dest}")
        if positional is not None:
            words.append((positional, flag, dest))
    spill = next((before for _, _, _, before in entries if before is not None), None)
    listed = spill is not None and isinstance(getattr(args, spill), list)
    if spill is not None:
        current = getattr(args, spill)
        words += [(w, None, spill) for w in (current if listed else [] if current is None else [current])]
    words += [(w, None, spill) for w in extra]
    for dest, _, _, _ in entries:
        if getattr(args, dest) is None and words:
            setattr(args, dest, words.pop(0)[0])
    if spill is not None and (listed or len(words) <= 1):
        given = [w for w, _, _ in words]
        setattr(args, spill, given if listed else (given[0] if given else None))
        words = []
    if words:
        word, flag, dest = words[0]
        if flag is None:
            raise ValueError(f"unrecognized arguments: {' '.join(w for w, _, _ in words)}")
        raise ValueError(f"{flag} given twice ({getattr(args, dest)!r} and {word!r})")
    for dest, flag, required, _ in entries:
        if required and getattr(args, dest) is None:
            raise ValueError(f"the argument {flag} is required")


# ---------------------------------------------------------------------------------------- values
def resolve_device(name: str, flag: str = "--device") -> str:
    """``auto`` -> ``cuda`` when a GPU is usable, else ``cpu``; anything else checked: a name torch does
    not know is a ValueError (exit 2), a CUDA device this machine lacks an OSError (exit 1)."""
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        device = None
    if device is None or device.type not in ("cpu", "cuda", "mps"):
        raise ValueError(f"{flag} {name}: not a device; use auto, cpu, cuda or cuda:N")
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise OSError(errno.ENODEV, "no CUDA GPU is usable on this machine (use --device cpu or auto)",
                          f"{flag} {name}")
        if device.index is not None and device.index >= count:
            raise OSError(errno.ENODEV, f"this machine has {count} CUDA GPU(s), numbered from 0", f"{flag} {name}")
    return name


def _value(text: str) -> object:
    """A reader option's value: int, float, true/false, else the text."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def parse_options(items: list[str], centers: str | None = None, boxes: str | None = None) -> dict:
    """``--option KEY=VALUE`` pairs plus ``--centers`` / ``--boxes`` as keyword options of a reader."""
    from a2j.training.loading import parse_override

    options: dict = {}
    for item in items:
        key, value = parse_override(item, "--option", "test_subject=1")
        options[key] = _value(value)
    if centers:
        options["centers"] = centers
    if boxes:
        options["boxes"] = boxes
    return options


# ---------------------------------------------------------------------------------------- paths
def check_out_dir(path: str | os.PathLike, flag: str = "--out") -> Path:
    """A folder the command will create or fill: refuse an existing file or a path under one."""
    from a2j.fileio import check_folder

    return check_folder(path, flag)


def overwrite(what: str) -> argparse.ArgumentParser:
    """``--overwrite``: replace ``what`` of an earlier run (only once the new one is complete)."""
    p = _parent()
    p.add_argument("--overwrite", action="store_true",
                   help=f"replace {what} instead of refusing it (the earlier one stays until the new one is complete)")
    return p


def refuse_earlier(path: str | os.PathLike, overwrite: bool, flag: str = "--out") -> None:
    """ValueError when ``path`` already holds a result (a file, or a folder with files) and not ``overwrite``."""
    path = Path(path)
    held = path.is_file() or (path.is_dir() and any(not p.name.startswith(".") for p in path.iterdir()))
    if held and not overwrite:
        raise ValueError(f"{flag} {path}: holds an earlier result; choose another path, or pass --overwrite to "
                         "replace it")


def check_out_file(path: str | os.PathLike, flag: str = "--out", *, suffixes: tuple[str, ...] = (),
                   overwrite: bool | None = None) -> Path:
    """A file the command will write: refuse a folder, a path under a file, a wrong suffix, and (with
    ``overwrite`` given: the command's ``--overwrite``) an earlier result unless it is True."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path}: is a folder; name the file to write")
    from a2j.fileio import file_above

    above = file_above(path)
    if above is not None:
        raise ValueError(f"{flag} {path}: {above} is a file, not a folder")
    if suffixes and path.suffix.lower() not in suffixes:
        raise ValueError(f"{flag} {path}: expected a {' or '.join(suffixes)} file")
    if overwrite is not None:
        refuse_earlier(path, overwrite, flag)
    return path


def check_input_dir(path: str | os.PathLike, flag: str = "--data-root") -> Path:
    """A folder the command reads: missing -> FileNotFoundError, a file -> ValueError."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{flag} {path}: no such folder")
    if not path.is_dir():
        raise ValueError(f"{flag} {path}: is a file, expected a dataset folder")
    return path
