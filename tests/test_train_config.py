"""Training config: presets carry the paper's recipe (spec §4), overrides are type-checked,
unknown keys are errors, files and round trips, the validation split."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from a2j.data.augment import AugmentConfig
from a2j.training.config import TrainConfig, load_config
from a2j.training.datamodule import augment_config, split_indices
from a2j.training.presets import PRESETS

# spec §4: epochs and step-decay period per dataset, factor 0.1 (the authors' code: 0.2)
RECIPE = {
    "nyu": (34, 10, 0.1), "icvl": (17, 7, 0.1), "hands2017": (17, 7, 0.1), "itop-side": (26, 10, 0.1),
    "itop-top": (26, 10, 0.1), "k2hpd": (26, 10, 0.1), "nyu-authors": (34, 10, 0.2),
}


@pytest.mark.parametrize("name", sorted(RECIPE))
def test_presets_carry_the_paper_recipe(name: str) -> None:
    c = load_config(name)
    assert (c.optim.epochs, c.optim.decay_every, c.optim.decay_factor) == RECIPE[name]
    assert (c.optim.lr, c.optim.weight_decay) == (3.5e-4, 1e-4)
    assert c.model.architecture == "resnet50" and c.model.pretrained
    assert c.data.dataset == name.removesuffix("-authors")
    assert c.data.input_size == 0  # the spec's size: 176 hands, 288 bodies
    assert c.trainer.run_dir == f"runs/{name}"


def test_paper_and_authors_augmentation_match_the_data_module() -> None:
    # The data module's own named recipes are the independent truth for the preset values.
    assert augment_config(load_config("nyu")) == AugmentConfig.paper_hand()
    assert augment_config(load_config("nyu-authors")) == AugmentConfig.authors_nyu()
    assert load_config("nyu-authors").loss.variant == "authors"
    assert load_config("nyu").loss.variant == "paper"
    assert augment_config(load_config("nyu", ["augment.enabled=false"])) is None


def test_augment_settings_mirror_augment_config() -> None:
    ours = {f.name for f in dataclasses.fields(TrainConfig().augment)} - {"enabled"}
    theirs = {f.name for f in dataclasses.fields(AugmentConfig)} - {"name"}
    assert ours == theirs


def test_every_preset_resolves() -> None:
    for name in PRESETS:
        assert load_config(name).name == name


def test_overrides_are_parsed_for_the_field_type() -> None:
    c = load_config("nyu", ["optim.lr=1e-3", "data.batch_size=8", "model.pretrained=false", "augment.scale=0.8,1.2",
                            "trainer.devices=2", "data.root=/x/y", "data.mean=none", "data.std=12.5",
                            "data.reader_options.kinect=2", "loss.variant=authors"])
    assert c.optim.lr == 0.001 and isinstance(c.optim.lr, float)
    assert c.data.batch_size == 8 and c.model.pretrained is False
    assert c.augment.scale == (0.8, 1.2)
    assert c.trainer.devices == "2" and c.data.root == "/x/y"
    assert c.data.mean is None and c.data.std == 12.5
    assert c.data.reader_options == {"kinect": 2} and c.loss.variant == "authors"


@pytest.mark.parametrize("override, message", [
    ("optim.lrr=1", "unknown key 'optim.lrr'"),
    ("nope.lr=1", "unknown key 'nope'"),
    ("optim.lr=fast", "cannot read 'fast' as float"),
    ("data.batch_size=2.5", "cannot read '2.5' as int"),
    ("model.pretrained=maybe", "cannot read 'maybe' as bool"),
    ("model.architecture=resnet9", "'resnet9' is not one of"),
    ("augment.scale=0.5", "expected a list of 2 values"),
    ("optim=1", "is a section"),
    ("optim.lr", "expected key=value"),
])
def test_bad_overrides_are_errors(override: str, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_config("nyu", [override])


def test_yaml_file_with_base_preset(tmp_path) -> None:
    path = tmp_path / "exp.yaml"
    # `1e-3` without a dot is a string for PyYAML: still read as a number for a float field.
    path.write_text("preset: icvl\noptim:\n  lr: 1e-3\n  epochs: 3\ndata:\n  root: /data/icvl\n")
    c = load_config(str(path), ["optim.epochs=4"])
    assert c.name == "exp" and c.data.dataset == "icvl"
    assert (c.optim.lr, c.optim.epochs, c.optim.decay_every) == (1e-3, 4, 7)


def test_file_errors_name_the_file_and_key(tmp_path) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"optim": {"learning_rate": 1}}))
    with pytest.raises(ValueError, match=r"bad\.json: unknown key 'optim\.learning_rate'"):
        load_config(str(path))
    path.write_text(json.dumps({"data": {"batch_size": "big"}}))
    with pytest.raises(ValueError, match=r"bad\.json: field 'data\.batch_size': expected an integer"):
        load_config(str(path))
    with pytest.raises(FileNotFoundError, match="neither a preset"):
        load_config(str(tmp_path / "missing.yaml"))


def test_dict_round_trip_is_json_plain() -> None:
    c = load_config("nyu-authors", ["augment.scale=0.7,1.3", "data.reader_options.kinect=1"])
    d = json.loads(json.dumps(c.to_dict()))
    assert TrainConfig.from_dict(d) == c


def test_validation_split_is_deterministic_and_disjoint() -> None:
    train, val = split_indices(100, 0.1, seed=3)
    assert len(val) == 10 and len(train) == 90
    assert set(train).isdisjoint(val) and set(train) | set(val) == set(range(100))
    again = split_indices(100, 0.1, seed=3)
    assert np.array_equal(train, again[0]) and np.array_equal(val, again[1])
    assert not np.array_equal(val, split_indices(100, 0.1, seed=4)[1])
    assert len(split_indices(5, 0.01, 0)[1]) == 1  # at least one validation frame
    assert len(split_indices(5, 0.0, 0)[1]) == 0
    with pytest.raises(ValueError, match="val_fraction"):
        split_indices(5, 1.0, 0)
