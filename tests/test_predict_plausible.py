"""Damaged weights give a flagged pose, never a silently absurd one: a2j.inference.plausible and
``--strict`` in `a2j predict`."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.crop import CropInfo
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.inference.plausible import implausibility
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")
S = 64


def _ckpt(path, damage=None):
    spec = get_spec("nyu")
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, input_size=S)
    if damage is not None:
        with torch.no_grad():
            damage(model)
    return str(save_checkpoint(path, model, metadata_for(spec, "resnet18", input_size=S)))


def _frames(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(2):
        cv2.imwrite(str(frames / f"f{i}.png"), synth_frame(preset("nyu"), 0, "test", i).depth.astype(np.uint16))
    return frames


def _offsets_500(model):
    model.offset_head.output.bias.fill_(500.0)  # every joint 500 crop pixels (8 crops) off its anchors


def test_rule_on_hand_computed_poses():
    spec = get_spec("nyu")  # cube ±150 mm
    crop = CropInfo(100.0, 50.0, 200.0, 150.0, size=64, center_depth=600.0)
    inside = np.tile([32.0, 32.0, 0.0], (spec.num_joints, 1))
    uvd = np.tile([150.0, 100.0, 600.0], (spec.num_joints, 1))
    assert implausibility(inside, uvd, crop, spec) is None
    edge = inside.copy()
    edge[3, 0] = 1.5 * 64           # exactly half a crop right of the box: still plausible
    assert implausibility(edge, uvd, crop, spec) is None
    edge[3, 0] = 1.5 * 64 + 0.5     # beyond it
    assert "'ring mid'" in implausibility(edge, uvd, crop, spec)
    deep = uvd.copy()
    deep[5, 2] = 600 + 300          # two cube half-depths: plausible; one mm more is not
    assert implausibility(inside, deep, crop, spec) is None
    deep[5, 2] = 901
    assert "'middle mid' at depth 901" in implausibility(inside, deep, crop, spec)
    body = get_spec("itop-side")    # metres
    b_crop = CropInfo(0.0, 0.0, 100.0, 100.0, size=64, depth_scale=50.0)
    b_in = np.tile([32.0, 32.0, 150.0], (body.num_joints, 1))
    b_uvd = np.tile([50.0, 50.0, 3.0], (body.num_joints, 1))
    assert implausibility(b_in, b_uvd, b_crop, body) is None
    b_uvd[0, 2] = -0.1              # behind the camera
    assert "in front of the camera" in implausibility(b_in, b_uvd, b_crop, body)


def test_sound_model_is_plausible(tmp_path):
    out = tmp_path / "o"
    assert main(["predict", _ckpt(tmp_path / "m.safetensors"), str(_frames(tmp_path)), "--out", str(out),
                 "--strict"]) == 0
    assert json.loads((out / "f0.json").read_text())["plausible"] is True
    with open(out / "predictions.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][-1] == "plausible" and [r[-1] for r in rows[1:]] == ["1", "1"]


def test_damaged_weights_are_flagged_per_frame(tmp_path, capsys):
    ckpt = _ckpt(tmp_path / "bad.safetensors", _offsets_500)
    out = tmp_path / "o"
    assert main(["predict", ckpt, str(_frames(tmp_path)), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    for i in range(2):
        assert any(line.startswith(f"warning: {tmp_path / 'frames' / f'f{i}.png'}: implausible pose")
                   for line in err.splitlines()), err
        record = json.loads((out / f"f{i}.json").read_text())
        assert record["plausible"] is False and "outside the crop box" in record["implausible"]
        assert (out / f"f{i}.png").is_file()  # drawing the absurd pose does not crash
    with open(out / "predictions.csv") as f:
        assert [r[-1] for r in list(csv.reader(f))[1:]] == ["0", "0"]


def test_strict_refuses_and_writes_nothing(tmp_path, capsys):
    ckpt, frames = _ckpt(tmp_path / "bad.safetensors", _offsets_500), str(_frames(tmp_path))
    out = tmp_path / "o"
    assert main(["predict", ckpt, frames, "--out", str(out), "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("a2j predict: error: ") and "f0.png: implausible pose" in err[-1]
    assert "Traceback" not in "\n".join(err) and not out.exists()
    # with --skip-bad every frame is skipped, none predicted: exit 2, still nothing written
    assert main(["predict", ckpt, frames, "--out", str(out), "--strict", "--skip-bad"]) == 2
    assert not out.exists()


def test_huge_batchnorm_weight_never_crashes_the_drawing(tmp_path, capsys):
    def bn_1e30(model):
        model.backbone.bn1.weight[0] *= 1e30

    out = tmp_path / "o"
    code = main(["predict", _ckpt(tmp_path / "bn.safetensors", bn_1e30), str(_frames(tmp_path)), "--out", str(out)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if code == 0:  # finite but absurd: flagged, and each frame has both files
        assert "implausible pose" in err
        assert sorted(p.name for p in out.iterdir()) == ["f0.json", "f0.png", "f1.json", "f1.png", "predictions.csv"]
    else:          # overflowed to inf/NaN: refused, nothing written
        assert code == 2 and "not finite" in err and not out.exists()


def test_a_frame_gets_both_files_or_neither(tmp_path, monkeypatch, capsys):
    import a2j.inference.outputs as outputs

    def full_disk(path, image, **options):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(outputs, "write_png", full_disk)
    out = tmp_path / "o"
    assert main(["predict", _ckpt(tmp_path / "m.safetensors"), str(_frames(tmp_path)), "--out", str(out)]) == 1
    assert "No space left" in capsys.readouterr().err
    assert not out.exists()  # the JSON written before the PNG failed is gone, and so the folder made for it


def test_live_warns_and_strict_skips(tmp_path, capsys):
    ckpt, frames = _ckpt(tmp_path / "bad.safetensors", _offsets_500), str(_frames(tmp_path))
    assert main(["live", ckpt, "--source", "folder", "--path", frames]) == 0
    out = capsys.readouterr().out
    assert out.count("implausible pose") == 2 and "2 frames (0 skipped," in out
    assert main(["live", ckpt, "--source", "folder", "--path", frames, "--strict"]) == 2  # every frame skipped
    assert "0 frames (2 skipped," in capsys.readouterr().out
    assert main(["live", ckpt, "--source", "folder", "--path", frames, "--strict", "--stop-on-bad"]) == 2
    assert "refused under --strict" in capsys.readouterr().err
