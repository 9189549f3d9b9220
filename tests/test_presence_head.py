"""The presence head (``A2JConfig.presence``): its metric functions, its loss, its output through every
runtime, and what a frame whose score is under the threshold gives (``"hands": []``).

Truths: ROC AUC and false-positive rates counted by hand on small sets, the binary cross-entropy
written out, the eager sigmoid of the logit, NaN for a model without the head (no made-up score)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.data.specs import get_spec
from a2j.evaluation.presence import fpr_at_recall, roc_auc, threshold_at_recall
from a2j.models import A2JConfig, a2j_resnet18
from a2j.runtime.export import DeployedA2J, export_onnx, onnx_outputs, onnx_session

S = 32


def test_auc_and_fpr_against_hand_counts() -> None:
    score = np.array([0.9, 0.8, 0.4, 0.7, 0.2, 0.1])
    label = np.array([True, True, True, False, False, False])
    # pairs (hand, no hand) ranked right: 0.9 and 0.8 beat all three, 0.4 beats 0.2 and 0.1 -> 8 of 9
    assert roc_auc(score, label) == pytest.approx(8 / 9)
    assert roc_auc(np.ones(6), label) == pytest.approx(0.5)  # ties count half
    # every hand kept: threshold 0.4, which the 0.7 frame passes -> 1 of 3 false positives
    assert threshold_at_recall(score, label, 1.0) == pytest.approx(0.4)
    assert fpr_at_recall(score, label, 1.0) == pytest.approx(1 / 3)
    # two thirds of the hands: threshold 0.8, nothing without a hand passes
    assert fpr_at_recall(score, label, 2 / 3) == 0.0
    with pytest.raises(ValueError, match="both kinds"):
        roc_auc(score, np.ones(6, bool))
    with pytest.raises(ValueError, match="finite"):
        roc_auc(np.array([np.nan, 1.0]), np.array([True, False]))


def test_the_head_is_a_switch_and_its_output_is_float32_under_autocast() -> None:
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=3, input_size=S, presence=True).eval()
    assert A2JConfig.from_dict(model.config.to_dict()).presence
    x = torch.randn(2, 1, S, S)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(x)
    assert out.presence_logit.shape == (2,) and out.presence_logit.dtype == torch.float32
    assert a2j_resnet18(num_joints=3, input_size=S).eval()(x).presence_logit is None
    # a model with the head traces too: five tensors
    with torch.no_grad(), pytest.warns(torch.jit.TracerWarning):
        traced = torch.jit.trace(model, x)
    torch.testing.assert_close(traced(x)[4], model(x).presence_logit, rtol=0, atol=0)


def test_the_presence_loss_is_the_binary_cross_entropy_weighted_into_the_total() -> None:
    from a2j.training.loading import load_config, with_values
    from a2j.training.module import A2JModule

    spec = get_spec("nyu")
    cfg = with_values(load_config("synth-hand"), {"model.presence": True, "model.input_size": 48,
                                                    "model.backbone": "resnet18", "loss.presence_weight": 2.0})
    module = A2JModule(cfg, spec).eval()
    torch.manual_seed(1)
    batch = {"image": torch.randn(3, 1, 48, 48), "target": torch.rand(3, 14, 3) * 40,
             "valid": torch.tensor([[True] * 14, [False] * 14, [True] * 14]),
             "present": torch.tensor([True, False, True])}
    terms = module.compute_loss(batch)
    with torch.no_grad():
        logit = module.model(batch["image"]).presence_logit.double()
    p = torch.sigmoid(logit)
    y = batch["present"].double()
    bce = -(y * torch.log(p) + (1 - y) * torch.log(1 - p)).mean()
    assert float(terms["presence"].detach()) == pytest.approx(float(bce), rel=1e-5)
    pose = module.criterion(module.model(batch["image"]), batch["target"], module.model.anchors, mask=batch["valid"])
    assert float(terms["total"].detach()) == pytest.approx(float(pose["total"].detach()) + 2.0 * float(bce), rel=1e-5)


def test_mirror_negatives_flip_a_share_of_the_hands_into_no_hand() -> None:
    """loss.mirror_negatives: that share of a batch's hands is seen mirrored (columns reversed) and counts
    as no hand with no pose to learn; frames without a hand stay as they are; the draw depends on the
    seed and the step only (a resumed run draws the same)."""
    from a2j.training.loading import load_config, with_values
    from a2j.training.module import A2JModule

    spec = get_spec("nyu")
    cfg = with_values(load_config("synth-hand"), {"model.presence": True, "model.input_size": 48,
                                                    "model.backbone": "resnet18", "loss.mirror_negatives": 0.5})
    module = A2JModule(cfg, spec)
    n = 64
    torch.manual_seed(2)
    present = torch.arange(n) % 4 != 0
    batch = {"image": torch.randn(n, 1, 48, 48), "target": torch.zeros(n, 14, 3),
             "valid": present[:, None].repeat(1, 14), "present": present.clone()}
    out = module._mirror_negatives(batch)
    picked = present & ~out["present"]
    assert 0.3 < float(picked.sum()) / float(present.sum()) < 0.7
    assert not (out["present"] & ~present).any()  # an empty frame is never made a hand
    torch.testing.assert_close(out["image"][picked], torch.flip(batch["image"][picked], dims=[-1]))
    torch.testing.assert_close(out["image"][~picked], batch["image"][~picked])
    assert not out["valid"][picked].any() and out["valid"][~picked].equal(batch["valid"][~picked])
    again = module._mirror_negatives(batch)
    assert again["present"].equal(out["present"])
    off = A2JModule(with_values(cfg, {"loss.mirror_negatives": 0.0}), spec)._mirror_negatives(batch)
    assert off is batch


def test_every_runtime_gives_the_sigmoid_or_nan(tmp_path) -> None:
    torch.manual_seed(0)
    spec = get_spec("nyu")
    meta = metadata_for(spec, "resnet18", input_size=S)
    crops = torch.randn(3, 1, S, S)
    with_head = a2j_resnet18(num_joints=14, input_size=S, presence=True).eval()
    without = a2j_resnet18(num_joints=14, input_size=S).eval()
    with torch.no_grad():
        expected = torch.sigmoid(with_head(crops).presence_logit).numpy()
        assert len(DeployedA2J(without)(crops)) == 3  # no presence output: no NaN tensor in its files
        np.testing.assert_allclose(DeployedA2J(with_head)(crops)[2].numpy(), expected, rtol=1e-6)
    path = export_onnx(with_head, {**meta, "model": with_head.config.to_dict()}, tmp_path / "p.onnx")
    joints, weights, presence, spread = onnx_outputs(onnx_session(path))(crops.numpy())
    assert spread.shape == (3, 14) and np.isfinite(spread).all()
    np.testing.assert_allclose(presence, expected, atol=1e-5)
    # files from before the presence and the spread outputs: what they have, and NaN for the rest
    import onnx

    for gone in ("presence", "joint_spread"):
        proto = onnx.load(str(path))
        keep = [o for o in proto.graph.output if o.name != gone]
        del proto.graph.output[:]
        proto.graph.output.extend(keep)
        onnx.save(proto, str(tmp_path / "old.onnx"))
        old = onnx_outputs(onnx_session(tmp_path / "old.onnx"))(crops.numpy())
        assert len(old) == 4
        np.testing.assert_allclose(old[0], joints, atol=1e-6)
        lost, kept = (old[2], old[3]) if gone == "presence" else (old[3], old[2])
        assert np.isnan(lost).all() and np.isfinite(kept).all()
        np.testing.assert_allclose(kept, spread if gone == "presence" else presence, atol=1e-5)


def _frames(folder, n=2):
    from a2j.data.readers import open_dataset
    from a2j.data.synth import write_dataset

    write_dataset("nyu", folder / "data", n, split="test", progress=False)
    reader = open_dataset("nyu", folder / "data", split="test")
    frames = folder / "frames"
    frames.mkdir()
    for i in range(n):
        np.save(frames / f"f{i}.npy", reader.load_depth(i))
    return frames


def test_predict_writes_no_hand_under_the_threshold_and_the_score_otherwise(tmp_path) -> None:
    from a2j.cli import main
    from a2j.inference.predictor import Predictor

    torch.manual_seed(0)
    spec = get_spec("nyu")
    model = a2j_resnet18(num_joints=14, input_size=S, presence=True).eval()
    ckpt = save_checkpoint(tmp_path / "p.safetensors", model, metadata_for(spec, "resnet18", input_size=S))
    frames = _frames(tmp_path)
    predictor = Predictor(ckpt, device="cpu")
    result = predictor.predict(np.load(frames / "f0.npy"))
    with torch.no_grad():
        crop = predictor.prepare(np.load(frames / "f0.npy"))[0]
        expected = float(torch.sigmoid(model(torch.from_numpy(crop)[None, None]).presence_logit)[0])
    assert result.presence == pytest.approx(expected, abs=1e-6)
    # a sigmoid never reaches 1: at threshold 1 no frame holds a hand; at 0 every one does
    for threshold, hands in (("1", 0), ("0", 1)):
        out = tmp_path / f"out{threshold}"
        assert main(["predict", str(ckpt), str(frames), "--out", str(out), "--no-overlay", "--max-hands", "1",
                     "--presence-threshold", threshold]) == 0
        record = json.loads((out / "f0.json").read_text())
        assert len(record["hands"]) == hands and record["presence"] == pytest.approx(expected, abs=1e-5)
        if hands:
            assert record["hands"][0]["score"] == pytest.approx(expected, abs=1e-5)
    assert main(["predict", str(ckpt), str(frames), "--out", str(tmp_path / "bad"), "--presence-threshold",
                 "1.5"]) == 2
    # several hands (the default with a head): a head taught mirrored hands as no hand (the training
    # config's loss.mirror_negatives) sees each candidate mirrored too and keeps the view it scores
    # higher (a left hand is a right one in a mirror); one that was not taught sees the crop as it is
    with torch.no_grad():
        flipped = torch.from_numpy(np.ascontiguousarray(crop[:, ::-1]))[None, None]
        mirrored = float(torch.sigmoid(model(flipped).presence_logit)[0])
    taught = save_checkpoint(tmp_path / "m.safetensors", model, metadata_for(
        spec, "resnet18", input_size=S, config={"loss": {"mirror_negatives": 0.25}}))
    for path, score in ((ckpt, expected), (taught, max(expected, mirrored))):
        out = tmp_path / f"two-{path.stem}"
        assert main(["predict", str(path), str(frames), "--out", str(out), "--no-overlay",
                     "--presence-threshold", "0"]) == 0
        record = json.loads((out / "f0.json").read_text())
        assert record["presence"] == pytest.approx(score, abs=1e-5) and mirrored != expected


def test_a_model_without_the_head_has_no_score_and_keeps_its_hands(tmp_path) -> None:
    from a2j.cli import main

    torch.manual_seed(0)
    spec = get_spec("nyu")
    ckpt = save_checkpoint(tmp_path / "n.safetensors", a2j_resnet18(num_joints=14, input_size=S),
                           metadata_for(spec, "resnet18", input_size=S))
    frames = _frames(tmp_path, 1)
    assert main(["predict", str(ckpt), str(frames), "--out", str(tmp_path / "o"), "--no-overlay",
                 "--presence-threshold", "1"]) == 0
    record = json.loads((tmp_path / "o" / "f0.json").read_text())
    assert record["presence"] is None and len(record["hands"]) == 1
    assert record["hands"][0]["score"] in (0.0, 1.0)


def test_presence_training_needs_frames_without_a_hand(tmp_path) -> None:
    from a2j.data.synth import write_dataset
    from a2j.training.datamodule import A2JDataModule
    from a2j.training.loading import load_config

    write_dataset("nyu", tmp_path / "d", 6, split="train", progress=False)
    with pytest.raises(ValueError, match=r"model\.presence=true learns from frames with and without a hand"):
        A2JDataModule(load_config("synth-hand", [f"data.root={tmp_path / 'd'}", "model.presence=true"]))
    write_dataset("nyu", tmp_path / "e", 12, split="train", progress=False, empty_fraction=0.4)
    data = A2JDataModule(load_config("synth-hand", [f"data.root={tmp_path / 'e'}", "model.presence=true",
                                                    "data.val_fraction=0.25"]))
    assert len(data.train_indices) + len(data.val_indices) == 12  # the empty frames stay in
    item = data._dataset(data.train_indices, False)[0]
    assert "present" in item
    assert "train the presence head" in data.empty_note
