"""The authors' released checkpoints: layout, mapping, errors (spec §6).

The real files cannot be downloaded here, so each test builds a state dict in the documented
official layout (random tensors; key order and shapes checked against the published key lists
when ``shared/spec`` is present) and decodes it with an independent implementation of the
authors' network and post-processing written below from spec §6: their (B, W, H, C) head
reshape (feature column outermost), their channel layout and (row, col, depth) output.
"""

from __future__ import annotations

import argparse
import collections
import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
import torchvision

from a2j.checkpoint import load_checkpoint, read_metadata
from a2j.cli import main as cli_main
from a2j.models import load_official_checkpoint

SPEC_DIR = Path(__file__).resolve().parents[2] / "shared" / "spec"
HEAD_NAMES = ("regressionModel", "classificationModel", "DepthRegressionModel")


# ----------------------------------------------------------------------------- official layout
def official_shapes(num_joints: int, depth: bool) -> list[tuple[str, tuple[int, ...]]]:
    """Keys and shapes of the authors' layout, in order: torchvision ResNet-50 names under
    ``Backbone.model.`` (fc included), then regression, classification and depth heads."""
    with torch.device("meta"):  # names and shapes only
        resnet = torchvision.models.resnet50(replace_stride_with_dilation=[False, False, True])
    shapes = [("Backbone.model." + k, tuple(v.shape)) for k, v in resnet.state_dict().items()]
    for head, cin, per_anchor in (("regressionModel", 2048, 2), ("classificationModel", 1024, 1),
                                  ("DepthRegressionModel", 2048, 1)):
        if head == "DepthRegressionModel" and not depth:
            continue
        for i in range(1, 5):
            shapes += [(f"{head}.conv{i}.weight", (256, cin if i == 1 else 256, 3, 3))]
            shapes += [(f"{head}.conv{i}.bias", (256,))]
            shapes += [(f"{head}.bn{i}.{n}", (256,)) for n in ("weight", "bias", "running_mean", "running_var")]
            shapes += [(f"{head}.bn{i}.num_batches_tracked", ())]
        out = 16 * num_joints * per_anchor
        shapes += [(f"{head}.output.weight", (out, 256, 3, 3)), (f"{head}.output.bias", (out,))]
    return shapes


def official_state_dict(num_joints: int, depth: bool, seed: int = 0) -> collections.OrderedDict:
    """A random state dict with ``official_shapes``, scaled so that activations stay moderate."""
    g = torch.Generator().manual_seed(seed)
    state = collections.OrderedDict()
    for key, shape in official_shapes(num_joints, depth):
        name = key.rsplit(".", 1)[1]
        if name == "num_batches_tracked":
            state[key] = torch.tensor(7, dtype=torch.int64)
        elif name == "running_var":
            state[key] = torch.rand(shape, generator=g) * 0.5 + 0.75
        elif name == "running_mean":
            state[key] = torch.randn(shape, generator=g) * 0.1
        elif len(shape) == 4:
            # Variance-keeping convs, damped so that the 16 residual blocks do not blow up.
            scale = 0.5 / math.sqrt(shape[1] * shape[2] * shape[3])
            if key.endswith("output.weight"):
                scale *= 6.0 if "classification" in key else 20.0  # varied logits, offsets of some pixels
            state[key] = torch.randn(shape, generator=g) * scale
        elif "bn" in key and name == "weight":
            state[key] = torch.rand(shape, generator=g) * 0.5 + 0.5
        else:  # biases (conv, bn, fc) and fc.weight
            state[key] = torch.randn(shape, generator=g) * (0.02 if len(shape) == 2 else 0.1)
    return state


