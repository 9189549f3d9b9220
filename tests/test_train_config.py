"""Training config: presets carry the authors' released recipes (spec §4.1/§4.2) and the paper's
(spec §4), value by value with provenance; the learning-rate schedules give the spec's per-epoch
rates; overrides are validated (type and range); unknown keys are errors; files and round trips;
the validation split."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from a2j.data.augment import AugmentConfig
from a2j.data.specs import get_spec
from a2j.data.views import split_indices
from a2j.models.config import A2JConfig
from a2j.training.config import TrainConfig
from a2j.training.datamodule import augment_config
from a2j.training.loading import load_config
from a2j.training.presets import PRESETS, SOURCES, provenance

# spec §4.1 and §4.2, typed from the spec's text.
SPEC_41 = {
    "data.batch_size": 64, "data.preprocessing": "authors", "loss.variant": "authors", "loss.alpha": 0.5,
    "loss.lam": 3.0, "optim.lr": 3.5e-4, "optim.weight_decay": 1e-4, "optim.epochs": 35, "optim.decay_every": 10,
    "optim.decay_factor": 0.2, "optim.freeze_bn": False, "trainer.seed": 12345, "augment.rotation": 180.0,
    "augment.jitter": 5.0, "augment.scale": (0.5, 1.5), "augment.scale_depth": True, "augment.integer_draws": True,
    "augment.noise": False, "augment.erase_prob": 0.5, "augment.erase_noise": 1.0, "augment.erase_area": (0.02, 0.4),
    "augment.erase_min_aspect": 0.3, "data.label_priors": False,
}
SPEC_42 = {
    "data.batch_size": 256, "data.preprocessing": "authors", "loss.variant": "authors", "loss.alpha": 1.0,
    # λ 3: the run behind 88.0 mAP (the authors' log; the released script says 5), spec §4.2
    "loss.lam": 3.0, "optim.lr": 3.5e-4, "optim.weight_decay": 1e-4, "optim.epochs": 27, "optim.decay_every": 10,
    "optim.decay_factor": 0.2, "model.input_size": 288, "augment.jitter": 15.0, "augment.scale": (0.8, 1.2),
    "augment.scale_depth": False, "augment.integer_draws": True, "augment.noise": False, "augment.erase_prob": 0.5,
    "augment.erase_noise": 0.2, "data.label_priors": False,
}


def _get(c: TrainConfig, key: str):
    section, field = key.split(".")
    return getattr(getattr(c, section), field)


@pytest.mark.parametrize("name, recipe, extra", [
    ("nyu", SPEC_41, {"data.dataset": "nyu"}),
    ("itop-side", SPEC_42, {"data.dataset": "itop-side", "augment.rotation": 45.0}),
    ("itop-top", SPEC_42, {"data.dataset": "itop-top", "augment.rotation": 30.0}),
])
def test_released_recipes_exactly(name, recipe, extra) -> None:
    c = load_config(name)
    for key, want in {**recipe, **extra}.items():
        assert _get(c, key) == want, key
    assert c.model.backbone == "resnet50" and c.model.pretrained


# Hands without released code: §4.1 with the paper's epochs/decay period; K2HPD: §4.2, 2D, paper's epochs.
@pytest.mark.parametrize("name, epochs, every", [("icvl", 17, 7), ("hands2017", 17, 7), ("msra", 17, 7)])
def test_other_hands_use_the_nyu_code_with_the_paper_schedule(name, epochs, every) -> None:
    c = load_config(name)
    assert (c.optim.epochs, c.optim.decay_every) == (epochs, every)
    # MSRA ships no centre file (docs/datasets.md): its centres come from the labels
    expected = {**SPEC_41, "data.label_priors": name == "msra"}
    for key, want in expected.items():
        if key not in ("optim.epochs", "optim.decay_every"):
            assert _get(c, key) == want, key


def test_k2hpd_is_the_itop_code_without_depth() -> None:
    c = load_config("k2hpd")
    assert (c.optim.epochs, c.optim.decay_every, c.model.depth) == (26, 10, False)
    assert (c.loss.alpha, c.loss.lam, c.data.batch_size, c.augment.erase_noise) == (1.0, 3.0, 256, 0.2)


# spec §4: the paper's text, as separate presets.
PAPER = {"nyu-paper": (34, 10), "icvl-paper": (17, 7), "hands2017-paper": (17, 7), "itop-side-paper": (26, 10),
         "itop-top-paper": (26, 10), "k2hpd-paper": (26, 10)}


@pytest.mark.parametrize("name", sorted(PAPER))
def test_paper_presets(name: str) -> None:
    c = load_config(name)
    assert (c.optim.epochs, c.optim.decay_every, c.optim.decay_factor) == (*PAPER[name], 0.1)
    assert (c.optim.lr, c.optim.weight_decay, c.loss.variant, c.loss.alpha, c.loss.lam) == (3.5e-4, 1e-4, "paper",
                                                                                           0.5, 3.0)
    assert c.data.dataset == name.removesuffix("-paper")
    assert c.trainer.run_dir == f"runs/{name}"
    if name.startswith(("itop", "k2hpd")):
        # bodies: the paper gives no ranges, so the authors' ITOP code's (spec §4.2), depth scaled too
        rotation = 30.0 if name == "itop-top-paper" else 45.0
        assert augment_config(c) == AugmentConfig.paper_hand().with_(rotation=rotation, scale=(0.8, 1.2),
                                                                     jitter=15.0)
        assert c.data.batch_size == 256 and c.augment.scale_depth
    else:
        assert augment_config(c) == AugmentConfig.paper_hand()
        assert c.data.batch_size == 64


@pytest.mark.parametrize(("name", "frames", "steps"), [("nyu", 72757, 1137), ("itop-side", 17991, 71),
                                                       ("itop-top", 17991, 71)])
def test_the_authors_presets_train_on_every_frame(name, frames, steps) -> None:
    """The authors trained on the whole training split (NYU: 72,757 frames, 1,137 steps of 64 an epoch;
    ITOP side 17,991 frames in batches of 256); holding out is a choice the user makes by name."""
    import math

    from a2j.data.views import split_indices

    c = load_config(name)
    train, val = split_indices(frames, c.data.val_fraction, c.data.val_seed)
    assert (len(train), len(val)) == (frames, 0)
    assert math.ceil(len(train) / c.data.batch_size) == steps
    held = load_config(name, ["data.val_fraction=0.05"])
    assert len(split_indices(frames, held.data.val_fraction, held.data.val_seed)[1]) == round(0.05 * frames)


def _rates(name: str, *extra: str) -> list[float]:
    """Per-epoch learning rates as Lightning applies them: the scheduler stepped once per epoch end."""
    from a2j.training.module import A2JModule

    c = load_config(name, ["model.backbone=resnet18", "model.pretrained=false", "model.input_size=32", *extra])
    spec = dataclasses.replace(get_spec(c.data.dataset), input_size=32)
    conf = A2JModule(c, spec).configure_optimizers()
    opt, sched = conf["optimizer"], conf["lr_scheduler"]["scheduler"]
    rates = []
    for _ in range(c.optim.epochs):
        rates.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    return rates


def test_nyu_schedule_matches_spec_41() -> None:
    # spec §4.1: epochs 0-10 at 3.5e-4, 11-20 at 7e-5, 21-30 at 1.4e-5, 31-34 at 2.8e-6.
    want = [3.5e-4] * 11 + [7e-5] * 10 + [1.4e-5] * 10 + [2.8e-6] * 4
    assert np.allclose(_rates("nyu"), want, rtol=1e-12, atol=0)


@pytest.mark.parametrize("name", ["itop-side", "itop-top"])
def test_itop_schedule_matches_spec_42(name: str) -> None:
    # spec §4.2: epochs 0-9 at 3.5e-4, 10-19 at 7e-5, 20-26 at 1.4e-5.
    want = [3.5e-4] * 10 + [7e-5] * 10 + [1.4e-5] * 7
    assert np.allclose(_rates(name), want, rtol=1e-12, atol=0)


def test_cosine_schedule_by_hand() -> None:
    # 4 epochs at lr 1e-3: (1 + cos(pi e / 4)) / 2 for e = 0..3 = 1, (2 + sqrt 2) / 4, 1/2, (2 - sqrt 2) / 4
    want = 1e-3 * np.array([1.0, (2 + 2**0.5) / 4, 0.5, (2 - 2**0.5) / 4])
    got = _rates("synth-hand", "optim.decay_schedule=cosine", "optim.epochs=4", "optim.lr=1e-3")
    assert np.allclose(got, want, rtol=1e-12, atol=0)


def test_every_preset_resolves_and_has_provenance() -> None:
    for name in PRESETS:
        c = load_config(name)
        assert c.name == name
        settings = provenance(name)
        assert all(s.source in SOURCES for s in settings)
        assert all(s.note for s in settings if s.source == "a2j"), name  # a2j's choices say why
        for s in settings:  # the provenance is the preset: every listed value is the config's
            want = tuple(s.value) if isinstance(s.value, list) else s.value
            assert _get(c, s.key) == want, (name, s.key)


def test_list_presets_prints_sources(capsys) -> None:
    from a2j.cli import main

    assert main(["train", "--list-presets", "itop-side"]) == 0
    out = capsys.readouterr().out
    assert "augment.erase_noise" in out and "[§4.2]" in out and "loss.lam" in out


def test_model_section_is_a2jconfig() -> None:
    c = load_config("nyu", ["model.backbone=resnet18", "model.input_size=64"])
    assert isinstance(c.model, A2JConfig) and c.model.backbone == "resnet18" and c.model.input_size == 64
    assert c.model.num_joints == 0 and c.model.depth is None  # from the dataset


def test_a_partial_model_section_keeps_imagenet_weights(tmp_path) -> None:
    # A file giving only the backbone trains as the paper does (ImageNet initialisation), not from scratch.
    (tmp_path / "c.yaml").write_text("model:\n  backbone: resnet18\n")
    assert load_config(str(tmp_path / "c.yaml"), []).model.pretrained is True
    assert TrainConfig.from_dict({"model": {"backbone": "resnet18", "pretrained": False}}).model.pretrained is False


def test_overrides_are_parsed_for_the_field_type() -> None:
    c = load_config("nyu", ["optim.lr=1e-3", "data.batch_size=8", "model.pretrained=false", "augment.scale=0.8,1.2",
                            "trainer.devices=2", "data.root=/x/y", "data.mean=none", "data.std=12.5",
                            "data.reader_options.kinect=2", "loss.variant=paper"])
    assert c.optim.lr == 0.001 and isinstance(c.optim.lr, float)
    assert c.data.batch_size == 8 and c.model.pretrained is False
    assert c.augment.scale == (0.8, 1.2)
    assert c.trainer.devices == "2" and c.data.root == "/x/y"
    assert c.data.mean is None and c.data.std == 12.5
    assert c.data.reader_options == {"kinect": 2} and c.loss.variant == "paper"


def test_old_key_names_still_read() -> None:
    # Config files and scripts of earlier versions: data.input_size, model.architecture, model.freeze_bn.
    c = load_config("nyu", ["data.input_size=64", "model.architecture=resnet34", "model.freeze_bn=true"])
    assert (c.model.input_size, c.model.backbone, c.optim.freeze_bn) == (64, "resnet34", True)
    old = {"model": {"architecture": "resnet18", "freeze_bn": False}, "data": {"input_size": 96}}
    c = TrainConfig.from_dict(old)
    assert (c.model.backbone, c.model.input_size) == ("resnet18", 96)


@pytest.mark.parametrize("override, message", [
    ("optim.lrr=1", "unknown key 'optim.lrr'; known keys here: lr, weight_decay"),
    ("nope.lr=1", "unknown key 'nope'"),
    ("model.widths=3", "unknown key 'model.widths'; known keys here: backbone"),
    ("optim.lr=fast", "field 'optim.lr'"),
    ("optim.lr=-1", "field 'optim.lr': Input should be greater than 0"),
    ("optim.epochs=-1", "field 'optim.epochs': Input should be greater than or equal to 1"),
    ("optim.decay_every=0", "field 'optim.decay_every'"),
    ("data.batch_size=0", "field 'data.batch_size'"),
    ("data.batch_size=2.5", "field 'data.batch_size'"),
    ("data.val_fraction=1.0", "field 'data.val_fraction'"),
    ("augment.erase_prob=1.5", "field 'augment.erase_prob'"),
    ("model.pretrained=maybe", "field 'model.pretrained'"),
    ("model.backbone=resnet9", "field 'model.backbone' is 'resnet9'"),
    ("model.input_size=100", "field 'model.input_size' must be a multiple of 16"),
    ("augment.scale=0.5", "field 'augment.scale'"),
    ("augment.scale=1.5,0.5", "lo <= hi"),
    ("augment.rotation=7.5", "integer_draws needs whole-number"),
    ("optim=1", "is a section"),
    ("optim.lr", "expected key=value"),
])
def test_bad_overrides_are_errors(override: str, message: str) -> None:
    with pytest.raises(ValueError) as info:
        load_config("nyu", [override])
    assert message in str(info.value)
    assert str(info.value).startswith(f"override {override!r}") or "key=value" in message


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
    with pytest.raises(ValueError, match=r"bad\.json: field 'data\.batch_size'"):
        load_config(str(path))
    path.write_text(json.dumps({"optim": {"decay_every": 0}}))
    with pytest.raises(ValueError, match=r"bad\.json: field 'optim\.decay_every'"):
        load_config(str(path))
    with pytest.raises(FileNotFoundError, match="neither a preset"):
        load_config(str(tmp_path / "missing.yaml"))


def test_dict_round_trip_is_json_plain() -> None:
    c = load_config("nyu", ["augment.scale=0.7,1.3", "data.reader_options.kinect=1", "model.input_size=64"])
    d = json.loads(json.dumps(c.to_dict()))
    assert TrainConfig.from_dict(d) == c
    buf = __import__("io").BytesIO()
    torch.save({"a2j_config": c.to_dict()}, buf)
    buf.seek(0)
    assert torch.load(buf, weights_only=True)["a2j_config"] == d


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


def test_python_values_set_like_overrides() -> None:
    from pathlib import Path

    from a2j.training.loading import apply_overrides, with_values

    base = load_config("synth-hand")
    values = {"data.root": Path("/data/synth"), "data.cache_frames": True, "trainer.tensorboard": False,
              "optim.lr": 1e-3, "loss.alpha": 1.375, "data.batch_size": 16}
    config = with_values(base, values)
    text = apply_overrides(base, ["data.root=/data/synth", "data.cache_frames=true", "trainer.tensorboard=false",
                                  "optim.lr=1e-3", "loss.alpha=1.375", "data.batch_size=16"])
    assert config.to_dict() == text.to_dict()
    assert config.data.root == "/data/synth" and config.data.cache_frames is True and config.data.batch_size == 16
    with pytest.raises(ValueError, match="optim.lr"):
        with_values(base, {"optim.lr": -1.0})
    with pytest.raises(ValueError, match="unknown key 'optimiser'"):
        with_values(base, {"optimiser.lr": 1e-3})


def test_resume_followed_by_an_override_is_not_a_run_folder(tmp_path, monkeypatch, capsys):
    """`a2j train --config nyu --resume optim.epochs=40`: the override is an override, not RUN_DIR."""
    from a2j.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["train", "--config", "nyu", "--resume", "optim.epochs=40", "data.root=/x", "--print-config"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["optim"]["epochs"] == 40 and printed["trainer"]["run_dir"] == "runs/nyu"
    assert printed["data"]["root"] == "/x"
    assert main(["train", "--config", "nyu", "--resume", "optim.epochs=40", "--bogus"]) == 2  # still refused
