"""`a2j benchmark data`: the plain baseline agrees with a2j's pipeline; the CLI writes its JSON."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from a2j.cli import main
from a2j.data.augment import AugmentParams, augment_sample, sample_params
from a2j.data.benchmark import BENCH_AUGMENT, baseline_sample, decode_png, synthetic_frames
from a2j.data.crop import compute_crop, crop_depth
from a2j.data.specs import get_spec


@pytest.mark.parametrize("name", ["nyu", "itop-side"])
def test_baseline_without_augmentation_is_the_authors_crop(name):
    spec = get_spec(name)
    frames = synthetic_frames(spec, 3, seed=2)
    kw = "center" if spec.kind == "hand" else "box"
    for f in frames:
        depth = decode_png(f.png, spec)
        assert depth.shape == spec.image_size[::-1]
        img, _ = baseline_sample(depth, f.joints_uvd, f.prior, spec, BENCH_AUGMENT, AugmentParams(),
                                 np.random.default_rng(0))
        want = crop_depth(depth, compute_crop(spec, mode="authors", **{kw: f.prior}), spec, mode="authors")
        assert np.allclose(img, want, atol=1e-5)


def test_baseline_labels_equal_a2j_labels_for_the_same_draw():
    # Two independent implementations of the label transform (box inside the frame, so clipping
    # plays no part): crop + rotation/zoom about the centre + depth scaling.
    spec = get_spec("nyu")
    f = synthetic_frames(spec, 1, seed=3)[0]
    depth = decode_png(f.png, spec)
    rng = np.random.default_rng(4)
    crop = compute_crop(spec, center=f.prior)
    assert crop.x0 > 5 and crop.y0 > 5 and crop.x1 < 634 and crop.y1 < 474
    for _ in range(10):
        p = sample_params(BENCH_AUGMENT, rng, spec.input_size)
        _, ours, _ = augment_sample(depth, f.joints_uvd, crop, spec, BENCH_AUGMENT, rng, params=p)
        _, theirs = baseline_sample(depth, f.joints_uvd, f.prior, spec, BENCH_AUGMENT, p, rng)
        assert np.allclose(ours, theirs, atol=1e-6)


def test_cli_writes_json(tmp_path, capsys):
    out = tmp_path / "bench" / "data.json"
    assert main(["benchmark", "data", "--frames", "3", "--repeats", "1", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    for key in ("samples_per_s", "baseline_samples_per_s", "reading_samples_per_s", "crop_samples_per_s"):
        assert r[key] > 0
    assert r["frames"] == 3 and r["dataset"] == "nyu" and r["threads"] == 1
    packed = r["packed"]
    assert packed["frames"] == 3 and {"a2j", "authors"} <= set(packed["modes"])
    # The authors' order reads box + jitter only: its pack is smaller than the full-frame warp's.
    assert packed["modes"]["authors"]["pack_bytes"] < packed["modes"]["a2j"]["pack_bytes"]
    out_text = capsys.readouterr().out
    assert "crop + full augmentation" in out_text and "packed item (read + augment), a2j" in out_text


def test_cli_bad_arguments_and_missing_model_module(monkeypatch, capsys):
    assert main(["benchmark", "data", "--frames", "0"]) == 2
    assert "--frames" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "a2j.runtime.benchmark", None)  # import now fails
    # options parse in the CLI; running needs the module, and a missing module of a2j itself is a
    # broken installation (a bug): it keeps its traceback rather than passing for bad input
    with pytest.raises(ModuleNotFoundError):
        main(["benchmark", "model", "--iters", "1"])


def test_model_subcommand_reaches_the_inference_module(capsys):
    pytest.importorskip("a2j.runtime.benchmark")
    assert main(["benchmark", "model", "--help"]) == 0  # main() returns argparse's exit status
    assert "a2j benchmark model" in capsys.readouterr().out
