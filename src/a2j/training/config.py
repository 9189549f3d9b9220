"""The training configuration: one dataclass per section, plain values only.

A config is built from a preset (``a2j.training.presets``) or a YAML/JSON file, then
``key=value`` overrides with dotted keys (``optim.lr=1e-3``). Every value is checked
against the declared type and an unknown key is an error, so a typo never trains a
silently different model. The resolved config is a plain dict (``to_dict``): it is what
``config.json`` and every checkpoint hold, so it loads with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import json
import types
import typing
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Literal

__all__ = [
    "DataConfig", "AugmentSettings", "ModelConfig", "LossConfig", "OptimConfig", "TrainerConfig",
    "TrainConfig", "load_config", "apply_overrides", "parse_override",
]


@dataclass
class DataConfig:
    dataset: str = "nyu"                # a2j.data.specs name: decides joints, crop, metric
    root: str = ""                      # dataset folder in its native layout (required)
    split: str = "train"                # split the training and validation frames come from
    test_split: str = "test"            # used by `a2j test`, never for model selection
    reader_options: dict[str, Any] = field(default_factory=dict)  # extra keywords for open_dataset
    centers: str = ""                   # optional centre file for the training split (hands)
    boxes: str = ""                     # optional box file for the training split (bodies)
    # Validation frames are held out of the training split (deterministic: same seed, same
    # frames); the test set is never looked at during training (spec §4).
    val_fraction: float = 0.05
    val_seed: int = 0
    max_frames: int = 0                 # 0 = all; use only the first N frames (smoke tests, demo)
    input_size: int = 0                 # 0 = the dataset's size (176 hands, 288 bodies); multiple of 16
    # Overrides of the dataset's crop and normalisation facts (None: the spec's value), e.g. from
    # `a2j data stats` on one's own data. They travel in the checkpoint metadata to test/predict.
    mean: float | None = None
    std: float | None = None
    cube_xy: float | None = None        # hands: half-size of the crop cube in mm, in-plane
    cube_depth: float | None = None     # hands: half-depth of the cube in mm
    preprocessing: Literal["a2j", "authors"] = "a2j"  # crop mode of a2j.data.crop
    batch_size: int = 64                # per process: DDP's global batch is this x world size
    shuffle: bool = True                # False: fixed frame order (reproducibility checks)
    num_workers: int = 4                # DataLoader workers per process
    # Keep each frame's surroundings of its crop in memory after its first decoding (per worker):
    # on a small CPU decoding a 640x480 PNG costs about half a training step of a small model.
    # Memory: about (3 x crop box)^2 x 2 bytes per frame; for small datasets (e.g. the demo).
    cache_frames: bool = False


@dataclass
class AugmentSettings:
    """Training-time augmentation; field names and meaning as ``a2j.data.augment.AugmentConfig``.

    Defaults are the paper's recipe (spec §4, the authors' values). Validation never augments.
    """

    enabled: bool = True
    rotation: float = 180.0             # angle ~ U[-rotation, rotation) degrees
    scale: tuple[float, float] = (0.5, 1.5)  # zoom about the crop centre
    scale_depth: bool = True            # also scale depth and its target
    jitter: float = 5.0                 # each crop box edge moved by up to +-jitter px
    noise: bool = True                  # Gaussian depth noise (the authors' NYU code never added it)
    noise_prob: float = 0.5
    noise_sigma: float = 0.05           # in units of the dataset's normalisation std
    erase_prob: float = 0.0             # random erasing (the authors' released code: 0.5)
    erase_area: tuple[float, float] = (0.02, 0.4)
    erase_min_aspect: float = 0.3
    erase_fill: float = 0.0


@dataclass
class ModelConfig:
    architecture: Literal["resnet18", "resnet34", "resnet50", "resnet101", "mobilenet_v3_large"] = "resnet50"
    # ImageNet trunk as in the paper; needs torchvision's weights cached or downloadable.
    pretrained: bool = True
    # BatchNorm with running statistics (eval mode), affine parameters still trained. Useful
    # for tiny per-device batches; it also makes DDP equal to one process on the whole batch.
    freeze_bn: bool = False
    anchor_proposal: bool = True        # False: uniform anchor weights (paper Table 6 ablation)
    shared_regression: bool = False     # True: offsets and depth from one head (Table 6)


@dataclass
class LossConfig:
    variant: Literal["paper", "authors"] = "paper"  # "authors": their released training code
    surrounding: bool = True            # False: the "no surrounding loss" ablation
    alpha: float = 0.5                  # in-plane factor
    lam: float = 3.0                    # lambda: joint loss weight against the surrounding loss
    tau1: float = 1.0
    tau2: float = 3.0


@dataclass
class OptimConfig:
    # Adam with step decay (spec §4). Epoch counts and decay steps differ per dataset: presets.
    lr: float = 3.5e-4
    weight_decay: float = 1e-4
    epochs: int = 34
    decay_every: int = 10               # epochs between learning-rate decays
    decay_factor: float = 0.1           # paper: 0.1; the authors' released code: 0.2


@dataclass
class TrainerConfig:
    run_dir: str = "runs/a2j"           # config.json, checkpoints/, logs/ and exported weights
    accelerator: str = "auto"           # cpu, gpu, auto
    devices: str = "auto"               # "auto", a count ("4") or a list ("0,1")
    num_nodes: int = 1                  # set with torchrun / SLURM; see docs/training.md
    strategy: str = "auto"              # auto, ddp, ddp_find_unused_parameters_true, ...
    precision: str = "32-true"          # 16-mixed, bf16-mixed on GPUs
    sync_batchnorm: bool = False        # GPUs only (PyTorch's SyncBatchNorm has no CPU kernel)
    seed: int = 0
    # A mid-epoch `last.ckpt` every N optimiser steps (0: only at epoch ends), so a killed
    # run loses at most N steps of an epoch that can take an hour.
    checkpoint_every_n_steps: int = 500
    monitor: str = "auto"               # validation metric for the best checkpoint; auto: from the protocol
    monitor_mode: Literal["auto", "min", "max"] = "auto"
    max_steps: int = -1                 # stop early after N steps (-1: run all epochs)
    max_minutes: float = 0.0            # stop after this much training time (0: no limit), e.g. a demo budget
    limit_train_batches: float = 1.0    # fraction (<=1.0) or count (>1) of batches per epoch
    log_every_n_steps: int = 50
    progress_bar: bool = True
    tensorboard: bool = True            # falls back to CSV only when tensorboard is missing
    export: bool = True                 # write best/last as a2j .safetensors at the end


@dataclass
class TrainConfig:
    name: str = "custom"                # preset or file the config came from (informational)
    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentSettings = field(default_factory=AugmentSettings)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)

    def to_dict(self) -> dict[str, Any]:
        """A plain, JSON-able nested dict (tuples become lists)."""
        return _to_plain(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any], *, source: str = "config") -> TrainConfig:
        """Build from a nested dict; unknown keys and wrong types raise ValueError naming ``source``."""
        config = cls()
        _update(config, values, prefix="", source=source)
        return config


# --------------------------------------------------------------------------- loading


def load_config(spec: str, overrides: list[str] | tuple[str, ...] = ()) -> TrainConfig:
    """A preset name or a YAML/JSON file, then ``key=value`` overrides.

    A file may name a preset to start from with a top-level ``preset: nyu`` key.
    """
    from a2j.training.presets import PRESETS, preset_dict

    key = spec.strip().lower().replace("_", "-")
    if key in PRESETS:
        config = TrainConfig.from_dict(preset_dict(key), source=f"preset {key!r}")
    else:
        path = Path(spec)
        if not path.is_file():
            raise FileNotFoundError(
                f"--config {spec!r}: neither a preset ({', '.join(PRESETS)}) nor an existing YAML/JSON file"
            )
        values = _read_file(path)
        base = values.pop("preset", None)
        start: dict[str, Any] = {}
        if base is not None:
            base_key = str(base).strip().lower().replace("_", "-")
            if base_key not in PRESETS:
                raise ValueError(f"{path}: field 'preset': unknown preset {base!r}; known: {', '.join(PRESETS)}")
            start = preset_dict(base_key)
        config = TrainConfig.from_dict(start, source=f"preset {base!r}")
        values.setdefault("name", path.stem)
        _update(config, values, prefix="", source=str(path))
    return apply_overrides(config, overrides)


def _read_file(path: Path) -> dict[str, Any]:
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            values = json.loads(text)
        else:
            import yaml  # PyYAML ships with lightning

            values = yaml.safe_load(text)
    except Exception as err:  # parse errors carry line numbers; keep them
        raise ValueError(f"{path}: cannot parse: {err}") from None
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise ValueError(f"{path}: expected a mapping of sections at the top level, got {type(values).__name__}")
    return values


def apply_overrides(config: TrainConfig, overrides: list[str] | tuple[str, ...]) -> TrainConfig:
    """Apply ``section.key=value`` strings in order; each value is parsed for the field's type."""
    for item in overrides:
        key, value = parse_override(item)
        parts = key.split(".")
        target: Any = config
        for i, part in enumerate(parts[:-1]):
            if isinstance(target, dict):  # free-form dict fields (data.reader_options)
                target = target.setdefault(part, {})
                continue
            hints = _hints(type(target))
            if part not in hints:
                raise ValueError(_unknown(".".join(parts[: i + 1]), target, f"override {item!r}"))
            target = getattr(target, part)
        last = parts[-1]
        if isinstance(target, dict):
            target[last] = _parse_free(value)
            continue
        hints = _hints(type(target))
        if last not in hints:
            raise ValueError(_unknown(key, target, f"override {item!r}"))
        if is_dataclass(hints[last]):
            raise ValueError(f"override {item!r}: {key!r} is a section; set its fields, e.g. {key}.<field>=...")
        setattr(target, last, _coerce_text(value, hints[last], f"override {item!r}"))
    return config


