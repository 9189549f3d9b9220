"""One metadata -> spec function for every command (a2j.checkpoint.spec_from_metadata)."""

from __future__ import annotations

import json
from dataclasses import fields, replace

import pytest

from a2j.camera import Intrinsics
from a2j.checkpoint import metadata_for, spec_from_metadata
from a2j.data.readers.custom import spec_from_meta
from a2j.data.specs import DatasetSpec, get_spec

CARRIED = ("name", "kind", "joint_names", "skeleton", "image_size", "intrinsics", "depth_unit", "input_size",
           "mean", "std", "cube_xy", "cube_depth", "depth_scale", "is_2d", "box_margin")


def _custom(kind: str = "hand", unit: str = "mm") -> DatasetSpec:
    meta = {"name": "my-hands", "kind": kind, "depth_unit": unit, "intrinsics": [385.0, 386.0, 320.0, 240.0],
            "joint_names": ["wrist", "thumb", "index"], "skeleton": [[0, 1], [0, 2]], "image_size": [640, 480],
            "input_size": 128, "mean": 1.5, "std": 12.5}
    return spec_from_meta(None, meta)


@pytest.mark.parametrize(("kind", "unit"), [("hand", "mm"), ("body", "m"), ("body", "mm")])
def test_custom_spec_survives_the_checkpoint_json(kind, unit) -> None:
    spec = _custom(kind, unit)
    meta = json.loads(json.dumps(metadata_for(spec, "resnet18")))  # as stored in the file
    back = spec_from_metadata(meta)  # "my-hands" is not a registered dataset
    for name in CARRIED:
        assert getattr(back, name) == getattr(spec, name), name


def test_old_paper_checkpoint_falls_back_to_the_registered_spec() -> None:
    meta = metadata_for("nyu", "resnet50")
    for key in ("intrinsics", "image_size", "skeleton", "box_margin"):  # written before these were stored
        del meta[key]
    meta["input_size"] = 128
    spec = spec_from_metadata(meta)
    nyu = get_spec("nyu")
    assert spec.intrinsics == nyu.intrinsics and spec.skeleton == nyu.skeleton and spec.input_size == 128
    assert spec.joint_subset == nyu.joint_subset  # evaluation facts kept


def test_frames_facts_from_data_crop_facts_from_the_checkpoint() -> None:
    data = replace(get_spec("itop-side"), intrinsics=Intrinsics(1.0, 2.0, 3.0, 4.0))
    meta = metadata_for("itop-side", "resnet18", input_size=96, mean=3.0, std=0.5, depth_scale=25.0, box_margin=7.0)
    spec = spec_from_metadata(meta, data=data)
    assert (spec.input_size, spec.mean, spec.std, spec.depth_scale, spec.box_margin) == (96, 3.0, 0.5, 25.0, 7.0)
    assert spec.intrinsics == data.intrinsics and spec.joint_groups == data.joint_groups
    with pytest.raises(ValueError, match="15 joints but nyu has 14"):
        spec_from_metadata(meta, data=get_spec("nyu"))
    with pytest.raises(ValueError, match="'depth_unit' is 'm' but nyu"):
        spec_from_metadata({**metadata_for("nyu", "resnet18"), "depth_unit": "m"}, data=get_spec("nyu"))


@pytest.mark.parametrize(("field", "value", "message"), [
    ("joint_names", ["a"], "1 names for a model of 3 joints"),
    ("std", 0.0, "> 0"),
    ("std", float("nan"), "> 0"),
    ("mean", float("inf"), "finite"),
    ("input_size", 100000, "multiple of 16"),
    ("input_size", 120, "multiple of 16"),
    ("intrinsics", [1.0, 0.0, 1.0, 1.0], "fx and fy != 0"),
    ("image_size", [640], "[W, H]"),
    ("kind", "car", "hand, body"),
])
def test_bad_fields_name_the_file_and_field(field, value, message) -> None:
    meta = {**metadata_for(_custom(), "resnet18"), field: value}
    with pytest.raises(ValueError) as info:
        spec_from_metadata(meta, source="runs/x/best.safetensors")
    text = str(info.value)
    assert text.startswith("runs/x/best.safetensors: metadata field") and repr(field) in text and message in text


def test_unknown_dataset_without_its_facts_says_what_is_missing() -> None:
    meta = metadata_for(_custom(), "resnet18")
    del meta["intrinsics"], meta["image_size"]
    with pytest.raises(ValueError, match="lacks the metadata field.*image_size.*intrinsics"):
        spec_from_metadata(meta, source="old.safetensors")
    assert {f.name for f in fields(DatasetSpec)} >= set(CARRIED)


def test_a_file_is_validated_once_and_its_spec_made_once(tmp_path, monkeypatch) -> None:
    """``a2j test`` checks the checkpoint's metadata when it opens the file, and makes its spec once:
    the read record is read-only, so the later steps can trust it without checking again."""
    import numpy as np
    import torch

    import a2j.checkpoint.metadata as M
    import a2j.inference.split as S
    import a2j.runtime.runners as R
    from a2j.checkpoint import read_metadata, save_checkpoint, validate_metadata
    from a2j.cli import main
    from a2j.data.synth import write_dataset
    from a2j.models import a2j_resnet18

    write_dataset("nyu", tmp_path / "nyu", frames=2, split="test", seed=1, progress=False)
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "m.safetensors", a2j_resnet18(num_joints=14, input_size=64),
                           metadata_for("nyu", "resnet18", input_size=64))
    meta = read_metadata(ckpt)
    with pytest.raises(TypeError, match="read-only"):
        meta["std"] = 0.0
    assert validate_metadata(meta) is meta and dict(meta)["std"] == meta["std"]
    bad = dict(meta, std=-1.0)  # a copy is a plain record again, and checked
    with pytest.raises(ValueError, match="'std'"):
        validate_metadata(bad, "copy")

    checks, specs = [], []
    real_validate, real_spec = M.validate_metadata, M.spec_from_metadata
    monkeypatch.setattr(M, "validate_metadata", lambda m, source="checkpoint": (
        checks.append(source) if not isinstance(m, M.Metadata) else None) or real_validate(m, source))
    spy = lambda *a, **k: specs.append(1) or real_spec(*a, **k)  # noqa: E731
    for module in (M, R, S):
        monkeypatch.setattr(module, "spec_from_metadata", spy)
    assert main(["test", "--dataset", "nyu", "--data-root", str(tmp_path / "nyu"), "--checkpoint", str(ckpt),
                 "--out", str(tmp_path / "p.txt"), "--workers", "0"]) == 0
    assert len(checks) == 1 and len(specs) == 1
    assert np.isfinite(np.loadtxt(tmp_path / "p.txt")).all()
