"""Training priors: a recipe trains on precomputed centres/boxes (spec §4.1/§4.2). The synthetic
writers save them in the datasets' layouts, so the synthetic datasets train as they are; a missing
file stops `a2j train` naming it; label-derived priors only with data.label_priors=true; the source
is printed at start and kept in the run's config.json."""

from __future__ import annotations

import json

import pytest
import torch

from a2j.cli import main
from a2j.data.synth import write_dataset
from a2j.training.datamodule import open_training_reader
from a2j.training.loading import load_config


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    base = tmp_path_factory.mktemp("priors")
    hand, body = base / "nyu", base / "itop"
    write_dataset("nyu", hand, frames=6, split="train", seed=3, progress=False)
    write_dataset("itop-side", body, frames=6, split="train", seed=3, progress=False)
    return hand, body


def test_synthetic_layouts_carry_their_prior_files(synth) -> None:
    hand, body = synth
    r = open_training_reader(load_config("nyu", [f"data.root={hand}"]))
    assert r.prior_source == str(hand / "nyu_center_train.mat")
    r = open_training_reader(load_config("itop-side", [f"data.root={body}"]))
    assert r.prior_source == str(body / "itop_side_bndbox_train.mat")


@pytest.mark.parametrize("preset, file", [("nyu", "nyu_center_train.mat"), ("itop-side", "itop_side_bndbox_train.mat")])
def test_missing_prior_file_is_named(synth, tmp_path, capsys, preset, file) -> None:
    hand, body = synth
    root = hand if preset == "nyu" else body
    (root / file).rename(tmp_path / file)
    try:
        code = main(["train", "--config", preset, f"data.root={root}", f"trainer.run_dir={tmp_path / 'run'}"])
        err = capsys.readouterr().err
        assert code == 2 and str(root / file) in err and "data.label_priors=true" in err
        assert not (tmp_path / "run").exists()
        r = open_training_reader(load_config(preset, [f"data.root={root}", "data.label_priors=true"]))
        assert r.prior_source == "labels"
    finally:
        (tmp_path / file).rename(root / file)


def test_prior_source_is_printed_and_stored(synth, tmp_path, capsys) -> None:
    hand, _ = synth
    torch.set_num_threads(1)
    run = tmp_path / "run"
    code = main(["train", "--config", "synth-hand", f"data.root={hand}", f"trainer.run_dir={run}", "optim.epochs=1",
                 "model.input_size=32", "data.batch_size=2", "data.num_workers=0", "data.val_fraction=0.2",
                 "trainer.accelerator=cpu", "trainer.progress_bar=false", "trainer.tensorboard=false",
                 "trainer.export=false"])
    assert code == 0
    assert f"priors from {hand / 'nyu_center_train.mat'}" in capsys.readouterr().out
    saved = json.loads((run / "config.json").read_text())
    assert saved["resolved"]["prior_source"] == str(hand / "nyu_center_train.mat")
    assert saved["data"]["label_priors"] is False
