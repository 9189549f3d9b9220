"""Bad checkpoints through every command that reads one, as a table (issue 11.1, 11.4).

Each case builds one hostile or broken file and runs one command on it through ``a2j.cli.main``.
Every case must: exit 2, print no traceback, name the file (and the field where there is one), and
leave no output behind. Plus the file a 1-byte check misread: a valid checkpoint whose safetensors
header length has the low byte 0x80 (which looks like a pickle's first byte) works everywhere.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from safetensors.torch import save as safetensors_bytes

from _train_data import write_hand_dataset
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.readers.custom import load_meta
from a2j.models import a2j_resnet18

S = 32
pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ----------------------------------------------------------------------------- builders
@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict:
    """A tiny custom dataset, a model for it, its good checkpoint and metadata, an exported ONNX."""
    root = tmp_path_factory.mktemp("bad_ckpt")
    data = write_hand_dataset(root / "data", n=4, split="test")
    spec = load_meta(data)
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, input_size=S).eval()
    meta = metadata_for(spec, "resnet18", input_size=S)
    good = save_checkpoint(root / "good.safetensors", model, meta)
    assert main(["export", str(good), str(root / "good.onnx"), "--format", "onnx", "--legacy-onnx",
                 "--no-check"]) == 0
    return {"root": root, "data": data, "spec": spec, "model": model, "meta": meta, "good": good,
            "onnx": root / "good.onnx"}


def _raw_safetensors(path: Path, model: torch.nn.Module, meta: dict, state: dict | None = None) -> Path:
    """A safetensors checkpoint written without save_checkpoint's checks (any metadata, any tensors)."""
    tensors = {k: v.contiguous() for k, v in (state or model.state_dict()).items()}
    header = {"a2j_format": "1", "a2j_metadata": json.dumps(meta)}  # json writes NaN as NaN
    path.write_bytes(safetensors_bytes(tensors, metadata=header))
    return path


def _with(world: dict, name: str, **changes) -> Path:
    meta = {**world["meta"], **changes}
    return _raw_safetensors(world["root"] / name, world["model"], meta)


def truncated(w):
    p = w["root"] / "cut.safetensors"
    p.write_bytes(w["good"].read_bytes()[:50_000])
    return p


def random_bytes(w):
    p = w["root"] / "noise.safetensors"
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return p


def empty(w):
    p = w["root"] / "empty.ckpt"
    p.write_bytes(b"")
    return p


def text_as_ckpt(w):
    p = w["root"] / "notes.ckpt"
    p.write_text("epoch=3 loss=0.1\n")
    return p


def pickle_lookalike(w):
    # First byte 0x80 and a pickle protocol byte, but not torch's magic number: not a torch file.
    p = w["root"] / "lookalike.pth"
    p.write_bytes(b"\x80\x02" + bytes(200))
    return p


def nan_weight(w):
    state = dict(w["model"].state_dict())
    key = "offset_head.output.weight"
    state[key] = state[key].clone()
    state[key][0, 0, 0, 0] = math.nan
    return _raw_safetensors(w["root"] / "nanweight.safetensors", w["model"], w["meta"], state)


def inf_weight_ckpt(w):
    state = {f"model.{k}": v.clone() for k, v in w["model"].state_dict().items()}
    state["model.backbone.conv1.weight"][0, 0, 0, 0] = math.inf
    p = w["root"] / "infweight.ckpt"
    torch.save({"state_dict": state, "a2j_metadata": w["meta"]}, p)
    return p


def corrupt_onnx(w):
    p = w["root"] / "cut.onnx"
    p.write_bytes(w["onnx"].read_bytes()[:3000])
    return p


def onnx_bad_meta(w):
    proto = onnx.load(str(w["onnx"]))
    for entry in proto.metadata_props:
        if entry.key == "a2j":
            entry.value = json.dumps({**json.loads(entry.value), "std": 0})
    p = w["root"] / "badstd.onnx"
    p.write_bytes(proto.SerializeToString())
    return p


def onnx_wrong_joint_count(w):
    # An exported graph of 5 joints whose metadata claims 4 (joint names to match): caught on the first crop.
    proto = onnx.load(str(w["onnx"]))
    for entry in proto.metadata_props:
        if entry.key == "a2j":
            meta = json.loads(entry.value)
            meta.update(num_joints=4, joint_names=list("abcd"), skeleton=[], model=None)
            entry.value = json.dumps({k: v for k, v in meta.items() if v is not None})
    p = w["root"] / "k4.onnx"
    p.write_bytes(proto.SerializeToString())
    return p


