"""a2j's checkpoint format: round trips, Lightning checkpoints, atomic writes, errors."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from a2j.checkpoint import load_checkpoint, metadata_for, read_metadata, save_checkpoint
from a2j.data.specs import get_spec
from a2j.models import a2j_resnet18


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    m = a2j_resnet18(num_joints=14, input_size=32)
    with torch.no_grad():  # non-default BN statistics, so a lost buffer would show
        for name, buf in m.named_buffers():
            if name.endswith("running_mean"):
                buf.normal_()
    return m.eval()


def _same_weights(a, b) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert list(sa) == list(sb)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def test_metadata_for_reads_the_dataset_spec() -> None:
    meta = metadata_for("itop_side", "a2j_resnet50", config={"epochs": 26})
    spec = get_spec("itop-side")
    assert meta["architecture"] == "resnet50" and meta["dataset"] == "itop-side"
    assert meta["num_joints"] == 15 and meta["joint_names"] == list(spec.joint_names)
    assert (meta["mean"], meta["std"], meta["input_size"]) == (3.44405131, 0.54039816, 288)
    assert meta["depth_scale"] == 50.0 and meta["kind"] == "body" and meta["depth"] is True
    assert meta["preprocessing"] == "a2j" and meta["config"] == {"epochs": 26}
    assert metadata_for(get_spec("k2hpd"), "resnet50")["depth"] is False


def test_safetensors_round_trip(model, tmp_path) -> None:
    path = tmp_path / "nyu.safetensors"
    meta = metadata_for("nyu", "resnet18", input_size=32, config={"lr": np.float32(3.5e-4)})
    save_checkpoint(path, model, meta)
    with safe_open(str(path), framework="pt") as f:
        assert f.metadata()["a2j_format"] == "1"
    loaded, meta2 = load_checkpoint(path)
    assert not loaded.training
    _same_weights(model, loaded)
    assert meta2["joint_names"] == list(get_spec("nyu").joint_names)
    assert meta2["config"]["lr"] == pytest.approx(3.5e-4)
    assert meta2["model_options"] == {"anchor_proposal": True, "shared_regression": False}
    assert torch.equal(loaded.anchors, model.anchors)
    x = torch.randn(1, 1, 32, 32)
    with torch.no_grad():
        assert torch.equal(loaded(x).joints, model(x).joints)
    assert read_metadata(path) == meta2
    assert [p.name for p in tmp_path.iterdir()] == ["nyu.safetensors"]  # no temporary file left


def test_ablation_switches_survive_the_round_trip(tmp_path) -> None:
    m = a2j_resnet18(num_joints=14, input_size=32, anchor_proposal=False, shared_regression=True)
    save_checkpoint(tmp_path / "abl.safetensors", m, metadata_for("nyu", "resnet18"))
    loaded, meta = load_checkpoint(tmp_path / "abl.safetensors")
    assert loaded.proposal_head is None and loaded.depth_head is None and loaded.shared_regression
    # The model config is stored as is: the crop size is the one the network was built for.
    assert loaded.input_size == 32 and meta["input_size"] == 32 and meta["model"]["input_size"] == 32
    _same_weights(m, loaded)


def test_failed_write_keeps_the_old_file(model, tmp_path, monkeypatch) -> None:
    path = tmp_path / "ckpt.safetensors"
    save_checkpoint(path, model, metadata_for("nyu", "resnet18"))
    before = path.read_bytes()

    def broken_replace(src, dst):
        raise OSError("disk full (test)")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, model, metadata_for("nyu", "resnet18", note="second"))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.safetensors"]


def test_metadata_must_agree_with_the_model(model, tmp_path) -> None:
    with pytest.raises(ValueError, match="num_joints=16 but the model has 14"):
        save_checkpoint(tmp_path / "x.safetensors", model, metadata_for("icvl", "resnet18"))
    with pytest.raises(ValueError, match="architecture='resnet50'"):
        save_checkpoint(tmp_path / "x.safetensors", model, metadata_for("nyu", "resnet50"))
    with pytest.raises(TypeError, match="not JSON-serialisable"):
        save_checkpoint(tmp_path / "x.safetensors", model, {"config": object()})


def test_lightning_checkpoint(model, tmp_path) -> None:
    meta = metadata_for("nyu", "resnet18")
    state = {"model." + k: v for k, v in model.state_dict().items()}
    state["loss.some_buffer"] = torch.zeros(2)  # other submodules of the LightningModule are ignored
    path = tmp_path / "epoch=3.ckpt"
    torch.save({"epoch": 3, "global_step": 10, "state_dict": state, "a2j_metadata": meta}, path)
    loaded, meta2 = load_checkpoint(path, dataset="NYU")
    _same_weights(model, loaded)
    assert meta2 == meta
    with pytest.raises(ValueError, match="made for dataset 'nyu', not 'icvl'"):
        load_checkpoint(path, dataset="icvl")
    torch.save({"state_dict": state}, tmp_path / "plain.ckpt")
    with pytest.raises(ValueError, match="without 'a2j_metadata'"):
        load_checkpoint(tmp_path / "plain.ckpt")
    del state["model.offset_head.output.bias"]
    torch.save({"state_dict": state, "a2j_metadata": meta}, tmp_path / "broken.ckpt")
    with pytest.raises(ValueError, match=r"broken\.ckpt.*missing \['offset_head\.output\.bias'\]"):
        load_checkpoint(tmp_path / "broken.ckpt")


def test_bad_files(model, tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="nothing.safetensors"):
        load_checkpoint(tmp_path / "nothing.safetensors")
    save_file({"w": torch.zeros(2)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(ValueError, match="without 'a2j_metadata'"):
        load_checkpoint(tmp_path / "foreign.safetensors")
    good = tmp_path / "good.safetensors"
    save_checkpoint(good, model, metadata_for("nyu", "resnet18"))
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(good.read_bytes()[:100_000])
    with pytest.raises(ValueError, match=r"cut\.safetensors.*truncated or corrupt"):
        load_checkpoint(cut)
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(ValueError, match="unknown file type"):
        load_checkpoint(tmp_path / "notes.txt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pth")
    with pytest.raises(ValueError, match="neither an a2j Lightning checkpoint nor an authors'"):
        load_checkpoint(tmp_path / "other.pth")


def test_written_file_has_normal_permissions(model, tmp_path) -> None:
    # The temporary file of an atomic write is private (0600); the checkpoint must follow the umask.
    old = os.umask(0o022)
    try:
        path = save_checkpoint(tmp_path / "shared.safetensors", model, metadata_for("nyu", "resnet18"))
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


def test_bad_metadata_fields_name_the_file(model, tmp_path) -> None:
    import json

    from safetensors.torch import save_file

    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    for field, value, match in [("architecture", "resnet99", "field 'architecture' is 'resnet99'"),
                                ("num_joints", "many", "field 'num_joints' must be an integer")]:
        meta = dict(metadata_for("nyu", "resnet18"), **{field: value})
        path = tmp_path / f"bad_{field}.safetensors"
        save_file(state, str(path), metadata={"a2j_format": "1", "a2j_metadata": json.dumps(meta)})
        with pytest.raises(ValueError, match=rf"bad_{field}\.safetensors: .*{match}"):
            load_checkpoint(path)
