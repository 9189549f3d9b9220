"""The training configuration: one pydantic model per section, each value declared once with its
type and range.

A config is built from a preset (``a2j.training.presets``) or a YAML/JSON file, then
``key=value`` overrides with dotted keys (``optim.lr=1e-3``): :mod:`a2j.training.loading`. Every
layer is validated by pydantic as it is applied, so an error names the layer it came from (the
preset, the file, the override) and the field; an unknown key is an error that lists the known
keys. The resolved config
is a plain dict (``to_dict``): it is what ``config.json`` and every checkpoint hold, so it loads
with ``torch.load(weights_only=True)``.

The ``model`` section is ``a2j.models.config.A2JConfig`` itself (the network description);
its dataset-derived fields (``num_joints`` 0, ``depth`` None, ``input_size`` 0) mean "from the
dataset". The ``augment`` section is ``a2j.data.augment.AugmentConfig``.
"""

from __future__ import annotations

import copy
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer, ValidationError

from a2j.data.augment import AugmentConfig
from a2j.models.config import A2JConfig

__all__ = [
    "DataConfig", "AugmentConfig", "LossConfig", "OptimConfig", "TrainerConfig", "TrainConfig", "validate_config",
    "rename_key", "known_keys", "migrate_keys", "parse_devices",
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


def parse_devices(text: str) -> int | str | list[int]:
    """``trainer.devices`` as Lightning takes it: "auto", -1 (all), a count >= 1 or device numbers "0,1"."""
    text = str(text).strip()
    if text == "auto":
        return text
    try:
        value: int | list[int] | None = [int(t) for t in text.split(",") if t.strip()] if "," in text else int(text)
    except ValueError:
        value = None
    if value == -1:
        return -1
    if value is None or (isinstance(value, int) and value < 1) or (isinstance(value, list) and (
            not value or min(value) < 0 or len(set(value)) != len(value))):
        raise ValueError(f"expected auto, -1 (all), a count >= 1 or distinct device numbers like 0,1; got {text!r}")
    return value


def _devices_text(value: Any) -> Any:
    text = _number_as_text(value)
    if isinstance(text, str):
        parse_devices(text)
    return text


Devices = Annotated[str, BeforeValidator(_devices_text), Field(min_length=1)]
Accelerator = Annotated[Literal["auto", "cpu", "gpu", "cuda", "mps", "tpu", "hpu"],
                        BeforeValidator(lambda v: v.strip().lower() if isinstance(v, str) else v)]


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
    # Where the dataset publishes no mean/std (MSRA; a custom meta.json without them) and none is
    # given, training computes them on this many of its training frames (seeded; 0 = all).
    stats_frames: Annotated[int, Field(ge=0)] = 2000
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
    # With model.presence: weight of the presence head's binary cross-entropy (hand or not) in the total.
    presence_weight: NonNeg = 1.0
    # With model.presence: this share of each batch's hands is seen mirrored left to right and counts as
    # no hand (the datasets label right hands: a left hand is then a right one in a mirror, which is
    # how a2j finds left hands); its pose is not learned. 0: the head is not taught the difference.
    mirror_negatives: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0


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
    accelerator: Accelerator = "auto"
    devices: Devices = "auto"   # "auto", -1 (all), a count ("4") or a list ("0,1")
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
        return validate_config(migrate_keys(copy.deepcopy(values), source), source)


# --------------------------------------------------------------------------- validation

# Keys that moved: config.json and last.ckpt written before they moved (and users' YAML files and
# scripts) name them so; they keep loading.
_RENAMED = {
    "data.input_size": "model.input_size",
    "model.architecture": "model.backbone",
    "model.freeze_bn": "optim.freeze_bn",
}


def rename_key(key: str) -> str:
    return _RENAMED.get(key, key)


def migrate_keys(values: dict[str, Any], source: str) -> dict[str, Any]:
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


def known_keys(cls: type[BaseModel], loc: tuple) -> list[str]:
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
        known = ", ".join(known_keys(TrainConfig, loc))
        return f"{source}: unknown key {name!r}; known keys here: {known}"
    if msg.startswith("unknown key "):  # from the model section's own check
        key = msg.split("'")[1]
        return f"{source}: unknown key '{name}.{key}'" + msg[msg.index(";"):]
    if msg.startswith("A2JConfig: field '"):
        return f"{source}: field '{name}." + msg[len("A2JConfig: field '"):]
    more = len(err.errors()) - 1
    return f"{source}: field {name!r}: {msg}" + (f" (and {more} more)" if more else "")


def validate_config(values: dict[str, Any], source: str) -> TrainConfig:
    try:
        return TrainConfig.model_validate(values)
    except ValidationError as err:
        raise ValueError(_format_error(err, source)) from None