def onnx_no_meta(w):
    proto = onnx.load(str(w["onnx"]))
    del proto.metadata_props[:]
    p = w["root"] / "nometa.onnx"
    p.write_bytes(proto.SerializeToString())
    return p


def unknown_dataset_lacking_facts(w):
    meta = {k: v for k, v in w["meta"].items() if k not in ("intrinsics", "image_size", "joint_names", "skeleton")}
    return _raw_safetensors(w["root"] / "old_custom.safetensors", w["model"], meta)


def official_pth(w):
    from test_official_checkpoint import official_state_dict

    p = w["root"] / "authors.pth"  # not a published name (NYU.pth would name its dataset)
    if not p.exists():
        torch.save(official_state_dict(14, True), p)
    return p


def plain_zip(w):
    import zipfile

    p = w["root"] / "photos.ckpt"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("readme.txt", "not a model")
    return p


def foreign_safetensors(w):
    p = w["root"] / "foreign.safetensors"
    p.write_bytes(safetensors_bytes({"w": torch.zeros(2)}, metadata={"format": "pt"}))
    return p


def lightning_without_metadata(w):
    p = w["root"] / "other.ckpt"
    torch.save({"state_dict": {f"model.{k}": v for k, v in w["model"].state_dict().items()}, "epoch": 3}, p)
    return p


def frames(w) -> str:
    return str(w["data"] / "depth")


def _predict(ckpt: Path, w: dict, *extra: str) -> list[str]:
    return ["predict", str(ckpt), frames(w), "--out", str(w["root"] / "out_predict"), *extra]


def _test(ckpt: Path, w: dict, *extra: str) -> list[str]:
    return ["test", "--dataset", "custom", "--data-root", str(w["data"]), "--checkpoint", str(ckpt),
            "--out", str(w["root"] / "out_test.txt"), "--workers", "0", *extra]


def _export(ckpt: Path, w: dict, *extra: str) -> list[str]:
    return ["export", str(ckpt), str(w["root"] / "out_export.onnx"), "--format", "onnx", *extra]


def _live(ckpt: Path, w: dict, *extra: str) -> list[str]:
    return ["live", str(ckpt), "--source", "folder", "--path", frames(w), "--save", str(w["root"] / "out_live"),
            *extra]


def _convert(ckpt: Path, w: dict, *extra: str) -> list[str]:
    return ["convert-official", str(ckpt), str(w["root"] / "out_convert.safetensors"), *extra]


# (case id, file builder, command, extra args, text the message must hold besides the file name)
CASES: list[tuple[str, Callable, Callable, tuple[str, ...], str]] = [
    ("truncated-safetensors", truncated, _predict, (), "corrupt"),
    ("random-bytes", random_bytes, _test, (), "unknown file type"),
    ("empty-file", empty, _export, (), "unknown file type"),
    ("text-as-ckpt", text_as_ckpt, _live, (), "unknown file type"),
    ("pickle-lookalike", pickle_lookalike, _predict, (), "unknown file type"),
    ("joint-names-count", lambda w: _with(w, "names.safetensors", joint_names=["a", "b"]), _predict, (),
     "'joint_names'"),
    ("model-and-flat-disagree", lambda w: _with(w, "k.safetensors", num_joints=4, joint_names=list("abcd"),
                                                skeleton=[], model=w["model"].config.to_dict()),
     _predict, (), "'num_joints'"),
    ("std-zero", lambda w: _with(w, "std0.safetensors", std=0.0), _predict, (), "'std'"),
    ("std-nan", lambda w: _with(w, "stdnan.safetensors", std=math.nan), _test, (), "'std'"),
    ("mean-inf", lambda w: _with(w, "meaninf.safetensors", mean=math.inf), _live, (), "'mean'"),
    ("input-size-huge", lambda w: _with(w, "huge.safetensors", input_size=100000), _predict, (), "'input_size'"),
    ("input-size-odd", lambda w: _with(w, "odd.safetensors", input_size=100), _export, (), "'input_size'"),
    ("intrinsics-nan", lambda w: _with(w, "intr.safetensors", intrinsics=[math.nan, 1.0, 2.0, 3.0]), _predict, (),
     "'intrinsics'"),
    ("fx-zero", lambda w: _with(w, "fx0.safetensors", intrinsics=[0.0, 100.0, 80.0, 60.0]), _live, (),
     "'intrinsics'"),
    ("depth-unit", lambda w: _with(w, "unit.safetensors", depth_unit="furlong"), _predict, (), "'depth_unit'"),
    ("preprocessing", lambda w: _with(w, "prep.safetensors", preprocessing="magic"), _test, (), "'preprocessing'"),
    ("skeleton-index", lambda w: _with(w, "skel.safetensors", skeleton=[[0, 99]]), _predict, (), "'skeleton'"),
    ("cube-negative", lambda w: _with(w, "cube.safetensors", cube_xy=-5.0), _predict, (), "'cube_xy'"),
    ("zip-not-torch", plain_zip, _test, (), "unknown file type"),
    ("safetensors-not-a2j", foreign_safetensors, _export, (), "a2j_metadata"),
    ("lightning-not-a2j", lightning_without_metadata, _predict, (), "a2j_metadata"),
    ("nan-weights", nan_weight, _predict, (), "'offset_head.output.weight'"),
    ("inf-weights-lightning", inf_weight_ckpt, _test, (), "'backbone.conv1.weight'"),
    ("corrupt-onnx", corrupt_onnx, _predict, (), "unknown file type"),
    ("onnx-bad-std", onnx_bad_meta, _live, (), "'std'"),
    ("onnx-no-metadata", onnx_no_meta, _predict, (), "metadata"),
    ("onnx-graph-vs-metadata", onnx_wrong_joint_count, _predict, (), "'num_joints'"),
    ("onnx-into-export", lambda w: w["onnx"], _export, (), "exported ONNX"),
    ("custom-lacking-facts", unknown_dataset_lacking_facts, _predict, (), "intrinsics"),
    ("authors-without-dataset", official_pth, _predict, (), "--dataset"),
    ("authors-wrong-dataset", official_pth, _export, ("--dataset", "k2hpd"), "k2hpd"),
    ("authors-unknown-dataset", official_pth, _convert, ("--dataset", "nyuu"), "nyuu"),
    ("convert-a2j-file", lambda w: w["good"], _convert, ("--dataset", "nyu"), "already an a2j"),
    ("wrong-dataset-for-test", lambda w: _with(w, "itop.safetensors", dataset="itop-side"), _test, (), "itop-side"),
]