def parse_override(item: str) -> tuple[str, str]:
    """``"optim.lr=1e-3"`` -> ``("optim.lr", "1e-3")``."""
    if "=" not in item:
        raise ValueError(f"override {item!r}: expected key=value, e.g. optim.lr=1e-3")
    key, value = item.split("=", 1)
    key = key.strip()
    if not key or any(not p for p in key.split(".")):
        raise ValueError(f"override {item!r}: empty key")
    return key, value.strip()


# --------------------------------------------------------------------------- type checking


def _hints(cls: type) -> dict[str, Any]:
    # get_type_hints resolves the string annotations of `from __future__ import annotations`
    return {f.name: typing.get_type_hints(cls)[f.name] for f in fields(cls)}


def _unknown(key: str, section: Any, source: str) -> str:
    known = ", ".join(_hints(type(section)))
    return f"{source}: unknown key {key!r}; known keys here: {known}"


def _update(obj: Any, values: dict[str, Any], *, prefix: str, source: str) -> None:
    if not isinstance(values, dict):
        raise ValueError(f"{source}: field {prefix.rstrip('.') or '<top>'!r}: expected a mapping")
    hints = _hints(type(obj))
    for key, value in values.items():
        name = f"{prefix}{key}"
        if key not in hints:
            raise ValueError(_unknown(name, obj, source))
        hint = hints[key]
        if is_dataclass(hint):
            _update(getattr(obj, key), value, prefix=f"{name}.", source=source)
        else:
            setattr(obj, key, _check_value(value, hint, f"{source}: field {name!r}"))


