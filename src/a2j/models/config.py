"""``A2JConfig``: the single description of an A2J network.

``A2J(config)`` builds it, checkpoints store ``config.to_dict()`` as is (metadata field
``model``), and the training configuration's ``model`` section is this dataclass. Fields a
training run takes from its dataset (joints, depth mode, input size) may be left at their
"from the dataset" values (0 / None) there and are filled by ``resolved``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from a2j.models.backbone import BACKBONES

__all__ = ["A2JConfig", "MAX_INPUT_SIZE"]

# A 2048-px crop is already ~20x the paper's body crop; anything larger is a typo or a hostile
# file (an input size of 100000 would allocate ~40 GB of anchors and activations).
MAX_INPUT_SIZE = 2048


@dataclass(frozen=True)
class A2JConfig:
    # Trunk name (a2j.models.backbone.BACKBONES). The paper's model is ResNet-50; Table 9
    # compares ResNet-18/34/50.
    backbone: str = "resnet50"
    # K: joints of the dataset (NYU 14, ICVL 16, HANDS2017 21, ITOP 15, K2HPD 19).
    # 0 = "from the dataset" (training configs only; a buildable config has K >= 1).
    num_joints: int = 0
    # True: (u, v, d) with the depth branch; False: 2D mode (K2HPD has only 2D labels).
    # None = "from the dataset".
    depth: bool | None = None
    # Square crop side in pixels; a multiple of 16 (one feature cell = 16 px, 16 anchors).
    # The paper: 176 for hands, 288 for bodies. 0 = "from the dataset".
    input_size: int = 0
    # Paper Table 6 ablations: without the anchor proposal branch every anchor weighs the same;
    # with shared_regression one head predicts offsets and depth together.
    anchor_proposal: bool = True
    shared_regression: bool = False
    # Channels of the four 3×3 convolutions of each head: the paper's 256. Narrower heads are
    # a2j's CPU option (128: 1.4x cheaper training step for R-18 at 64², `a2j demo`).
    head_channels: int = 256
    # a2j's presence head (not in the paper; a2j.models.presence): one more output, the logit that
    # the crop holds a hand (person), trained on frames with and without one (a2j synth --empty-frames).
    presence: bool = False
    # Start the trunk from torchvision's ImageNet weights when built fresh (the paper does;
    # Table 8 compares without). Irrelevant when weights are loaded from a checkpoint.
    pretrained: bool = False

    def __post_init__(self) -> None:
        self._check()

    # ------------------------------------------------------------------ checks
    def _check(self, where: str = "A2JConfig") -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"{where}: field {name!r} {why}")

        if not isinstance(self.backbone, str) or self.backbone.removeprefix("a2j_") not in BACKBONES:
            raise bad("backbone", f"is {self.backbone!r}; known: {', '.join(BACKBONES)}")
        k = self.num_joints
        if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= 1000:
            raise bad("num_joints", f"must be an integer in 1..1000 (0: from the dataset), got {self.num_joints!r}")
        if self.depth is not None and not isinstance(self.depth, bool):
            raise bad("depth", f"must be true or false, got {self.depth!r}")
        size = self.input_size
        if isinstance(size, bool) or not isinstance(size, int) or not (
            size == 0 or (16 <= size <= MAX_INPUT_SIZE and size % 16 == 0)
        ):
            raise bad("input_size", f"must be a multiple of 16 in 16..{MAX_INPUT_SIZE} (0: from the dataset), "
                      f"got {size!r}")
        hc = self.head_channels
        if isinstance(hc, bool) or not isinstance(hc, int) or not 1 <= hc <= 4096:
            raise bad("head_channels", f"must be an integer in 1..4096, got {hc!r}")
        for name in ("anchor_proposal", "shared_regression", "presence", "pretrained"):
            if not isinstance(getattr(self, name), bool):
                raise bad(name, f"must be true or false, got {getattr(self, name)!r}")

    @property
    def is_resolved(self) -> bool:
        """True when every field is concrete (buildable)."""
        return self.num_joints >= 1 and self.depth is not None and self.input_size >= 16

    def resolved(self, *, num_joints: int, depth: bool, input_size: int) -> A2JConfig:
        """This config with its "from the dataset" fields (0 / None) filled from the given values."""
        return replace(
            self,
            backbone=self.backbone.removeprefix("a2j_"),
            num_joints=self.num_joints or num_joints,
            depth=depth if self.depth is None else self.depth,
            input_size=self.input_size or input_size,
        )

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values, as stored in checkpoint metadata (field ``model``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: Any, *, source: str = "model config") -> A2JConfig:
        """Build from a plain dict; unknown fields and bad values raise ValueError naming ``source``."""
        if not isinstance(values, dict):
            raise ValueError(f"{source}: the model config must be a mapping, got {type(values).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"{source}: unknown model field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        v = dict(values)
        # JSON has no int/float distinction for whole numbers written by other tools ("176.0").
        for name in ("num_joints", "input_size", "head_channels"):
            x = v.get(name)
            if isinstance(x, float) and math.isfinite(x) and x.is_integer():
                v[name] = int(x)
        try:
            return cls(**v)
        except ValueError as err:
            raise ValueError(str(err).replace("A2JConfig", source, 1)) from None

    @classmethod
    def from_metadata(cls, meta: dict[str, Any], *, source: str = "checkpoint") -> A2JConfig:
        """The model config of a checkpoint's metadata: field ``model``, or the flat fields of
        checkpoints written before it existed (``architecture``, ``num_joints``, ``depth``,
        ``input_size``, ``model_options``)."""
        if "model" in meta:
            config = cls.from_dict(meta["model"], source=f"{source}: metadata field 'model'")
        else:
            missing = [k for k in ("architecture", "num_joints", "depth") if k not in meta]
            if missing:
                raise ValueError(f"{source}: metadata lacks the field(s) {', '.join(missing)}")
            options = meta.get("model_options") or {}
            if not isinstance(options, dict):
                raise ValueError(f"{source}: metadata field 'model_options' must be a mapping")
            flat = {
                "backbone": meta["architecture"],
                "num_joints": meta["num_joints"],
                "depth": meta["depth"],
                "input_size": meta.get("input_size") or 176,
                **{k: options[k] for k in ("anchor_proposal", "shared_regression") if k in options},
            }
            try:
                config = cls.from_dict(flat, source=f"{source}: metadata")
            except ValueError as err:  # name the field as the file spells it
                raise ValueError(str(err).replace("field 'backbone'", "field 'architecture'")) from None
        if not config.is_resolved:
            raise ValueError(f"{source}: metadata field 'model' leaves num_joints, depth or input_size unset")
        return replace(config, backbone=config.backbone.removeprefix("a2j_"), pretrained=False)
