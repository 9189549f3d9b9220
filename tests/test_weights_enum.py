"""The authors' weights as torchvision-style enums: metadata against spec §8, loading from the torch
hub cache (a file written here in the authors' layout, decoded by the independent reference of
test_official_checkpoint), the offline message, and `a2j weights`."""

from __future__ import annotations

import json

import pytest
import torch

from a2j.cli import main
from a2j.models import A2J_ResNet50_Weights, a2j_resnet50
from test_official_checkpoint import authors_decode, official_state_dict

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_six_members_carry_the_published_facts() -> None:
    w = A2J_ResNet50_Weights
    assert [m.name for m in w] == ["NYU", "ICVL", "HANDS2017", "ITOP_SIDE", "ITOP_TOP", "K2HPD"]
    assert w.DEFAULT is w.NYU
    # spec §8 and §6
    assert w.NYU.meta["published"] == {"mean_error_mm": 8.61}
    assert w.ICVL.meta["published"]["mean_error_mm"] == 6.461
    assert w.ITOP_SIDE.meta["published"]["map"] == 88.0 and w.ITOP_TOP.meta["published"]["map"] == 80.5
    assert w.K2HPD.meta["published"]["pdj_average"] == 91.7 and not w.K2HPD.meta["depth"]
    assert [m.meta["file_name"] for m in w] == ["NYU.pth", "ICVL.pth", "HANDS2017.pth", "ITOP_side.pth",
                                                "ITOP_top.pth", "K2HPD.pth"]
    assert (w.NYU.meta["num_joints"], w.NYU.meta["input_size"]) == (14, 176)
    assert (w.ITOP_SIDE.meta["num_joints"], w.ITOP_SIDE.meta["input_size"]) == (15, 288)
    assert all(m.meta["preprocessing"] == "authors" for m in w)


def test_missing_file_says_which_file_goes_where(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    expected = tmp_path / "hub" / "checkpoints" / "ICVL.pth"
    with pytest.raises(FileNotFoundError) as info:
        a2j_resnet50(weights=A2J_ResNet50_Weights.ICVL)
    assert str(expected) in str(info.value) and "drive.google.com" in str(info.value)


def test_loads_the_authors_file_from_the_hub_cache(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    folder = tmp_path / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    state = official_state_dict(14, depth=True, seed=4)
    torch.save(state, folder / "NYU.pth", _use_new_zipfile_serialization=False)  # the 2019 files are legacy

    model = a2j_resnet50(weights=A2J_ResNet50_Weights.NYU)
    assert not model.training and model.num_joints == 14 and model.input_size == 176
    x = torch.randn(1, 1, 32, 48, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        ours = model(x).joints
    ref = authors_decode(state, x, 14)["joints"]  # (row, col, depth)
    torch.testing.assert_close(ours[..., [1, 0, 2]].double(), ref, rtol=1e-5, atol=1e-4)
    # by name too, and conflicting arguments are refused
    assert a2j_resnet50(weights="NYU").num_joints == 14
    with pytest.raises(ValueError, match="num_joints=21"):
        a2j_resnet50(weights=A2J_ResNet50_Weights.NYU, num_joints=21)

    preprocess = A2J_ResNet50_Weights.NYU.transforms()
    depth = torch.full((480, 640), 600.0).numpy()
    assert tuple(preprocess(depth, center=[320.0, 240.0, 600.0]).shape) == (1, 176, 176)

    capsys.readouterr()
    assert main(["weights", "--json", str(tmp_path / "w.json")]) == 0
    out = capsys.readouterr().out
    assert "A2J_ResNet50_Weights.NYU" in out and str(folder) in out
    rows = {r["name"]: r for r in json.loads((tmp_path / "w.json").read_text())}
    assert rows["A2J_ResNet50_Weights.NYU"]["found"] and not rows["A2J_ResNet50_Weights.K2HPD"]["found"]
