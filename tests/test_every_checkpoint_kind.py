"""Every command takes every checkpoint kind of a custom-data model (dataset name unknown to a2j):
a2j .safetensors, Lightning .ckpt, exported ONNX and TorchScript give the same `a2j test`
predictions and the same `a2j predict` joints (float32 rounding apart)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from _files import flip_tensor_byte
from _train_data import write_hand_dataset
from a2j.checkpoint import file_kind, metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.readers.custom import load_meta
from a2j.evaluation.predictions import read_uvd_txt
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("kinds")
    data = write_hand_dataset(root / "data", n=4, split="test")
    spec = load_meta(data)
    torch.manual_seed(1)
    model = a2j_resnet18(num_joints=spec.num_joints, input_size=32).eval()
    meta = metadata_for(spec, "resnet18", input_size=32)
    st = save_checkpoint(root / "m.safetensors", model, meta)
    ckpt = root / "m.ckpt"  # the layout `a2j train` writes (state_dict with model.* keys + a2j_metadata)
    torch.save({"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()}, "a2j_metadata": meta,
                "epoch": 0}, ckpt)
    assert main(["export", str(st), str(root / "m.onnx"), "--format", "onnx", "--legacy-onnx", "--no-check"]) == 0
    assert main(["export", str(ckpt), str(root / "m.pt"), "--format", "torchscript", "--no-check"]) == 0
    return {"root": root, "data": data, "spec": spec,
            "kinds": {"safetensors": st, "torch": ckpt, "onnx": root / "m.onnx", "torchscript": root / "m.pt"}}


def test_file_kinds_by_content(files) -> None:
    for kind, path in files["kinds"].items():
        assert file_kind(path) == kind
        renamed = path.with_name(f"renamed_{kind}.bin")  # the suffix plays no part
        renamed.write_bytes(path.read_bytes())
        assert file_kind(renamed) == kind


def test_zip_of_unknown_version_is_refused_naming_the_file(files, tmp_path, capsys) -> None:
    # Found by flipping bytes of an exported .pt: a central-directory entry whose "version needed to
    # extract" (offset 6 of the entry, after the 4-byte signature and "version made by") reads 189 makes
    # zipfile raise NotImplementedError("zip file version 18.9"), which used to escape as a traceback.
    raw = bytearray(files["kinds"]["torchscript"].read_bytes())
    entry = raw.rfind(b"PK\x01\x02")
    assert entry > 0
    raw[entry + 6] = 189
    bad = tmp_path / "bent.pt"
    bad.write_bytes(raw)
    assert file_kind(bad) == "unknown"
    capsys.readouterr()
    assert main(["predict", str(bad), str(files["data"] / "depth"), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bent.pt" in err[0], err


@pytest.mark.parametrize("kind", ["torchscript", "torch"])
def test_changed_tensor_byte_is_refused_by_the_zip_checksum(files, tmp_path, capsys, kind) -> None:
    # torch's own reader skips the CRC-32 of each member: without the check this file loads and runs
    # with one weight changed.
    bad = tmp_path / f"flipped_{kind}.bin"
    flip_tensor_byte(files["kinds"][kind], bad)
    assert file_kind(bad) == kind  # the archive's structure is intact
    capsys.readouterr()
    assert main(["predict", str(bad), str(files["data"] / "depth"), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and bad.name in err[0] and "CRC-32" in err[0], err


def test_test_and_predict_agree_across_kinds(files) -> None:
    root, spec = files["root"], files["spec"]
    tests, tables = {}, {}
    for kind, path in files["kinds"].items():
        out = root / f"test_{kind}.txt"
        assert main(["test", "--dataset", "custom", "--data-root", str(files["data"]), "--checkpoint", str(path),
                     "--out", str(out), "--workers", "0"]) == 0
        tests[kind] = read_uvd_txt(out, num_joints=spec.num_joints).values
        pred = root / f"pred_{kind}"
        assert main(["predict", str(path), str(files["data"] / "depth"), "--out", str(pred), "--no-overlay"]) == 0
        with open(pred / "predictions.csv", newline="") as f:
            rows = list(csv.reader(f))
        assert rows[0][1] == f"{spec.joint_names[0]}_u"
        tables[kind] = np.array([[float(v) for v in r[1:]] for r in rows[1:]])
    for kind in ("torch", "onnx", "torchscript"):
        np.testing.assert_allclose(tests[kind], tests["safetensors"], atol=0.02, err_msg=kind)
        np.testing.assert_allclose(tables[kind], tables["safetensors"], atol=0.02, err_msg=kind)


def test_openvino_ir_and_other_xml(tmp_path) -> None:
    ir = tmp_path / "model.bin.txt"
    ir.write_text('<?xml version="1.0"?>\n<net name="Model0" version="11">\n\t<layers>\n')
    page = tmp_path / "model.xml"
    page.write_text("<html><body>not a model</body></html>")
    assert file_kind(ir) == "openvino" and file_kind(page) == "unknown"
