"""Building a training config: a preset or a YAML/JSON file, then ``key=value`` overrides (the
command line's form) or Python values (:func:`with_values`), each layer validated as it is applied."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import yaml  # PyYAML ships with lightning

from a2j.models.config import A2JConfig
from a2j.training.config import TrainConfig, known_keys, migrate_keys, rename_key, validate_config
from a2j.training.presets import PRESETS, preset_dict

__all__ = ["load_config", "apply_overrides", "parse_override", "with_values"]


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(spec: str, overrides: list[str] | tuple[str, ...] = ()) -> TrainConfig:
    """A preset name or a YAML/JSON file, then ``key=value`` overrides.

    A file may name a preset to start from with a top-level ``preset: nyu`` key.
    """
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
        merged = _merge(migrate_keys(start, "preset"), migrate_keys(values, str(path)))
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
        key = rename_key(key)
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
                    known = ", ".join(known_keys(TrainConfig, tuple(parts[: i + 1])))
                    raise ValueError(f"{source}: unknown key {'.'.join(parts[: i + 1])!r}; known keys here: {known}")
            target = nxt
        target[parts[-1]] = _text_value(text, annotation)
        config = validate_config(values, source)
        values = config.to_dict()
    return config


def parse_override(item: str, what: str = "override", example: str = "optim.lr=1e-3") -> tuple[str, str]:
    """``"optim.lr=1e-3"`` -> ``("optim.lr", "1e-3")``: the one ``KEY=VALUE`` parser (config overrides,
    ``--option`` reader options); ``what`` and ``example`` name the kind in the error."""
    if "=" not in item:
        raise ValueError(f"{what} {item!r}: expected key=value, e.g. {example}")
    key, value = item.split("=", 1)
    key = key.strip()
    if not key or any(not p for p in key.split(".")):
        raise ValueError(f"{what} {item!r}: empty key")
    return key, value.strip()


def with_values(config: TrainConfig, values: dict[str, Any]) -> TrainConfig:
    """``config`` with dotted keys set to Python values (``{"optim.lr": 1e-3, "data.root": path}``),
    validated as a whole; the programmatic twin of :func:`apply_overrides` (no text round trip)."""
    out = config.to_dict()
    for key, value in values.items():
        parts = rename_key(key).split(".")
        target = out
        for i, part in enumerate(parts[:-1]):
            if not isinstance(target.get(part), dict):
                known = ", ".join(known_keys(TrainConfig, tuple(parts[: i + 1])))
                raise ValueError(f"{key!r}: unknown key {'.'.join(parts[: i + 1])!r}; known keys here: {known}")
            target = target[part]
        target[parts[-1]] = os.fspath(value) if isinstance(value, os.PathLike) else value
    return validate_config(out, "config values")
