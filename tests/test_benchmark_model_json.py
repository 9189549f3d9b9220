"""`a2j benchmark model --json` on a tiny configuration, and the FLOP count against a hand count."""

from __future__ import annotations

import json

import pytest
import torch
from torch import nn

from a2j.cli import main
from a2j.models import a2j_resnet18
from a2j.runtime.benchmark import ModelBenchmarkSettings, count_gflop


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_json_rows_have_required_keys(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["benchmark", "model", "--backbones", "resnet18", "--sizes", "64", "--batches", "1,2", "--backends",
                 "torch,channels_last,torchscript,cuda-fp16", "--iters", "2", "--warmup", "1",
                 "--eval-crops", "3", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    expected = 3 * 2 + (2 if torch.cuda.is_available() else 0)
    assert len(rows) == expected
    for row in rows:
        for key in ("backbone", "input_size", "batch", "backend", "fps", "max_abs_diff_px", "gflop_per_frame",
                    "read_crop_ms", "forward_decode_ms", "achieved_gflops", "ceiling_gflops"):
            assert key in row, key
        assert row["backbone"] == "resnet18" and row["input_size"] == 64 and row["fps"] > 0
    fp32 = [r for r in rows if r["backend"] != "cuda-fp16"]
    assert {(r["backend"], r["batch"]) for r in fp32} == {(b, n) for b in ("torch", "channels_last", "torchscript")
                                                          for n in (1, 2)}
    assert all(r["max_abs_diff_px"] < 1e-3 for r in fp32)
    assert all(r["max_abs_diff_px"] == 0.0 for r in rows if r["backend"] == "torch")
    # eager against itself: no error growth, within the accuracy rule
    assert all(r["p95_error_delta_mm"] == 0.0 and r["rule"] == "ok" for r in rows if r["backend"] == "torch")
    printed = capsys.readouterr().out
    assert "float32 ceiling" in printed and "torchscript" in printed
    if not torch.cuda.is_available():
        assert "skipping cuda-fp16" in printed


def test_flop_count_matches_conv_hook_count():
    model = a2j_resnet18(num_joints=14, input_size=64).eval()
    total = 0

    def hook(module: nn.Conv2d, inputs, output):
        nonlocal total
        kh, kw = module.kernel_size
        total += 2 * output.numel() * (module.in_channels // module.groups) * kh * kw

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        model(torch.zeros(1, 1, 64, 64))
    for h in handles:
        h.remove()
    # FlopCounterMode counts convolutions (and matmuls; the aggregation is elementwise): same total
    assert count_gflop(model, 64) == pytest.approx(total / 1e9, rel=1e-9)


def test_float64_reference_agrees_with_float32_model():
    from a2j.runtime.benchmark import float64_joints
    from a2j.runtime.evalset import synthetic_crops

    torch.manual_seed(1)
    model = a2j_resnet18(num_joints=5, input_size=32).eval()
    crops = synthetic_crops(3, 32, seed=0)
    with torch.no_grad():
        fp32 = model(torch.from_numpy(crops)).joints.numpy()
    exact = float64_joints(model, crops)  # aggregation re-implemented in NumPy float64
    assert exact.shape == fp32.shape == (3, 5, 3)
    assert abs(exact - fp32).max() < 1e-3


def test_settings_refuse_bad_values():
    with pytest.raises(ValueError, match="unknown backend"):
        ModelBenchmarkSettings(backends=("torch", "tensorrt"))
    with pytest.raises(ValueError, match="multiples of 16"):
        ModelBenchmarkSettings(sizes=(100,))
    assert main(["benchmark", "model", "--backends", "nope"]) == 2

