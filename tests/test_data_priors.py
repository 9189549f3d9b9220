"""`a2j data priors`: the automatic detector's centre or box of every frame, as a prior file that
training (`data.centers=`) and `a2j test --centers` read."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.camera import uvd_to_xyz
from a2j.cli import main
from a2j.data.readers import open_dataset
from a2j.data.readers.prior_files import read_boxes, read_centers
from a2j.data.synth import write_dataset
from a2j.training.datamodule import open_training_reader
from a2j.training.loading import load_config


@pytest.fixture(scope="module")
def hands(tmp_path_factory):
    root = tmp_path_factory.mktemp("det") / "nyu"
    write_dataset("nyu", root, frames=12, split="train", seed=5, progress=False, empty_fraction=0.25)
    return root


def test_hand_centres_lie_on_the_hands_and_training_reads_them(hands, capsys) -> None:
    out = hands.parent / "det_train.txt"
    assert main(["data", "priors", "--dataset", "nyu", "--data-root", str(hands), "--out", str(out),
                 "--no-progress"]) == 0
    assert "12 frame(s) of nyu/train" in capsys.readouterr().out
    rows = read_centers(out)
    reader = open_dataset("nyu", hands, "train")          # the synth centre file: the truth here
    assert rows.shape == (12, 3)
    spec = reader.spec
    apart = np.linalg.norm(uvd_to_xyz(rows, spec.intrinsics) - uvd_to_xyz(reader.centers, spec.intrinsics), axis=1)
    assert reader.present.sum() >= 6 and np.median(apart[reader.present]) < 40.0   # mm: on the hand
    trained = open_training_reader(load_config("nyu", [f"data.root={hands}", f"data.centers={out}"]))
    np.testing.assert_allclose(trained.centers, rows, atol=1e-4)                  # the file is the prior


def test_an_earlier_file_is_kept_without_overwrite(hands, capsys) -> None:
    out = hands.parent / "keep.txt"
    out.write_text("mine\n")
    assert main(["data", "priors", "--dataset", "nyu", "--data-root", str(hands), "--out", str(out),
                 "--no-progress"]) == 2
    assert "--overwrite" in capsys.readouterr().err and out.read_text() == "mine\n"
    assert main(["data", "priors", "--dataset", "nyu", "--data-root", str(hands), "--out", str(out.with_suffix(".csv")),
                 "--no-progress"]) == 2


def test_body_boxes_hold_the_person(tmp_path) -> None:
    root = tmp_path / "itop"
    write_dataset("itop-side", root, frames=3, split="test", seed=2, progress=False)
    out = tmp_path / "boxes.npy"
    assert main(["data", "priors", "--dataset", "itop-side", "--data-root", str(root), "--split", "test",
                 "--out", str(out), "--no-progress"]) == 0
    boxes = read_boxes(out)
    reader = open_dataset("itop-side", root, "test")
    assert boxes.shape == (len(reader), 4)
    for box, joints in zip(boxes, reader.joints_uvd, strict=True):
        inside = ((joints[:, 0] >= box[0]) & (joints[:, 0] <= box[2]) & (joints[:, 1] >= box[1])
                  & (joints[:, 1] <= box[3]))
        assert inside.mean() >= 0.8
