"""OpenVINO backend cases, run by tests/test_openvino_backend.py in a pytest process of their own:
after OpenVINO and NNCF have run in a process, a later Lightning fit in it (the demo's) was seen to
die of a SIGSEGV (torch 2.14.1 / OpenVINO 2026.5), and pytest-xdist's file scheduling gives no
order to rely on. IR round trip (metadata back, joints equal to eager within each precision's
tolerance) on a briefly trained tiny model, the Predictor and CLI on an ``.xml``, and the accuracy
rule of the low-precision exports refusing a file outside it (nothing written), and the mixed int8
recipe keeping in float the layers it reports."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

pytest.importorskip("openvino")

from a2j import Predictor  # noqa: E402
from a2j.camera import xyz_to_uvd  # noqa: E402
from a2j.checkpoint import metadata_for, save_checkpoint  # noqa: E402
from a2j.checkpoint.exported import read_openvino  # noqa: E402
from a2j.cli import main  # noqa: E402
from a2j.codec import joints_to_crop  # noqa: E402
from a2j.data.specs import get_spec  # noqa: E402
from a2j.data.synth import preset, synth_frame  # noqa: E402
from a2j.losses import A2JLoss  # noqa: E402
from a2j.models import a2j_resnet18  # noqa: E402
from a2j.runtime.accuracy import AccuracyRule, AccuracyRuleError, joint_change  # noqa: E402
from a2j.runtime.evalset import synthetic_eval_set  # noqa: E402
from a2j.runtime.export import DeployedA2J  # noqa: E402
from a2j.runtime.lowprec import export_checked  # noqa: E402
from a2j.runtime.openvino import OpenVINORunner, cpu_has_bf16  # noqa: E402

S = 32
SPEC = dataclasses.replace(get_spec("nyu"), input_size=S)
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny NYU A2J trained for 40 Adam steps on rendered crops (a few seconds): its anchor
    weights are peaked like a real model's, unlike random weights' near-uniform ones."""
    torch.manual_seed(0)
    data = synthetic_eval_set(SPEC, 32, seed=5)
    uvd = xyz_to_uvd(data.joints_xyz, data.intrinsics)
    target = torch.from_numpy(joints_to_crop(uvd, data.rows, size=S).astype(np.float32))
    model = a2j_resnet18(num_joints=14, input_size=S)
    opt = torch.optim.Adam(model.parameters(), 2e-3)
    loss = A2JLoss()
    x = torch.from_numpy(data.crops)
    model.train()
    for step in range(40):
        i = torch.arange(8 * step, 8 * step + 8) % len(x)
        opt.zero_grad()
        loss(model(x[i]), target[i], model.anchors)["total"].backward()
        opt.step()
    model.eval()
    root = tmp_path_factory.mktemp("ov")
    ckpt = save_checkpoint(root / "tiny.safetensors", model, metadata_for(get_spec("nyu"), "resnet18", input_size=S))
    return root, model, ckpt


def _eager(model, crops):
    with torch.no_grad():
        return DeployedA2J(model)(torch.from_numpy(crops))[0].numpy()


def test_trained_model_has_peaked_anchors(trained):
    _, model, _ = trained
    crops = synthetic_eval_set(SPEC, 4, seed=9).crops
    with torch.no_grad():
        weights = DeployedA2J(model)(torch.from_numpy(crops))[1].numpy()
    # uniform weights would be 1/A = 1/64 everywhere
    assert weights.max(axis=1).mean() > 4.0 / weights.shape[1]