def authors_decode(state: dict, x: torch.Tensor, num_joints: int) -> dict[str, torch.Tensor]:
    """Independent forward and post-processing in the authors' conventions (float64).

    Returns their per-anchor outputs in *their* anchor order and joints (B, K, 3|2) as (row, col, depth).
    """
    sd = {k: v.double() if v.is_floating_point() else v for k, v in state.items()}
    with torch.device("meta"):
        resnet = torchvision.models.resnet50(replace_stride_with_dilation=[False, False, True]).eval()
    backbone = {k[len("Backbone.model."):]: v for k, v in sd.items() if k.startswith("Backbone.model.")}
    resnet.load_state_dict(backbone, strict=True, assign=True)
    x = x.double().expand(-1, 3, -1, -1)
    with torch.no_grad():
        f = resnet.maxpool(resnet.relu(resnet.bn1(resnet.conv1(x))))
        c3 = resnet.layer3(resnet.layer2(resnet.layer1(f)))
        c4 = resnet.layer4(c3)

        def head(name: str, feat: torch.Tensor) -> torch.Tensor:
            for i in range(1, 5):
                feat = F.conv2d(feat, sd[f"{name}.conv{i}.weight"], sd[f"{name}.conv{i}.bias"], padding=1)
                feat = F.batch_norm(feat, sd[f"{name}.bn{i}.running_mean"], sd[f"{name}.bn{i}.running_var"],
                                    sd[f"{name}.bn{i}.weight"], sd[f"{name}.bn{i}.bias"], training=False, eps=1e-5)
                feat = F.relu(feat)
            out = F.conv2d(feat, sd[f"{name}.output.weight"], sd[f"{name}.output.bias"], padding=1)
            # their reshape: (B, C, H, W) -> (B, W, H, C), column outermost
            return out.permute(0, 3, 2, 1).contiguous()

        b = x.shape[0]
        reg = head("regressionModel", c4).view(b, -1, num_joints, 2)  # (B, A, K, (row, col))
        cls = head("classificationModel", c3).view(b, -1, num_joints)
        dep = head("DepthRegressionModel", c4).view(b, -1, num_joints) if "DepthRegressionModel.output.weight" in sd \
            else None
    hc, wc = x.shape[2] // 16, x.shape[3] // 16
    anchors = []
    for xc in range(wc):  # column outermost
        for yc in range(hc):
            for r in range(4):
                for s in range(4):
                    anchors.append((16 * yc + 2 + 4 * r, 16 * xc + 2 + 4 * s))
    anchors = torch.tensor(anchors, dtype=torch.float64)
    w = torch.softmax(cls, dim=1)
    rowcol = (w.unsqueeze(-1) * (anchors[None, :, None, :] + reg)).sum(1)
    joints = rowcol if dep is None else torch.cat([rowcol, (w * dep).sum(1, keepdim=True).transpose(1, 2)], -1)
    return {"joints": joints, "reg": reg, "cls": cls, "dep": dep, "anchors": anchors}


def their_to_our_index(hc: int, wc: int) -> torch.Tensor:
    """For each of their anchor indices, a2j's index: theirs ((x·Hc)+y)·16+a, ours ((y·Wc)+x)·16+a."""
    idx = []
    for xc in range(wc):
        for yc in range(hc):
            idx += [((yc * wc) + xc) * 16 + a for a in range(16)]
    return torch.tensor(idx)


@pytest.fixture(scope="module")
def nyu_file(tmp_path_factory) -> tuple[Path, dict]:
    state = official_state_dict(14, depth=True, seed=1)
    path = tmp_path_factory.mktemp("official") / "NYU.pth"
    torch.save(state, path)
    return path, state


@pytest.fixture(scope="module")
def k2hpd_file(tmp_path_factory) -> tuple[Path, dict]:
    state = official_state_dict(19, depth=False, seed=2)
    # The 2019 releases predate PyTorch's zip format: save this one in the legacy format.
    path = tmp_path_factory.mktemp("official") / "K2HPD.pth"
    torch.save(state, path, _use_new_zipfile_serialization=False)
    return path, state