def _outputs(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir() if p.name.startswith("out_"))


@pytest.mark.parametrize(("builder", "command", "extra", "needle"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_bad_checkpoint_is_refused(world, capsys, builder, command, extra, needle) -> None:
    path = builder(world)
    capsys.readouterr()
    code = main(command(path, world, *extra))
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip() and "%|" not in line]
    assert len(lines) == 1, err  # one message (a progress bar may stand before it)
    assert path.name in err
    if "authors" in needle or needle.startswith("--"):
        assert needle in err
    else:
        assert needle.lower() in err.lower(), err
    assert _outputs(world["root"]) == [], "a refused command left output behind"


def _header_low_byte_0x80(w) -> Path:
    """The good checkpoint re-saved with padding in its metadata so that the safetensors header
    length (u64 little endian, the file's first bytes) has the low byte 0x80."""
    path = w["root"] / "b80.safetensors"
    save_checkpoint(path, w["model"], {**w["meta"], "note": ""})
    data = path.read_bytes()
    n = int.from_bytes(data[:8], "little")
    json_length = len(data[8 : 8 + n].rstrip(b" "))  # safetensors pads the JSON with spaces to 8 bytes
    pad = (0x80 - json_length) % 256  # one "x" adds one byte: the JSON then ends at a multiple of 8
    save_checkpoint(path, w["model"], {**w["meta"], "note": "x" * pad})
    assert path.read_bytes()[0] == 0x80
    return path


@pytest.mark.parametrize("command", [_predict, _test, _export], ids=["predict", "test", "export"])
def test_safetensors_whose_header_length_starts_with_0x80(world, command, tmp_path) -> None:
    path = _header_low_byte_0x80(world)
    extra = ("--legacy-onnx",) if command is _export else ()  # the faster exporter; both read the file alike
    assert main(command(path, world, *extra)) == 0
    for out in _outputs(world["root"]):  # clean up for the refusal cases
        if out.is_dir():
            import shutil

            shutil.rmtree(out)
        else:
            out.unlink()


def test_openvino_missing_is_the_machine_and_names_the_extra(world, tmp_path, monkeypatch, capsys):
    # exit 1 (a package to install, not bad input), no traceback, the extra to install named
    monkeypatch.setitem(sys.modules, "openvino", None)  # import openvino -> ImportError
    out = tmp_path / "m.xml"
    assert main(["export", str(world["good"]), str(out), "--format", "openvino", "--no-check"]) == 1
    err = capsys.readouterr().err
    assert "'openvino'" in err and "a2j[openvino]" in err and "Traceback" not in err
    assert not out.exists()