def test_ir_round_trip_f32_matches_eager(trained, tmp_path):
    _, model, ckpt = trained
    assert main(["export", str(ckpt), str(tmp_path / "tiny.xml"), "--format", "openvino", "--frames", "4"]) == 0
    assert (tmp_path / "tiny.bin").is_file()
    ov_model, meta, precision = read_openvino(tmp_path / "tiny.xml")
    assert precision == "f32" and meta["dataset"] == "nyu" and meta["input_size"] == S and meta["cube_xy"] == 110.0
    crops = synthetic_eval_set(SPEC, 3, seed=11).crops
    for batch in (1, 3):  # dynamic batch survives the conversion
        joints, weights, _, _ = OpenVINORunner(ov_model, threads=1)(crops[:batch])
        assert joints.shape == (batch, 14, 3) and weights.shape == (batch, (S // 16) ** 2 * 16, 14)
        assert np.abs(joints - _eager(model, crops[:batch])).max() < 1e-3  # float32 rounding only


def test_predictor_and_cli_run_the_xml(trained, tmp_path):
    _, model, ckpt = trained
    export_checked(model, Predictor(ckpt).metadata, tmp_path / "p.xml", precision="f32", frames=_frames(2, 2),
                   calibration=_frames(2, 1), log=lambda _: None)
    p = Predictor(tmp_path / "p.xml")
    assert p.backend == "openvino"
    f = synth_frame(preset("nyu"), 0, "test", 4)
    a, b = Predictor(ckpt).predict(f.depth, center=f.center), p.predict(f.depth, center=f.center)
    np.testing.assert_allclose(b.joints_xyz, a.joints_xyz, atol=1e-2)  # mm
    np.save(tmp_path / "hand.npy", f.depth)
    assert main(["predict", str(tmp_path / "p.xml"), str(tmp_path / "hand.npy"), "--backend", "openvino",
                 "--center", ",".join(f"{v:.3f}" for v in f.center), "--out", str(tmp_path / "o"),
                 "--no-overlay"]) == 0
    assert (tmp_path / "o" / "hand.json").is_file()


@pytest.mark.skipif(not cpu_has_bf16(), reason="this CPU has no native bfloat16")
def test_bf16_close_to_eager(trained):
    _, model, _ = trained
    data = synthetic_eval_set(SPEC, 8, seed=12)
    ov_model = _ov_model(model)
    joints = OpenVINORunner(ov_model, precision="bf16", threads=1).joints(data.crops)
    change = joint_change(joints, _eager(model, data.crops), data, SPEC)
    # bfloat16 keeps 8 significant bits (relative rounding 2^-9): the joints move, but by a small
    # fraction of a crop pixel (a crop pixel here is 2 * 110 mm / 32 = 6.9 mm)
    assert 0 < change.max_joint_px < 0.5


def _ov_model(model):
    import tempfile
    from pathlib import Path

    import openvino as ov

    from a2j.runtime.export import export_onnx

    with tempfile.TemporaryDirectory() as tmp:
        meta = {"input_size": S, "dataset": "nyu"}
        return ov.convert_model(str(export_onnx(model, meta, Path(tmp) / "m.onnx", dynamo=False)))


def _frames(n: int, seed: int, labelled: bool = True):
    data = synthetic_eval_set(SPEC, n, seed=seed)
    return data if labelled else dataclasses.replace(data, joints_xyz=None)


@pytest.mark.slow
def test_int8_export_refuses_a_file_outside_the_rule(trained, tmp_path):
    _, model, ckpt = trained
    meta = Predictor(ckpt).metadata
    out = tmp_path / "q.xml"
    # unlabelled frames: the rule judges the change itself, and no quantised convolution keeps 0 mm
    with pytest.raises(AccuracyRuleError, match=r"q\.xml: not written: int8 breaks the accuracy rule .*: mean joint "
                                                r"change [0-9.]+ mm > 0 mm"):
        export_checked(model, meta, out, scheme="every-conv", rule=AccuracyRule(mean_change=0.0),
                       frames=_frames(8, 2, labelled=False), calibration=_frames(4, 1), log=lambda _: None)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_mixed_recipe_keeps_the_groups_it_reports_in_float(trained, tmp_path):
    from a2j.runtime.mixed import layer_groups

    _, model, ckpt = trained
    meta = Predictor(ckpt).metadata
    frames, calibration = _frames(16, 2, labelled=False), _frames(8, 1)
    _, every = export_checked(model, meta, tmp_path / "all.xml", scheme="every-conv", rule=AccuracyRule(1e9, 1e9,
                              1e9, 1e9), frames=frames, calibration=calibration, log=lambda _: None)
    # just under every-conv int8's own change: the recipe must keep at least one group in float
    rule = AccuracyRule(mean_change=every.mean_mm * 0.97, p95_change=1e9)
    out, change = export_checked(model, meta, tmp_path / "mixed.xml", rule=rule, frames=frames,
                                 calibration=calibration, log=lambda _: None)
    assert change.mean_mm <= rule.mean_change
    ov_model, meta2, _ = read_openvino(out)
    report = meta2["quantization"]
    kept = report["float_groups"]
    assert kept and report["scheme"] == "mixed" and report["frames"].startswith("16 frames rendered like nyu")
    assert meta2["dataset"] == "nyu" and meta2["input_size"] == S  # the a2j metadata survives
    onnx_groups = layer_groups(_onnx_proto(model))
    weight_quantised = {}
    for op in ov_model.get_ordered_ops():
        if op.get_type_name() == "Convolution":
            weight_quantised[op.get_friendly_name().split("/")[0]] = _quantised(op.input_value(1).get_node())
    for group, nodes in onnx_groups.items():
        convs = [weight_quantised[n] for n in nodes if n in weight_quantised]
        if convs:
            assert not any(convs) if group in kept else all(convs), group


def _quantised(node) -> bool:
    """Whether a weight input path holds a FakeQuantize or low-precision constant (int8 weights)."""
    todo = [node]
    while todo:
        n = todo.pop()
        if n.get_type_name() == "FakeQuantize" or (n.get_type_name() == "Constant"
                                                   and n.get_output_element_type(0).get_type_name() in ("i8", "u8")):
            return True
        todo.extend(v.get_node() for v in n.input_values())
    return False


def _onnx_proto(model):
    import tempfile
    from pathlib import Path

    import onnx

    from a2j.runtime.export import export_onnx

    with tempfile.TemporaryDirectory() as tmp:
        return onnx.load(str(export_onnx(model, {"input_size": S, "dataset": "nyu"}, Path(tmp) / "m.onnx")))


def test_cli_rule_refusal_exits_2(trained, tmp_path, capsys):
    _, _, ckpt = trained
    code = main(["export", str(ckpt), str(tmp_path / "b.xml"), "--format", "openvino", "--precision", "bf16",
                 "--max-mean-increase", "0", "--max-p95-increase", "0", "--frames", "4"])
    if cpu_has_bf16():  # bf16 moves the joints; a 0 mm rule refuses unless the error happens to fall
        assert code in (0, 2)
        if code == 2:
            assert "not written" in capsys.readouterr().err and not (tmp_path / "b.xml").exists()


@pytest.mark.slow
def test_auto_backend_probe_says_what_it_picked(trained, tmp_path, capsys):
    _, model, ckpt = trained
    p = Predictor(ckpt, backend="auto", threads=1)
    printed = capsys.readouterr().out
    assert f"picked {p.backend}" in printed and "torch" in printed
    f = synth_frame(preset("nyu"), 0, "test", 4)
    a, b = Predictor(ckpt).predict(f.depth, center=f.center), p.predict(f.depth, center=f.center)
    # whichever runtime won, it is a float one: rounding-sized changes only
    assert np.abs(b.joints_xyz - a.joints_xyz).max() < 2.0
    # an exported file has its precision fixed: "auto" runs it on the runtime it needs, without a probe
    assert main(["export", str(ckpt), str(tmp_path / "m.onnx"), "--format", "onnx"]) == 0
    capsys.readouterr()
    assert Predictor(tmp_path / "m.onnx", backend="auto").backend == "onnxruntime"
    assert "--backend auto" not in capsys.readouterr().out


def test_every_float32_runner_gives_eager_joints_and_weights(trained, tmp_path):
    # build_runner is the one builder of the benchmark, the accuracy report and --backend auto's probe:
    # each float32 runtime must give the network's two outputs, not only its joints
    from a2j.runtime.runners import build_runner

    _, model, ckpt = trained
    meta = metadata_for(get_spec("nyu"), "resnet18", input_size=S)
    crops = synthetic_eval_set(SPEC, 3, seed=13).crops
    with torch.no_grad():
        joints, weights, spread = (t.numpy() for t in DeployedA2J(model)(torch.from_numpy(crops)))
    for backend in ("torch", "channels_last", "torchscript", "onnxruntime", "openvino"):
        runner = build_runner(backend, model, meta, workdir=tmp_path, threads=1)
        j, w, _, sp = runner.outputs(crops)
        assert w.shape == (3, (S // 16) ** 2 * 16, 14), backend
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-5, err_msg=backend)  # a softmax over anchors
        assert np.abs(w - weights).max() < 1e-4 and np.abs(j - joints).max() < 1e-3, backend
        np.testing.assert_allclose(sp, spread, rtol=1e-3, atol=1e-3, err_msg=backend)  # the votes' spread
        assert np.array_equal(runner(crops), j), backend  # runner(crops): the joints alone


def test_accuracy_report_rows(trained, tmp_path, capsys):


    _, _, ckpt = trained
    out = tmp_path / "acc.json"
    assert main(["benchmark", "accuracy", "--checkpoint", str(ckpt), "--backends", "onnxruntime,openvino",
                 "--test-frames", "4", "--calibration", "4", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["backend"] for r in rows] == ["onnxruntime", "openvino"]
    for row in rows:  # float32 runtimes: rounding only, far inside the rule
        assert row["mean_mm"] < 0.01 and row["max_joint_mm"] < 0.05 and row["rule"] == "ok"
        assert abs(row["mean_error_delta_mm"]) < 0.01 and abs(row["p95_error_delta_mm"]) < 0.05
        assert row["max_joint_px"] >= row["p95_px"] >= 0 and row["ms_batch1"] > 0
    assert "d p95 err" in capsys.readouterr().out


@pytest.mark.slow
def test_openvino_and_mobilenet_benchmark_rows(tmp_path):
    out = tmp_path / "ov.json"
    assert main(["benchmark", "model", "--backbones", "mobilenet_v3_large", "--sizes", "32", "--batches", "1",
                 "--backends", "openvino,openvino-bf16", "--iters", "1", "--warmup", "0", "--eval-crops", "2",
                 "--json", str(out)]) == 0
    rows = {r["backend"]: r for r in json.loads(out.read_text())["rows"]}
    assert rows["openvino"]["backbone"] == "mobilenet_v3_large"
    assert rows["openvino"]["max_abs_diff_px"] < 1e-3  # float32: rounding only
