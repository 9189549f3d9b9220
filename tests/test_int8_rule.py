"""The accuracy rule of low-precision files and the mixed int8 recipe's choice, on hand-computed
figures; the recipe end to end through ONNX Runtime (the file keeps the groups it reports in float,
its metadata survives, ``predict`` and ``test`` run it) and the CLI's refusal (exit 2, nothing written)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from a2j.data.specs import get_spec
from a2j.runtime.accuracy import AccuracyRule, AccuracyRuleError, JointChange, joint_change
from a2j.runtime.evalset import EvalSet
from a2j.runtime.mixed import mixed_precision
from a2j.runtime.runner import Runner


def _change(**kw) -> JointChange:
    base = dict(frames=400, mean_mm=2.0, p95_mm=8.0, max_joint_mm=90.0, mean_px=0.5, p95_px=2.0, max_joint_px=30.0,
                mean_error_mm=21.6, mean_error_delta_mm=0.1, p95_error_mm=64.9, p95_error_delta_mm=0.5)
    return JointChange(**{**base, **kw})


def test_labelled_rule_judges_the_error_growth_not_the_largest_joint():
    rule = AccuracyRule()
    assert rule.refusal(_change()) is None  # a joint moved 9 cm: not a refusal
    assert rule.refusal(_change(mean_error_delta_mm=0.3, p95_error_delta_mm=1.0)) is None  # the limits themselves
    assert rule.refusal(_change(mean_error_delta_mm=0.31)) == "mean 3D error +0.310 mm > +0.3 mm"
    assert rule.refusal(_change(p95_error_delta_mm=1.44)) == "p95 joint error +1.440 mm > +1 mm"
    assert rule.refusal(_change(mean_error_delta_mm=-2.0, p95_error_delta_mm=-1.0)) is None  # better than float
    assert rule.refusal(_change(p95_error_delta_mm=float("nan"))) is not None


def test_unlabelled_rule_judges_the_change_mean_and_p95():
    unlabelled = dict(mean_error_mm=None, mean_error_delta_mm=None, p95_error_mm=None, p95_error_delta_mm=None)
    rule = AccuracyRule(mean_change=3.0, p95_change=10.0)
    assert rule.refusal(_change(**unlabelled)) is None
    assert rule.refusal(_change(**unlabelled, p95_mm=10.5)) == "p95 joint change 10.500 mm > 10 mm"
    # 2D models: crop pixels
    flat = _change(**unlabelled, mean_mm=None, p95_mm=None, max_joint_mm=None, mean_px=3.5)
    assert rule.refusal(flat) == "mean joint change 3.500 crop px > 3 crop px"
    with pytest.raises(ValueError, match="p95_change"):
        AccuracyRule(p95_change=-1)


def _flat_set(n: int, k: int) -> EvalSet:
    """n crops without camera or labels: joint change in crop pixels only."""
    rows = np.tile([[100.0, 100.0, 100.0, 100.0, 500.0, 150.0]], (n, 1))
    return EvalSet(np.zeros((n, 1, 16, 16), np.float32), rows, None, None)


def test_p95_of_the_joint_change_by_hand():
    spec = dataclasses.replace(get_spec("nyu"), input_size=16)
    ref = np.zeros((1, 20, 3))
    moved = ref.copy()
    moved[0, :19, 0] += 1.0   # 19 joints move 1 px,
    moved[0, 19, 1] += 10.0   # one moves 10 px
    change = joint_change(moved, ref, _flat_set(1, 20), spec)
    # numpy's linear percentile: position 0.95 * 19 = 18.05 between 1 and 10 -> 1 + 0.05 * 9
    assert change.p95_px == pytest.approx(1.45) and change.mean_px == pytest.approx(29 / 20)
    assert change.max_joint_px == 10.0 and change.mean_mm is None and not change.labelled


def test_error_growth_against_the_labels():
    spec = get_spec("nyu")
    rows = np.array([[300.0, 200.0, 220.0, 220.0, 600.0, 150.0]])
    truth_crop = np.array([[[88.0, 88.0, 10.0], [60.0, 100.0, -20.0]]])
    from a2j.camera import uvd_to_xyz
    from a2j.codec import crop_to_image

    xyz = uvd_to_xyz(crop_to_image(truth_crop, rows, spec.input_size), spec.intrinsics)
    data = EvalSet(np.zeros((1, 1, 176, 176), np.float32), rows, xyz, spec.intrinsics)
    off = truth_crop + [[[4.0, 0.0, 0.0]]]
    # float32 off the truth, the candidate on it: the error falls by float32's whole error
    change = joint_change(truth_crop, off, data, spec)
    float_error = joint_change(off, truth_crop, data, spec).mean_error_mm
    assert change.mean_error_mm == pytest.approx(0.0, abs=1e-9)
    assert change.mean_error_delta_mm == pytest.approx(-float_error) and float_error > 1.0
    same = joint_change(off, off, data, spec)
    assert same.mean_error_delta_mm == 0.0 and same.p95_error_delta_mm == 0.0 and same.mean_mm == 0.0


def _fake_quantizer(damage: dict[str, float]):
    """int8 of group g moves every joint by damage[g] crop px along u; float groups move nothing."""
    def quantize(float_groups: frozenset[str]) -> Runner:
        shift = sum(v for g, v in damage.items() if g not in float_groups)

        def run(crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            out = np.zeros((len(crops), 4, 3))
            out[..., 0] += shift
            return out, np.zeros((len(crops), 1, 4))

        return Runner("fake-int8", run, artifact=float_groups)

    return quantize


@pytest.mark.parametrize(("limit", "kept"), [(3.0, ()), (1.0, ("b",)), (0.3, ("b", "c"))])
def test_recipe_keeps_the_fewest_most_sensitive_groups(limit, kept):
    spec = dataclasses.replace(get_spec("nyu"), input_size=16)
    data, ref = _flat_set(4, 4), np.zeros((4, 4, 3))
    damage = {"a": 0.1, "b": 2.0, "c": 0.5}  # every group int8: 2.6 px; sensitivity order b, c, a
    result = mixed_precision(_fake_quantizer(damage), ["a", "b", "c"], calibration=data, calibration_reference=ref,
                             frames=data, reference=ref, spec=spec, rule=AccuracyRule(mean_change=limit),
                             log=lambda _: None)
    assert result.float_groups == kept  # in network order
    assert result.every_conv.mean_px == pytest.approx(2.6)
    if kept:
        assert result.sensitivity == pytest.approx(damage)


def test_recipe_refuses_when_only_all_float_would_do():
    spec = dataclasses.replace(get_spec("nyu"), input_size=16)
    data, ref = _flat_set(2, 4), np.zeros((2, 4, 3))
    with pytest.raises(AccuracyRuleError, match=r"every layer group but a in float: mean joint change 0\.100"):
        mixed_precision(_fake_quantizer({"a": 0.1, "b": 2.0, "c": 0.5}), ["a", "b", "c"], calibration=data,
                        calibration_reference=ref, frames=data, reference=ref, spec=spec,
                        rule=AccuracyRule(mean_change=0.05), log=lambda _: None)


# ---------------------------------------------------------------- ONNX Runtime, end to end

pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    import torch

    from a2j.checkpoint import metadata_for, save_checkpoint
    from a2j.models import a2j_resnet18

    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=14, input_size=32).eval()
    root = tmp_path_factory.mktemp("int8")
    meta = metadata_for(get_spec("nyu"), "resnet18", input_size=32)
    return model, meta, save_checkpoint(root / "tiny.safetensors", model, meta)


def _conv_weight_is_quantised(proto) -> dict[str, bool]:
    producers = {o: n for n in proto.graph.node for o in n.output}
    return {n.name: n.input[1] in producers and producers[n.input[1]].op_type == "DequantizeLinear"
            for n in proto.graph.node if n.op_type == "Conv"}


@pytest.mark.slow
def test_onnx_mixed_file_keeps_its_float_groups_and_runs(tiny, tmp_path):
    import onnx

    from a2j import Predictor
    from a2j.data.specs import get_spec as spec_of
    from a2j.runtime.evalset import synthetic_eval_set
    from a2j.runtime.lowprec import export_checked
    from a2j.runtime.mixed import layer_groups

    model, meta, ckpt = tiny
    spec = dataclasses.replace(spec_of("nyu"), input_size=32)
    frames = dataclasses.replace(synthetic_eval_set(spec, 8, seed=2), joints_xyz=None)
    calibration = synthetic_eval_set(spec, 4, seed=1)
    loose = AccuracyRule(1e9, 1e9, 1e9, 1e9)
    _, every = export_checked(model, meta, tmp_path / "all.onnx", fmt="onnx", scheme="every-conv", rule=loose,
                              frames=frames, calibration=calibration, log=lambda _: None)
    rule = AccuracyRule(mean_change=every.mean_mm * 0.97, p95_change=1e9)
    out, change = export_checked(model, meta, tmp_path / "mixed.onnx", fmt="onnx", rule=rule, frames=frames,
                                 calibration=calibration, log=lambda _: None)
    assert change.mean_mm <= rule.mean_change < every.mean_mm
    p = Predictor(out)
    report = p.metadata["quantization"]
    assert report["float_groups"] and report["format"] == "onnx" and p.metadata["cube_xy"] == 110.0
    proto = onnx.load(str(out))
    quantised = _conv_weight_is_quantised(proto)
    groups = layer_groups(onnx.load(str(tmp_path / "all.onnx")))
    groups.pop("residual adds")  # ONNX Runtime's QDQ quantises convolutions only
    for group, nodes in groups.items():
        flags = [quantised[n] for n in nodes if n in quantised]
        assert flags and (not any(flags) if group in report["float_groups"] else all(flags)), group
    assert all(_conv_weight_is_quantised(onnx.load(str(tmp_path / "all.onnx"))).values())


@pytest.mark.slow
def test_int8_files_run_in_predict_test_and_live(tiny, tmp_path, capsys):
    from a2j.cli import main
    from a2j.data.synth import preset, synth_frame

    _, _, ckpt = tiny
    out = tmp_path / "q.onnx"
    assert main(["export", str(ckpt), "--format", "onnx", "--precision", "int8", "--int8", "every-conv",
                 "--frames", "8", "--calibration", "4", "--max-mean-increase", "1e9", "--max-p95-increase", "1e9",
                 "--out", str(out)]) == 0
    assert main(["synth", "--dataset", "nyu", "--out", str(tmp_path / "nyu"), "--frames", "4", "--test-frames",
                 "4"]) == 0
    # judged on the user's own labelled test split, calibrated on its training split
    mine = tmp_path / "mine.onnx"
    assert main(["export", str(ckpt), "--format", "onnx", "--precision", "int8", "--data-root", str(tmp_path / "nyu"),
                 "--frames", "3", "--calibration", "2", "--max-mean-increase", "1e9", "--max-p95-increase", "1e9",
                 "--out", str(mine)]) == 0
    printed = capsys.readouterr().out
    assert "only 3 frames to judge on" in printed and "against the labels" in printed
    from a2j import Predictor

    report = Predictor(mine).metadata["quantization"]
    assert report["frames"] == f"3 frames of {tmp_path / 'nyu'} test"
    assert report["calibration"] == f"2 frames of {tmp_path / 'nyu'} train" and report["judged"]["p95_error_mm"] > 0
    assert main(["test", "--dataset", "nyu", "--data-root", str(tmp_path / "nyu"), "--checkpoint", str(out),
                 "--out", str(tmp_path / "p.txt"), "--workers", "0"]) == 0
    lines = (tmp_path / "p.txt").read_text().splitlines()
    assert lines[0].startswith("# ") and len(lines) == 1 + 4  # a2j test's header, one line per frame
    f = synth_frame(preset("nyu"), 0, "test", 1)
    np.save(tmp_path / "hand.npy", f.depth)
    assert main(["predict", str(out), str(tmp_path / "hand.npy"), "--center", ",".join(f"{v:.3f}" for v in f.center),
                 "--out", str(tmp_path / "o"), "--no-overlay"]) == 0
    assert json.loads((tmp_path / "o" / "hand.json").read_text())["joints_xyz"]
    live = tmp_path / "live"
    live.mkdir()
    np.save(live / "hand.npy", f.depth)
    assert main(["live", str(out), "--source", "folder", "--path", str(live), "--max-frames", "1"]) == 0
    assert "1 frames" in capsys.readouterr().out


def test_cli_refuses_a_file_outside_the_rule_with_exit_2(tmp_path, capsys):
    import torch

    from a2j.checkpoint import metadata_for, save_checkpoint
    from a2j.cli import main
    from a2j.models import build_a2j

    # a 2D (K2HPD) model: no metric labels, so the rule judges the change in crop pixels, and a
    # 0 px limit is broken by any int8 file
    spec = get_spec("k2hpd")
    torch.manual_seed(0)
    model = build_a2j("resnet18", num_joints=spec.num_joints, depth=False, input_size=32).eval()
    ckpt = save_checkpoint(tmp_path / "k.safetensors", model, metadata_for(spec, "resnet18", input_size=32))
    (tmp_path / "keep.txt").write_text("mine")
    out = tmp_path / "q.onnx"
    code = main(["export", str(ckpt), "--format", "onnx", "--precision", "int8", "--int8", "every-conv",
                 "--frames", "4", "--calibration", "2", "--max-mean-change", "0", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "q.onnx: not written: int8 breaks the accuracy rule" in err and "mean joint change" in err
    assert "crop px > 0 crop px" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.safetensors", "keep.txt"]
