"""Export round trips: ONNX (ONNX Runtime) and TorchScript (reloaded) joints vs eager PyTorch,
dynamic batch 1 and 3, self-describing metadata, and the Predictor on the ONNX Runtime backend."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from a2j import Predictor
from a2j.checkpoint import metadata_for, read_exported, save_checkpoint
from a2j.checkpoint.exported import read_torchscript
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.models import a2j_resnet18
from a2j.runtime.evalset import synthetic_crops
from a2j.runtime.export import DeployedA2J

S = 64


def _hand_frame():
    """A synthetic NYU test frame (a2j.data.synth): depth (480, 640) mm and the true hand centre."""
    return synth_frame(preset("nyu"), 0, "test", 4)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A tiny NYU checkpoint exported through the CLI to both formats (the CLI prints the check)."""
    root = tmp_path_factory.mktemp("export")
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=14, input_size=S).eval()
    ckpt = save_checkpoint(root / "tiny.safetensors", model, metadata_for(get_spec("nyu"), "resnet18", input_size=S))
    assert main(["export", str(ckpt), str(root / "tiny.onnx"), "--format", "onnx"]) == 0
    assert main(["export", str(ckpt), str(root / "tiny.pt"), "--format", "torchscript"]) == 0
    return root, model


def _eager(model, crops):
    with torch.no_grad():
        joints, weights, _ = DeployedA2J(model)(torch.from_numpy(crops))
    return joints.numpy(), weights.numpy()


@pytest.mark.parametrize("batch", [1, 3])
def test_onnxruntime_matches_eager(exported, batch):
    import onnxruntime as ort

    root, model = exported
    crops = synthetic_crops(batch, S, seed=batch)
    session = ort.InferenceSession(str(root / "tiny.onnx"), providers=["CPUExecutionProvider"])
    joints, weights = session.run(["joints", "anchor_weights"], {"crop": crops})
    ref_joints, ref_weights = _eager(model, crops)
    assert joints.shape == (batch, 14, 3) and weights.shape == (batch, (S // 16) ** 2 * 16, 14)
    assert np.abs(joints - ref_joints).max() < 1e-4
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-5)  # softmax over anchors
    np.testing.assert_allclose(weights, ref_weights, atol=1e-6)


@pytest.mark.parametrize("batch", [1, 3])
def test_torchscript_reload_matches_eager(exported, batch):
    root, model = exported
    module, meta = read_torchscript(root / "tiny.pt")
    crops = synthetic_crops(batch, S, seed=10 + batch)
    with torch.no_grad():
        joints = module(torch.from_numpy(crops))[0].numpy()
    assert np.abs(joints - _eager(model, crops)[0]).max() < 1e-4
    assert meta["dataset"] == "nyu" and meta["input_size"] == S


def test_export_cli_reports_difference(exported, tmp_path, capsys):
    root, _ = exported
    assert main(["export", str(root / "tiny.safetensors"), str(tmp_path / "t.pt"), "--format", "torchscript"]) == 0
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("max |joints"))
    assert float(line.split("=")[1].split()[0]) < 1e-4


def test_onnx_metadata_and_predictor_backend(exported):
    root, _ = exported
    meta = read_exported(root / "tiny.onnx", "onnx")[1]
    assert meta["dataset"] == "nyu" and meta["input_size"] == S and meta["cube_xy"] == 110.0
    torch_p = Predictor(root / "tiny.safetensors")
    onnx_p = Predictor(root / "tiny.onnx", backend="onnxruntime")
    assert onnx_p.spec == torch_p.spec
    f = _hand_frame()
    a, b = torch_p.predict(f.depth, center=f.center), onnx_p.predict(f.depth, center=f.center)
    np.testing.assert_allclose(b.joints_uvd, a.joints_uvd, atol=1e-3)
    np.testing.assert_allclose(b.joints_xyz, a.joints_xyz, atol=1e-3)
    # the per-joint confidence travels in the graph: the exported file gives the checkpoint's
    assert a.joint_confidence.shape == (14,) and ((a.joint_confidence > 0) & (a.joint_confidence <= 1)).all()
    np.testing.assert_allclose(b.joint_confidence, a.joint_confidence, atol=1e-5)
    ts = Predictor(root / "tiny.pt").predict(f.depth, center=f.center)
    np.testing.assert_allclose(ts.joint_confidence, a.joint_confidence, atol=1e-5)