def _split_optional(hint: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return hint, False


def _check_value(value: Any, hint: Any, where: str) -> Any:
    """Validate a value read from YAML/JSON (or a preset) against a field type."""
    hint, optional = _split_optional(hint)
    if value is None:
        if optional:
            return None
        raise ValueError(f"{where}: null is not allowed")
    origin = typing.get_origin(hint)
    if origin is Literal:
        allowed = typing.get_args(hint)
        if value not in allowed:
            raise ValueError(f"{where}: {value!r} is not one of {', '.join(map(repr, allowed))}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, str):  # PyYAML reads `1e-3` (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is str:
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return str(value)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple) or len(value) != len(args):
            raise ValueError(f"{where}: expected a list of {len(args)} values, got {value!r}")
        return tuple(_check_value(v, a, where) for v, a in zip(value, args, strict=True))
    if origin is dict:
        if not isinstance(value, dict):
            raise ValueError(f"{where}: expected a mapping, got {value!r}")
        return dict(value)
    raise TypeError(f"{where}: unsupported field type {hint!r}")  # a bug in this module, not user input


_TRUE = {"true", "yes", "on", "1"}
_FALSE = {"false", "no", "off", "0"}


def _coerce_text(text: str, hint: Any, where: str) -> Any:
    """Parse an override's text for a field type, then validate it like a file value."""
    inner, optional = _split_optional(hint)
    if optional and text.lower() in ("none", "null", ""):
        return None
    origin = typing.get_origin(inner)
    try:
        if inner is bool:
            low = text.lower()
            if low not in _TRUE | _FALSE:
                raise ValueError
            value: Any = low in _TRUE
        elif inner is int:
            value = int(text)
        elif inner is float:
            value = float(text)
        elif inner is str or origin is Literal:
            value = text
        elif origin is tuple:
            value = [float(v) if typing.get_args(inner)[0] is float else v for v in _list_text(text)]
        elif origin is dict:
            value = _parse_free(text)
        else:
            value = text
    except ValueError:
        raise ValueError(f"{where}: cannot read {text!r} as {_type_name(inner)}") from None
    return _check_value(value, hint, where)


def _list_text(text: str) -> list[str]:
    # accept "0.5,1.5", "[0.5, 1.5]" and "(0.5, 1.5)"
    body = text.strip().strip("[]()")
    return [p.strip() for p in body.split(",") if p.strip()]


def _parse_free(text: str) -> Any:
    """Values of free-form dict fields: YAML scalars/lists/maps (``true``, ``3``, ``[1, 2]``)."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def _type_name(hint: Any) -> str:
    if typing.get_origin(hint) is Literal:
        return "one of " + ", ".join(map(repr, typing.get_args(hint)))
    return getattr(hint, "__name__", str(hint))


def _to_plain(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, tuple | list):
        return [_to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): _to_plain(v) for k, v in obj.items()}
    return obj