# ----------------------------------------------------------------------------- layout check
@pytest.mark.parametrize("name, k, depth", [("nyu_k14_3d", 14, True), ("k2hpd_k19_2d", 19, False)])
def test_generated_layout_matches_published_key_list(name: str, k: int, depth: bool) -> None:
    tsv = SPEC_DIR / f"official_state_dict_{name}.tsv"
    if not tsv.is_file():
        pytest.skip(f"{tsv} not present")
    rows = [line.rstrip("\n").split("\t") for line in tsv.read_text().splitlines() if not line.startswith("#")]
    ours = [(key, "x".join(map(str, shape)) or "scalar", "int64" if key.endswith("num_batches_tracked") else "float32")
            for key, shape in official_shapes(k, depth)]
    assert ours == [tuple(r) for r in rows]


# ----------------------------------------------------------------------------- mapping
@pytest.mark.parametrize("which", ["nyu", "k2hpd"])
def test_official_mapping_matches_authors_post_processing(which: str, nyu_file, k2hpd_file) -> None:
    path, state = nyu_file if which == "nyu" else k2hpd_file
    k, depth = (14, True) if which == "nyu" else (19, False)
    model = load_official_checkpoint(path, k, depth=depth)
    assert not model.training
    x = torch.randn(2, 1, 48, 32, generator=torch.Generator().manual_seed(3))  # H ≠ W catches row/col mix-ups
    with torch.no_grad():
        ours = model(x)
    ref = authors_decode(state, x, k)
    # The weights must be non-trivial for this test to mean anything.
    w = torch.softmax(ref["cls"], 1)
    assert w.max() < 0.9 and ref["reg"].abs().mean() > 0.5

    order = their_to_our_index(3, 2)
    torch.testing.assert_close(ours.anchor_logits[:, order].double(), ref["cls"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(ours.offsets[:, order].flip(-1).double(), ref["reg"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(model.anchors_for(48, 32)[order].flip(-1).double(), ref["anchors"])
    if depth:
        torch.testing.assert_close(ours.depths[:, order].double(), ref["dep"], rtol=1e-4, atol=1e-4)
        swapped = ours.joints[..., [1, 0, 2]]
    else:
        assert ours.depths is None and ours.joints.shape == (2, 19, 2)
        swapped = ours.joints.flip(-1)
    torch.testing.assert_close(swapped.double(), ref["joints"], rtol=1e-5, atol=1e-4)


def test_official_via_load_checkpoint_and_cli(nyu_file, tmp_path, capsys) -> None:
    path, _ = nyu_file
    model, meta = load_checkpoint(path, dataset="nyu")
    assert meta["preprocessing"] == "authors" and meta["num_joints"] == 14 and meta["dataset"] == "nyu"
    assert meta["input_size"] == 176 and meta["architecture"] == "resnet50"
    out = tmp_path / "nyu.safetensors"
    assert cli_main(["convert-official", str(path), str(out), "--dataset", "nyu"]) == 0
    assert "14 joints" in capsys.readouterr().out
    assert read_metadata(out)["preprocessing"] == "authors"
    converted, meta2 = load_checkpoint(out)
    assert meta2["mean"] == pytest.approx(-0.66877532)
    x = torch.randn(1, 1, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(converted(x).joints, model(x).joints, rtol=0, atol=0)
    assert out.stat().st_mode & 0o044  # a normal file others may read, not the temp file's 0600
    # An a2j file (even this conversion's own output) is not an authors' checkpoint.
    assert cli_main(["convert-official", str(out), str(tmp_path / "again.safetensors"), "--dataset", "nyu"]) == 2
    assert "nyu.safetensors: already an a2j .safetensors checkpoint" in capsys.readouterr().err
    # The wrong dataset: the message names the file, the mismatch and the dataset the user typed.
    assert cli_main(["convert-official", str(path), str(tmp_path / "icvl.safetensors"), "--dataset", "icvl"]) == 2
    err = capsys.readouterr().err
    assert "NYU.pth: the checkpoint predicts 14 joints" in err and "dataset 'icvl': 16 joints, 3D" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nyu.safetensors"]


# ----------------------------------------------------------------------------- errors
def test_wrong_joint_count(nyu_file) -> None:
    with pytest.raises(ValueError, match=r"NYU\.pth.*14 joints.*num_joints=16"):
        load_official_checkpoint(nyu_file[0], 16)


def test_2d_file_as_3d_and_back(nyu_file, k2hpd_file) -> None:
    with pytest.raises(ValueError, match=r"K2HPD\.pth: a 2D checkpoint"):
        load_official_checkpoint(k2hpd_file[0], 19, depth=True)
    with pytest.raises(ValueError, match=r"NYU\.pth: a 3D checkpoint"):
        load_official_checkpoint(nyu_file[0], 14, depth=False)
    with pytest.raises(ValueError, match=r"2D checkpoint.*\(dataset 'itop-side': 15 joints, 3D\)"):
        load_checkpoint(k2hpd_file[0], dataset="itop-side")  # a 2D file given a 3D dataset's spec


@pytest.mark.parametrize("which", ["nyu", "k2hpd"])  # zip and legacy formats
def test_truncated_file(which: str, nyu_file, k2hpd_file, tmp_path) -> None:
    src = (nyu_file if which == "nyu" else k2hpd_file)[0]
    bad = tmp_path / "cut.pth"
    bad.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"cut\.pth: not a readable PyTorch file \(truncated or corrupt"):
        load_official_checkpoint(bad, 14)


def test_pickle_with_objects_is_refused(tmp_path) -> None:
    bad = tmp_path / "obj.pth"
    torch.save({"Backbone.model.conv1.weight": torch.zeros(1), "args": argparse.Namespace(lr=1)}, bad)
    with pytest.raises(ValueError, match=r"obj\.pth: the file holds pickled Python objects"):
        load_official_checkpoint(bad, 14)


def test_missing_and_unexpected_keys(nyu_file, tmp_path) -> None:
    state = dict(nyu_file[1])
    extra = dict(state, **{"someOtherModel.weight": torch.zeros(3)})
    torch.save(extra, tmp_path / "extra.pth")
    with pytest.raises(ValueError, match="unexpected keys.*someOtherModel.weight"):
        load_official_checkpoint(tmp_path / "extra.pth", 14)
    del state["DepthRegressionModel.bn2.running_var"]
    torch.save(state, tmp_path / "missing.pth")
    with pytest.raises(ValueError, match=r"missing\.pth.*missing \['depth_head\.bn2\.running_var'\]"):
        load_official_checkpoint(tmp_path / "missing.pth", 14)
    with pytest.raises(FileNotFoundError, match="nothere.pth"):
        load_official_checkpoint(tmp_path / "nothere.pth", 14)


def test_authors_file_needs_dataset_unless_its_published_name_says(nyu_file, tmp_path) -> None:
    """NYU.pth (a published file name) names its dataset; the same tensors under another name do not."""
    model, meta = load_checkpoint(nyu_file[0])
    assert meta["dataset"] == "nyu" and meta["preprocessing"] == "authors" and model.num_joints == 14
    renamed = tmp_path / "my_model.pth"
    renamed.write_bytes(nyu_file[0].read_bytes())
    with pytest.raises(ValueError, match="pass dataset="):
        load_checkpoint(renamed)


def test_weights_enum_name_is_a_checkpoint_path(nyu_file, tmp_path, monkeypatch) -> None:
    """`A2J_ResNet50_Weights.NYU` wherever a checkpoint is: the file in the torch hub cache."""
    import torch

    from a2j.checkpoint import open_model_file

    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "hub" / "checkpoints" / "NYU.pth")):
        open_model_file("A2J_ResNet50_Weights.NYU")
    (tmp_path / "hub" / "checkpoints").mkdir(parents=True)
    (tmp_path / "hub" / "checkpoints" / "NYU.pth").write_bytes(nyu_file[0].read_bytes())
    model, meta = load_checkpoint("A2J_ResNet50_Weights.NYU")
    assert meta["dataset"] == "nyu" and model.num_joints == 14
