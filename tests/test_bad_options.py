"""Options are checked before any work: each bad value is exit 2 with one line naming the option,
and nothing is written. The checkpoint named here does not exist, so a check that ran after
loading it would answer "checkpoint not found" instead of naming the option."""

from __future__ import annotations

import pytest

from a2j.cli import main

CASES = {
    # id: (argv after the command's checkpoint and output, the option the line must name)
    "export/opset-5": (["export", "{ckpt}", "--format", "onnx", "--out", "{t}/m.onnx", "--opset", "5"], "--opset 5"),
    "export/opset-99": (["export", "{ckpt}", "--format", "onnx", "--out", "{t}/m.onnx", "--opset", "99"],
                        "--opset 99"),
    "export/legacy-opset-5": (["export", "{ckpt}", "--format", "onnx", "--out", "{t}/m.onnx", "--legacy-onnx",
                               "--opset", "5"], "--opset 5"),
    "export/opset-torchscript": (["export", "{ckpt}", "--format", "torchscript", "--out", "{t}/m.pt",
                                  "--opset", "18"], "--opset"),
    "export/tolerance-negative": (["export", "{ckpt}", "--format", "onnx", "--out", "{t}/m.onnx", "--tolerance",
                                   "-1"], "--tolerance"),
    "export/torchscript-named-onnx": (["export", "{ckpt}", "--format", "torchscript", "--out", "{t}/x.onnx"],
                                      "--out"),
    "export/calibration-0": (["export", "{ckpt}", "--format", "openvino", "--out", "{t}/m.xml", "--precision",
                              "int8", "--calibration", "0"], "--calibration"),
    "predict/threads-0": (["predict", "{ckpt}", "{t}/f.npy", "--out", "{t}/r", "--threads", "0"], "--threads"),
    "predict/batch-size-0": (["predict", "{ckpt}", "{t}/f.npy", "--out", "{t}/r", "--batch-size", "0"],
                             "--batch-size"),
    "predict/depth-scale-0": (["predict", "{ckpt}", "{t}/f.npy", "--out", "{t}/r", "--depth-scale", "0"],
                              "--depth-scale"),
    "predict/depth-scale-nan": (["predict", "{ckpt}", "{t}/f.npy", "--out", "{t}/r", "--depth-scale", "nan"],
                                "--depth-scale"),
    "test/batch-size-0": (["test", "--dataset", "nyu", "--data-root", "{t}", "--checkpoint", "{ckpt}", "--out",
                           "{t}/p.txt", "--batch-size", "0"], "--batch-size"),
    "live/max-frames-0": (["live", "{ckpt}", "--source", "folder", "--path", "{t}", "--max-frames", "0"],
                          "--max-frames"),
    "live/max-frames-negative": (["live", "{ckpt}", "--source", "folder", "--path", "{t}", "--max-frames", "-1"],
                                 "--max-frames"),
    "live/threads-0": (["live", "{ckpt}", "--source", "folder", "--path", "{t}", "--threads", "0"], "--threads"),
    "synth/two-hands-on-a-body-layout": (["synth", "--dataset", "itop-side", "--out", "{t}/s", "--two-hands", "0.5"],
                                         "--two-hands is for hand layouts"),
    "synth/two-people-on-a-hand-layout": (["synth", "--dataset", "nyu", "--out", "{t}/s", "--two-people", "0.5"],
                                          "--two-people is for body layouts"),
    "synth/two-people-above-1": (["synth", "--dataset", "itop-top", "--out", "{t}/s", "--two-people", "1.5"],
                                 "--two-people must be a fraction"),
    "predict/device-gpu": (["predict", "{ckpt}", "{t}/f.npy", "--out", "{t}/r", "--device", "gpu"], "--device gpu"),
    "test/device-typo": (["test", "--dataset", "nyu", "--data-root", "{t}", "--checkpoint", "{ckpt}", "--out",
                          "{t}/p.txt", "--device", "cdua"], "--device cdua"),
    "live/device-gpu": (["live", "{ckpt}", "--source", "folder", "--path", "{t}", "--device", "gpu"], "--device gpu"),
    # a typo is named, not the required option it left out (argparse alone says "required: --out")
    "predict/typo-hides-out": (["predict", "{ckpt}", "{t}/f.npy", "--ovewrite"], "unrecognized arguments: --ovewrite"),
    "benchmark-live/typo": (["benchmark", "live", "--chekpoint", "{ckpt}", "--data-root", "{t}"],
                            "unrecognized arguments: --chekpoint"),
    "test/typo=value": (["test", "--dataset", "nyu", "--data-root", "{t}", "--checkpoint", "{ckpt}", "--bach-size=4"],
                        "unrecognized arguments: --bach-size"),
}


@pytest.mark.parametrize("case_id", sorted(CASES))
def test_a_bad_option_is_refused_before_any_work(case_id, tmp_path, capsys) -> None:
    argv, named = CASES[case_id]
    t = tmp_path / "case"
    t.mkdir()
    argv = [a.format(t=t, ckpt=t / "missing.safetensors") for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert named in lines[0] and "checkpoint not found" not in lines[0], lines[0]
    assert sorted(p.name for p in t.iterdir()) == [], "nothing written"


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has a CUDA GPU")
@pytest.mark.parametrize("device", ["cuda", "cuda:1"])
def test_a_missing_gpu_is_one_line_exit_1(device, tmp_path, capsys) -> None:
    """The machine lacks what was asked for: exit 1 (the README's missing GPU), one line naming --device."""
    assert main(["predict", str(tmp_path / "missing.safetensors"), str(tmp_path / "f.npy"), "--out",
                 str(tmp_path / "r"), "--device", device]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--device {device}" in err and "no CUDA GPU" in err and "Traceback" not in err
