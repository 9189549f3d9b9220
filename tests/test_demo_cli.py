"""`a2j demo` end to end in a tiny setting (a few frames, one epoch): every promised file is
written, `a2j test` on the demo's checkpoint reproduces the demo's own test number, and the
same seed gives the same figure twice (the demo stops after fixed epochs, not a time budget)."""

from __future__ import annotations

import json

import cv2
import pytest

from a2j.checkpoint import load_checkpoint
from a2j.cli import main
from a2j.evaluation.predictions import read_uvd_txt


@pytest.mark.slow
def test_tiny_demo_writes_everything(tmp_path, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames", "12", "--test-frames", "3", "--epochs", "1",
                 "--input-size", "64", "--head-channels", "24", "--batch-size", "4", "--lr", "5e-4",
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "[a2j demo] 1/5" in printed and "[a2j demo] 5/5" in printed

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["test_frames"] == 3 and metrics["settings"]["lr"] == 5e-4
    assert metrics["mean_error_mm"] > 0 and metrics["baseline_mean_error_mm"] > 0
    assert metrics["improvement_factor"] == pytest.approx(
        metrics["baseline_mean_error_mm"] / metrics["mean_error_mm"])
    for png in ("success_rate.png", "predictions.png"):
        image = cv2.imread(str(out / png))
        assert image is not None and image.shape[0] > 100 and image.shape[1] > 100

    model, meta = load_checkpoint(out / "a2j_demo.safetensors")
    assert (meta["architecture"], meta["input_size"], meta["dataset"]) == ("resnet18", 64, "nyu")
    assert meta["model"]["head_channels"] == 24 and model.offset_head.conv2.weight.shape == (24, 24, 3, 3)

    pred = out / "again.txt"
    assert main(["test", "--dataset", "nyu", "--data-root", str(out / "data"), "--checkpoint",
                 str(out / "a2j_demo.safetensors"), "--out", str(pred), "--json", str(out / "again.json"),
                 "--workers", "0"]) == 0
    again = json.loads((out / "again.json").read_text())
    assert again["mean_error_mm"] == pytest.approx(metrics["mean_error_mm"], rel=1e-9)
    assert read_uvd_txt(pred, 14).values == pytest.approx(read_uvd_txt(out / "predictions_test.txt", 14).values)

    from a2j.data.readers import open_dataset

    reader = open_dataset("nyu", out / "data", split="test")
    centre = ",".join(f"{v:.3f}" for v in reader.centers[0])
    assert main(["predict", str(out / "a2j_demo.safetensors"), str(reader.path(0)), "--dataset", "nyu",
                 "--center", centre, "--out", str(tmp_path / "predict")]) == 0
    assert any((tmp_path / "predict").iterdir())


@pytest.mark.slow
def test_demo_same_seed_same_figure(tmp_path) -> None:
    args = ["demo", "--frames", "12", "--test-frames", "3", "--epochs", "2", "--input-size", "32",
            "--batch-size", "4", "--no-progress", "--seed", "3"]
    figures = []
    for run in ("a", "b"):  # separate folders: the rendering is repeated too
        out = tmp_path / run
        assert main([*args, "--out", str(out)]) == 0
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["epochs"] == 2 and metrics["steps"] > 0
        figures.append((metrics["steps"], metrics["mean_error_mm"], metrics["per_joint_error_mm"]))
    assert figures[0] == figures[1]


def test_demo_refuses_a_learning_rate_that_is_not_positive(tmp_path, capsys) -> None:
    assert main(["demo", "--out", str(tmp_path / "demo"), "--lr", "0", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lr > 0" in err[0]
    assert not (tmp_path / "demo").exists()  # refused before anything was rendered or made


def test_demo_pretrained_offline_fails_in_one_line_before_rendering(tmp_path, offline_torch_hub, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--pretrained", "--frames", "12", "--test-frames", "3",
                 "--no-progress"]) == 1  # the machine (no network), not the user's input
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "resnet18-f37072fd.pth" in err[0]
    assert not (out / "data").exists()  # failed before minutes of rendering


def test_demo_pretrained_builds_its_trunk_from_the_imagenet_file(tmp_path, offline_torch_hub) -> None:
    import torch
    import torchvision

    from a2j.data.specs import get_spec
    from a2j.demo import DemoSettings
    from a2j.demo.config import demo_config
    from a2j.training.module import build_model

    torch.manual_seed(7)
    state = torchvision.models.resnet18().state_dict()  # stands in for torchvision's ImageNet file
    offline_torch_hub.mkdir(parents=True)
    torch.save(state, offline_torch_hub / "resnet18-f37072fd.pth")
    for pretrained in (True, False):
        config = demo_config(DemoSettings(pretrained=pretrained), tmp_path / "data", tmp_path / "run")
        assert config.model.pretrained is pretrained
        model = build_model(config, get_spec("nyu"))
        assert torch.equal(model.backbone.layer4[1].conv2.weight, state["layer4.1.conv2.weight"]) is pretrained


@pytest.mark.parametrize(("argv", "expected"), [
    ([], {"frames": 3000, "epochs": 16, "input_size": 48, "head_channels": 64, "lr": 1e-3}),
    (["--long"], {"frames": 3000, "epochs": 20, "input_size": 64, "head_channels": 256, "lr": 1e-3}),
    (["--long", "--epochs", "30", "--lr", "5e-4"],
     {"frames": 3000, "epochs": 30, "input_size": 64, "head_channels": 256, "lr": 5e-4}),
    (["--head-channels", "256", "--input-size", "64", "--frames", "900"],
     {"frames": 900, "epochs": 16, "input_size": 64, "head_channels": 256}),
    (["--presence"], {"frames": 3000, "presence": True}),
])
def test_demo_recipe_and_flags_beside_it(argv, expected, tmp_path, monkeypatch) -> None:
    import a2j.demo.run

    seen = []
    monkeypatch.setattr(a2j.demo.run, "run_demo", seen.append)
    assert main(["demo", "--out", str(tmp_path / "d"), *argv]) == 0
    (settings,) = seen
    assert {k: getattr(settings, k) for k in expected} == expected
    assert settings.out == tmp_path / "d"


def test_demo_trains_narrow_heads_channels_last_without_mid_epoch_checkpoints(tmp_path) -> None:
    import torch

    from a2j.data.specs import get_spec
    from a2j.demo import DemoSettings
    from a2j.demo.config import demo_config
    from a2j.training.module import A2JModule

    # float32 named: "auto" is bf16 on a CPU that computes it natively, and then not channels-last
    config = demo_config(DemoSettings(precision="32-true"), tmp_path / "data", tmp_path / "run")
    assert (config.model.head_channels, config.model.input_size) == (64, 48)
    assert config.trainer.channels_last and config.trainer.checkpoint_every_n_steps == 0
    model = A2JModule(config, get_spec("nyu")).model
    # R-18's layer4 gives 512 channels; NYU 14 joints x 16 anchors x 2 offsets
    assert model.offset_head.conv1.weight.shape == (64, 512, 3, 3)
    assert model.offset_head.output.weight.shape == (14 * 16 * 2, 64, 3, 3)
    assert model.offset_head.conv1.weight.is_contiguous(memory_format=torch.channels_last)
    # channels-last only in float32: with bf16 autocast it measured slower (issue 39, point 5)
    bf16 = demo_config(DemoSettings(precision="bf16-mixed"), tmp_path / "data", tmp_path / "run")
    assert bf16.trainer.precision == "bf16-mixed" and not bf16.trainer.channels_last


def test_training_benchmark_refuses_a_head_width_that_is_not_a_number(capsys) -> None:
    from a2j.training.benchmark import main as benchmark_main

    with pytest.raises(SystemExit) as stop:
        benchmark_main(["--head-channels", "256,wide"])
    assert stop.value.code == 2 and "--head-channels" in capsys.readouterr().err


def test_the_presence_demo_renders_a_quarter_more_frames_without_a_hand_and_trains_the_head(tmp_path) -> None:
    from a2j.demo import DemoSettings
    from a2j.demo.config import demo_config

    s = DemoSettings(presence=True)
    # 3,000 hand frames wanted: 4,000 rendered, a quarter of them empty (test: 200 -> 267)
    assert (s.rendered(s.frames), s.rendered(s.test_frames), s.empty_fraction) == (4000, 267, 0.25)
    assert demo_config(s, tmp_path / "d", tmp_path / "r").model.presence
    plain = DemoSettings()
    assert plain.rendered(3000) == 3000 and not demo_config(plain, tmp_path / "d", tmp_path / "r").model.presence