def test_backend_follows_the_file_by_default(exported, tmp_path, capsys):
    # a new user passes the exported file alone: no backend= / --backend needed
    root, _ = exported
    assert Predictor(root / "tiny.safetensors").backend == "torch"
    assert Predictor(root / "tiny.onnx").backend == "onnxruntime"
    assert Predictor(root / "tiny.pt").backend == "torchscript"
    frames = tmp_path / "frames"
    frames.mkdir()
    np.save(frames / "hand.npy", _hand_frame().depth)
    assert main(["predict", str(root / "tiny.pt"), str(frames), "--out", str(tmp_path / "o"), "--no-overlay"]) == 0
    assert (tmp_path / "o" / "hand.json").is_file()
    capsys.readouterr()


def test_exported_and_predicted_files_have_normal_permissions(exported, tmp_path):
    # atomic writes go through mkstemp (mode 0600); the published files must follow the umask
    import os

    root, _ = exported
    old = os.umask(0o022)
    try:
        np.save(tmp_path / "hand.npy", _hand_frame().depth)
        assert main(["predict", str(root / "tiny.safetensors"), str(tmp_path / "hand.npy"), "--out",
                     str(tmp_path / "o")]) == 0
    finally:
        os.umask(old)
    for path in (tmp_path / "o").iterdir():  # JSON, overlay PNG, CSV
        assert path.stat().st_mode & 0o777 == 0o644, path
    for path in (root / "tiny.onnx", root / "tiny.pt"):  # exported by the fixture under the process umask
        assert path.stat().st_mode & 0o777 == 0o666 & ~old, path


def test_int8_copy_keeps_metadata_and_stays_close(exported, tmp_path):
    import onnxruntime as ort

    from a2j.runtime.export import quantize_onnx

    root, model = exported
    int8 = quantize_onnx(root / "tiny.onnx", tmp_path / "tiny.int8.onnx", synthetic_crops(32, S, seed=1))
    assert read_exported(int8, "onnx")[1]["dataset"] == "nyu"
    session = ort.InferenceSession(str(int8), providers=["CPUExecutionProvider"])
    ops = {node.op_type for node in __import__("onnx").load(str(int8)).graph.node}
    assert "QuantizeLinear" in ops and "DequantizeLinear" in ops
    crops = synthetic_crops(4, S, seed=7)
    joints = session.run(["joints"], {"crop": crops})[0]
    # int8 rounding moves the joints a little (0.16 px here); calibrating on zeros instead moves them 1.9 px
    assert np.abs(joints - _eager(model, crops)[0]).max() < 0.3



def test_onnx_graph_that_loads_but_cannot_run_is_bad_input(exported, tmp_path, capsys):
    # A changed shape constant (what a flipped byte in the fuzz run did): ONNX Runtime loads the
    # graph, then fails in a Reshape. That is the file's fault: exit 2 and one line naming it.
    import onnx
    from onnx import numpy_helper

    root, _ = exported
    model = onnx.load(str(root / "tiny.onnx"))
    reshapes = {n.input[1] for n in model.graph.node if n.op_type == "Reshape"}
    for init in model.graph.initializer:
        shape = numpy_helper.to_array(init)
        if init.name in reshapes and 16 in shape:
            init.CopyFrom(numpy_helper.from_array(np.where(shape == 16, 17, shape), init.name))
            break
    else:
        pytest.fail("no Reshape with a constant shape of 16 anchors per cell in the exported graph")
    onnx.save(model, str(tmp_path / "bent.onnx"))
    refusal = rf"bent\.onnx: its onnxruntime graph fails on a blank \(1, 1, {S}, {S}\) crop"
    with pytest.raises(ValueError, match=refusal):
        Predictor(tmp_path / "bent.onnx")
    np.save(tmp_path / "d.npy", np.full((48, 64), 500, np.float32))
    assert main(["predict", str(tmp_path / "bent.onnx"), str(tmp_path / "d.npy"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bent.onnx" in err[0]

def test_onnx_file_without_metadata_is_refused(tmp_path):
    import onnx
    from onnx import TensorProto, helper

    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
    onnx.save(helper.make_model(graph), str(tmp_path / "plain.onnx"))
    with pytest.raises(ValueError, match=r"plain\.onnx: ONNX file has no 'a2j' metadata"):
        Predictor(tmp_path / "plain.onnx", backend="onnxruntime")
