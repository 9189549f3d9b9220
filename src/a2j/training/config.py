"""The training configuration: one pydantic model per section, each value declared once with its
type and range.

A config is built from a preset (``a2j.training.presets``) or a YAML/JSON file, then
``key=value`` overrides with dotted keys (``optim.lr=1e-3``). Every layer is validated by
pydantic as it is applied, so an error names the layer it came from (the preset, the file, the
override) and the field; an unknown key is an error that lists the known keys. The resolved config
is a plain dict (``to_dict``): it is what ``config.json`` and every checkpoint hold, so it loads
with ``torch.load(weights_only=True)``.

The ``model`` section is ``a2j.models.config.A2JConfig`` itself (the network description);
its dataset-derived fields (``num_joints`` 0, ``depth`` None, ``input_size`` 0) mean "from the
dataset". The ``augment`` section is ``a2j.data.augment.AugmentConfig``.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer, ValidationError

from a2j.data.augment import AugmentConfig
from a2j.models.config import A2JConfig

__all__ = [
    "DataConfig", "AugmentConfig", "LossConfig", "OptimConfig", "TrainerConfig", "TrainConfig",
    "load_config", "apply_overrides", "parse_override", "as_overrides", "lr_factor",
]

# allow_inf_nan=False: "inf" or "nan" for a number is refused by name (inf minutes, an inf loss weight ...)
_STRICT = ConfigDict(extra="forbid", validate_assignment=True, validate_default=True, allow_inf_nan=False)

def _number_as_text(value: Any) -> Any:
    # YAML/JSON write `devices: 4` or `split: 1`: a number where a text field is declared.
    return str(value) if isinstance(value, int | float) and not isinstance(value, bool) else value


Text = Annotated[str, BeforeValidator(_number_as_text)]
Name = Annotated[str, BeforeValidator(_number_as_text), Field(min_length=1)]
Fraction = Annotated[float, Field(ge=0.0, lt=1.0)]
NonNeg = Annotated[float, Field(ge=0.0)]
Positive = Annotated[float, Field(gt=0.0)]


class DataConfig(BaseModel):
    model_config = _STRICT

    dataset: Name = "nyu"  # a2j.data.specs name: joints, crop, metric
    root: Text = ""                      # dataset folder in its native layout (required)
    split: Name = "train"  # split the training and validation frames come from
    test_split: Name = "test"  # used by `a2j test`, never for model selection
    reader_options: dict[str, Any] = Field(default_factory=dict)  # extra keywords for open_dataset
    centers: Text = ""                   # centre file for the training split (hands); "" = the dataset's usual file
    boxes: Text = ""                     # box file for the training split (bodies); "" = the dataset's usual file
    # Priors from the labels (joints' midpoint / extent) instead of a centre/box file: only when
    # asked for, because the authors trained on the same kind of priors as at test time (spec §4.1).
    label_priors: bool = False
    # Validation frames are held out of the training split (deterministic: same seed, same
    # frames); the test set is never looked at during training (spec §4).
    val_fraction: Fraction = 0.05
    val_seed: Annotated[int, Field(ge=0)] = 0
    max_frames: Annotated[int, Field(ge=0)] = 0   # 0 = all; use only the first N frames (smoke tests, demo)
    # Overrides of the dataset's crop and normalisation facts (None: the spec's value), e.g. from
    # `a2j data stats` on one's own data. They travel in the checkpoint metadata to test/predict.
    mean: float | None = None
    std: Positive | None = None
    cube_xy: Positive | None = None     # hands: half-size of the crop cube in mm, in-plane
    cube_depth: Positive | None = None  # hands: half-depth of the cube in mm
    preprocessing: Literal["a2j", "authors"] = "a2j"  # crop mode of a2j.data.crop / a2j.data.augment
    batch_size: Annotated[int, Field(ge=1, le=65536)] = 64  # per process: DDP's global batch is this x world size
    shuffle: bool = True                # False: fixed frame order (reproducibility checks)
    num_workers: Annotated[int, Field(ge=0, le=256)] = 4  # DataLoader workers per process
    # Keep each frame's surroundings of its crop in memory after its first decoding (per worker):
    # on a small CPU decoding a 640x480 PNG costs about half a training step of a small model.
    # Memory: about (3 x crop box)^2 x 2 bytes per frame; for small datasets (e.g. the demo).
    cache_frames: bool = False
    packed: str = ""                    # a pack of `a2j data pack` (folder or s3://, gs:// URL): train from it

    @property
    def input_size(self) -> int:
        """Moved to ``model.input_size``; 0 here so that code reading the old field sees "the dataset's"."""
        return 0


class LossConfig(BaseModel):
    model_config = _STRICT

    variant: Literal["paper", "authors"] = "paper"  # "authors": their released training code (spec §3)
    surrounding: bool = True            # False: the "no surrounding loss" ablation
    alpha: NonNeg = 0.5                 # in-plane factor
    lam: NonNeg = 3.0                   # lambda: joint loss weight against the surrounding loss
    tau1: Positive = 1.0
    tau2: Positive = 3.0


class OptimConfig(BaseModel):
    model_config = _STRICT

    # Adam (coupled L2 weight decay, torch's Adam) with step decay (spec §4).
    lr: Annotated[float, Field(gt=0.0, le=10.0)] = 3.5e-4
    weight_decay: NonNeg = 1e-4
    epochs: Annotated[int, Field(ge=1, le=100000)] = 34
    decay_every: Annotated[int, Field(ge=1)] = 10   # epochs between learning-rate decays
    decay_factor: Annotated[float, Field(gt=0.0, le=1.0)] = 0.1  # paper: 0.1; the authors' code: 0.2
    # Rate in epoch e (0-based):
    #   "step":     lr * factor ** floor(e / every)   (the paper; the authors' ITOP code, spec §4.2)
    #   "nyu-code": lr * factor ** floor((e - 1) / every) for e >= 1, lr for e = 0 (the authors'
    #               NYU code calls StepLR.step(e) at the end of epoch e, spec §4.1)
    #   "cosine":   lr * (1 + cos(pi * e / epochs)) / 2 (not in the paper; no decay_every/factor):
    #               for short runs, where one late step wastes the epochs before it at a noisy rate
    decay_schedule: Literal["step", "nyu-code", "cosine"] = "step"
    # BatchNorm with running statistics (eval mode), affine parameters still trained. Useful for
    # tiny per-device batches; it also makes DDP equal to one process on the whole batch. The
    # authors trained with batch statistics (False).
    freeze_bn: bool = False


class TrainerConfig(BaseModel):
    model_config = _STRICT

    run_dir: Name = "runs/a2j"  # config.json, checkpoints/, logs/, exports
    accelerator: Name = "auto"  # cpu, gpu, auto
    devices: Name = "auto"      # "auto", a count ("4") or a list ("0,1")
    num_nodes: Annotated[int, Field(ge=1)] = 1     # set with torchrun / SLURM; see docs/training.md
    strategy: Name = "auto"     # auto, ddp, ddp_find_unused_parameters_true, ...
    precision: Literal["32-true", "32", "16-mixed", "bf16-mixed", "bf16-true", "16-true", "64-true", "64"] = "32-true"
    # NHWC activations and weights, oneDNN's preferred layout on CPUs: the same arithmetic up to float
    # rounding; R-18 at 64², float32, AVX2: the bare step 15 % faster, a whole a2j train step 3-5 %.
    channels_last: bool = False
    sync_batchnorm: bool = False        # GPUs only (PyTorch's SyncBatchNorm has no CPU kernel)
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0
    # A mid-epoch `last.ckpt` every N optimiser steps (0: only at epoch ends), so a killed
    # run loses at most N steps of an epoch that can take an hour.
    checkpoint_every_n_steps: Annotated[int, Field(ge=0)] = 500
    monitor: Name = "auto"  # validation metric for the best checkpoint
    monitor_mode: Literal["auto", "min", "max"] = "auto"
    max_steps: Annotated[int, Field(ge=-1)] = -1   # stop early after N steps (-1: run all epochs)
    max_minutes: NonNeg = 0.0           # stop after this much training time (0: no limit), e.g. a demo budget
    limit_train_batches: Positive = 1.0  # fraction (<=1.0) or count (>1) of batches per epoch
    log_every_n_steps: Annotated[int, Field(ge=1)] = 50
    progress_bar: bool = True
    tensorboard: bool = True            # falls back to CSV only when tensorboard is missing
    export: bool = True                 # write best/last as a2j .safetensors at the end


def _model_section(value: Any) -> Any:
    # A2JConfig is a stdlib dataclass: pydantic would ignore unknown keys there, a2j refuses them.
    if isinstance(value, dict):
        known = list(A2JConfig.__dataclass_fields__)
        for key in value:
            if key not in known:
                raise ValueError(f"unknown key {key!r}; known keys here: {', '.join(known)}")
        # a partial section keeps the training default (ImageNet weights, as the paper), not A2JConfig's
        return {"pretrained": True, **value}
    return value


ModelSection = Annotated[
    A2JConfig, BeforeValidator(_model_section), PlainSerializer(lambda c: c.to_dict(), return_type=dict),
]


class TrainConfig(BaseModel):
    model_config = _STRICT

    name: Text = "custom"                # preset or file the config came from (informational)
    data: DataConfig = Field(default_factory=DataConfig)
    augment: AugmentConfig = Field(default_factory=AugmentConfig)
    model: ModelSection = Field(default_factory=lambda: A2JConfig(pretrained=True))
    loss: LossConfig = Field(default_factory=LossConfig)
    optim: OptimConfig = Field(default_factory=OptimConfig)
    trainer: TrainerConfig = Field(default_factory=TrainerConfig)
    # Facts of a run that a2j train records (prior source, frame counts); not an input.
    resolved: dict[str, Any] = Field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """A plain, JSON-able nested dict (tuples become lists)."""
        return self.model_dump(mode="json")

    @classmethod
    def from_dict(cls, values: dict[str, Any], *, source: str = "config") -> TrainConfig:
        """Build from a nested dict; unknown keys and bad values raise ValueError naming ``source``."""
        if not isinstance(values, dict):
            raise ValueError(f"{source}: expected a mapping of sections, got {type(values).__name__}")
        return _validate(_migrate(copy.deepcopy(values), source), source)


# --------------------------------------------------------------------------- schedule


def lr_factor(epoch: int, every: int, factor: float, schedule: str = "step", epochs: int = 0) -> float:
    """The learning-rate multiplier of epoch ``epoch`` (0-based) for ``optim.decay_schedule``
    (``epochs``: the run's length, used by "cosine")."""
    if schedule == "cosine":
        if epochs < 1:
            raise ValueError("the cosine schedule needs the number of epochs")
        return 0.5 * (1.0 + math.cos(math.pi * min(epoch, epochs) / epochs))
    if schedule == "nyu-code":
        steps = (epoch - 1) // every if epoch >= 1 else 0
    elif schedule == "step":
        steps = epoch // every
    else:
        raise ValueError(f"unknown decay schedule {schedule!r}; expected 'step', 'nyu-code' or 'cosine'")
    return float(factor) ** steps


# --------------------------------------------------------------------------- validation

# Keys of earlier a2j versions: config files, saved config.json and scripts keep working.
_RENAMED = {
    "data.input_size": "model.input_size",
    "model.architecture": "model.backbone",
    "model.freeze_bn": "optim.freeze_bn",
}


def _rename_key(key: str) -> str:
    return _RENAMED.get(key, key)


def _migrate(values: dict[str, Any], source: str) -> dict[str, Any]:
    for old, new in _RENAMED.items():
        s_old, k_old = old.split(".")
        section = values.get(s_old)
        if isinstance(section, dict) and k_old in section:
            s_new, k_new = new.split(".")
            target = values.setdefault(s_new, {})
            if not isinstance(target, dict):
                raise ValueError(f"{source}: field {s_new!r}: expected a mapping")
            target.setdefault(k_new, section.pop(k_old))
    return values


def _known(cls: type[BaseModel], loc: tuple) -> list[str]:
    target: Any = cls
    for part in loc[:-1]:
        field = getattr(target, "model_fields", {}).get(part)
        if field is None:
            return []
        target = field.annotation
    if target is A2JConfig:
        return list(A2JConfig.__dataclass_fields__)
    return list(getattr(target, "model_fields", {}))


def _format_error(err: ValidationError, source: str) -> str:
    first = err.errors()[0]
    loc = tuple(p for p in first["loc"] if isinstance(p, str))
    name = ".".join(loc) or "<top>"
    msg = str(first["msg"]).removeprefix("Value error, ").removeprefix("Assertion failed, ")
    if first["type"] == "extra_forbidden":
        known = ", ".join(_known(TrainConfig, loc))
        return f"{source}: unknown key {name!r}; known keys here: {known}"
    if msg.startswith("unknown key "):  # from the model section's own check
        key = msg.split("'")[1]
        return f"{source}: unknown key '{name}.{key}'" + msg[msg.index(";"):]
    if msg.startswith("A2JConfig: field '"):
        return f"{source}: field '{name}." + msg[len("A2JConfig: field '"):]
    more = len(err.errors()) - 1
    return f"{source}: field {name!r}: {msg}" + (f" (and {more} more)" if more else "")


def _validate(values: dict[str, Any], source: str) -> TrainConfig:
    try:
        return TrainConfig.model_validate(values)
    except ValidationError as err:
        raise ValueError(_format_error(err, source)) from None


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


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
            TrainConfig.from_dict(start, source=f"preset {base_key!r}")
        values.setdefault("name", path.stem)
        merged = _merge(_migrate(start, "preset"), _migrate(values, str(path)))
        config = TrainConfig.from_dict(merged, source=str(path))
    return apply_overrides(config, overrides)


def _read_file(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text (YAML/JSON) file") from None
    try:
        if path.suffix.lower() == ".json":
            values = json.loads(text)
        else:
            import yaml  # PyYAML ships with lightning

            values = yaml.safe_load(text)
    except Exception as err:  # parse errors carry line numbers; keep them
        raise ValueError(f"{path}: cannot parse: {' '.join(str(err).split())}") from None
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise ValueError(f"{path}: expected a mapping of sections at the top level, got {type(values).__name__}")
    return values


def _field_annotation(parts: list[str]) -> Any:
    """The declared type of a dotted key, or None for a key inside a free-form dict field."""
    target: Any = TrainConfig
    for i, part in enumerate(parts):
        if target is A2JConfig:
            field = A2JConfig.__dataclass_fields__.get(part)
            return None if field is None else A2JConfig.__annotations__.get(part, Any)
        fields = getattr(target, "model_fields", None)
        if fields is None:
            return None  # inside a dict
        if part not in fields:
            return None
        target = fields[part].annotation
        if i < len(parts) - 1 and getattr(target, "__origin__", None) is dict:
            return "free"
    return target


def _text_value(text: str, annotation: Any) -> Any:
    """An override's text as the value pydantic should validate for ``annotation``."""
    import yaml

    kind = str(annotation)
    if annotation == "free" or kind.startswith("dict"):
        try:
            return yaml.safe_load(text)
        except yaml.YAMLError:
            return text
    if "None" in kind and text.lower() in ("none", "null", ""):
        return None
    if kind.startswith("tuple") or "tuple[" in kind:
        return [p.strip() for p in text.strip().strip("[]()").split(",") if p.strip()]
    return text


def apply_overrides(config: TrainConfig, overrides: list[str] | tuple[str, ...]) -> TrainConfig:
    """Apply ``section.key=value`` strings in order; the result is validated after each one."""
    values = config.to_dict()
    for item in overrides:
        key, text = parse_override(item)
        key = _rename_key(key)
        parts = key.split(".")
        source = f"override {item!r}"
        annotation = _field_annotation(parts)
        if len(parts) == 1 and parts[0] in TrainConfig.model_fields and parts[0] not in ("name",):
            raise ValueError(f"{source}: {key!r} is a section; set its fields, e.g. {key}.<field>=...")
        target = values
        for i, part in enumerate(parts[:-1]):
            nxt = target.get(part) if isinstance(target, dict) else None
            if not isinstance(nxt, dict):
                if annotation == "free":
                    nxt = target.setdefault(part, {})
                else:
                    known = ", ".join(_known(TrainConfig, tuple(parts[: i + 1])))
                    raise ValueError(f"{source}: unknown key {'.'.join(parts[: i + 1])!r}; known keys here: {known}")
            target = nxt
        target[parts[-1]] = _text_value(text, annotation)
        config = _validate(values, source)
        values = config.to_dict()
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


def as_overrides(values: dict[str, Any]) -> list[str]:
    """``{"optim.lr": 1e-3, "data.cache_frames": True}`` -> ``["optim.lr=0.001", "data.cache_frames=true"]``:
    Python values as the ``key=value`` text ``load_config`` reads (booleans as YAML's true/false)."""
    return [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in values.items()]
