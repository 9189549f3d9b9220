"""bf16-mixed training on the CPU (what ``precision auto`` picks on AVX-512 BF16 / AMX machines),
checked against the float32 run of the same seed: the same first loss to bfloat16's precision,
float32 weights out, and a loss that is not the float32 one to the last digit (autocast was on)."""

from __future__ import annotations

import csv

import pytest
from safetensors.torch import load_file

from _train_data import tiny_overrides, write_hand_dataset
from a2j.training.loading import load_config
from a2j.training.run import train


def _first_loss(run_dir) -> float:
    (metrics,) = run_dir.glob("csv/*/metrics.csv")
    rows = [r for r in csv.DictReader(metrics.open()) if r.get("train/total_step")]
    return float(rows[0]["train/total_step"])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("precision")
    root = write_hand_dataset(base / "data", n=12)
    out = {}
    for precision in ("32-true", "bf16-mixed"):
        run_dir = base / precision
        config = load_config("synth-hand", tiny_overrides(root, run_dir, **{
            "trainer.precision": precision, "optim.epochs": 1, "model.input_size": 32, "trainer.seed": 3}))
        result = train(config, log=lambda _: None)
        out[precision] = (run_dir, result)
    return out


def test_bf16_mixed_trains_like_float32_to_bfloat16_precision(runs) -> None:
    f32, bf16 = (_first_loss(runs[p][0]) for p in ("32-true", "bf16-mixed"))
    # bfloat16 keeps 8 significant bits (0.4 % a value); averaged over the loss's terms the first loss
    # moves much less (0.04 % measured)
    assert abs(bf16 - f32) <= 0.01 * abs(f32), (bf16, f32)
    # control: two float32 runs agree to the last bit, so a difference means autocast ran in bfloat16
    assert bf16 != f32


def test_bf16_mixed_exports_float32_weights(runs) -> None:
    import torch

    _, result = runs["bf16-mixed"]
    state = load_file(str(result.exported["last"]))
    floats = [t.dtype for t in state.values() if t.is_floating_point()]
    assert floats and set(floats) == {torch.float32}  # autocast computes in bf16, the weights stay float32
