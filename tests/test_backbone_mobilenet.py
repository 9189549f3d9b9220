"""MobileNetV3-Large trunk: both maps at output stride 16 with the documented channels, the layer
split reassembling torchvision's whole ``features``, ImageNet state dicts loading by torchvision's
names, and the A2J built on it (config, checkpoint round trip, ONNX export)."""

from __future__ import annotations

import pytest
import torch
from torchvision import models as tvm

from a2j.models import A2JConfig, a2j_mobilenet_v3_large
from a2j.models import backbone as backbone_module
from a2j.models.backbone import BACKBONES, build_trunk

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("size", [32, 96, 176])
def test_both_maps_at_stride_16(size):
    trunk = build_trunk("mobilenet_v3_large").eval()
    assert trunk.out_channels == (112, 960)
    with torch.no_grad():
        c3, c4 = trunk(torch.zeros(2, 3, size, size))
    assert tuple(c3.shape) == (2, 112, size // 16, size // 16)
    assert tuple(c4.shape) == (2, 960, size // 16, size // 16)


@pytest.mark.parametrize("name", ["mobilenet_v3_large", pytest.param("resnet18", marks=pytest.mark.slow)])
def test_running_statistics_catch_up_within_a_short_run(name):
    # A2J's runs are short: after 200 training-mode passes over one batch, eval mode (running
    # statistics) must give about what train mode (the batch's own statistics) gives. Measured on
    # these inputs: momentum 0.1 leaves the maps 1-25 % apart (the unbiased running variance of
    # 4x4 maps, amplified by near-constant channels of a random net); torchvision's MobileNetV3
    # momentum of 0.01 leaves them 100 % apart (0.99**200 = 13 % of the initial statistics remain,
    # against channel variances far below 1), ResNet-18 at 0.01 about 75 %.
    torch.manual_seed(0)
    trunk = build_trunk(name)
    x = torch.randn(8, 3, 64, 64)  # a normalised depth crop is of this order
    with torch.no_grad():
        trunk.train()
        for _ in range(200):
            train_maps = trunk(x)
        trunk.eval()
        eval_maps = trunk(x)
    for train_map, eval_map in zip(train_maps, eval_maps, strict=True):
        relative = (eval_map - train_map).norm() / train_map.norm()
        assert relative < 0.5, f"{name}: eval mode differs from train mode by {relative:.1%}"


def test_split_reassembles_torchvision_features():
    torch.manual_seed(0)
    net = tvm.mobilenet_v3_large(weights=None, dilated=True).eval()
    trunk = backbone_module.MobileNetV3Trunk(net).eval()
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        _, c4 = trunk(x)
        whole = net.features(x)
    torch.testing.assert_close(c4, whole, rtol=0, atol=0)
    # without dilation torchvision's net would end at stride 32: the dilation is what gives 16
    with torch.no_grad():
        plain = tvm.mobilenet_v3_large(weights=None).features.eval()(x)
    assert plain.shape[-1] == 64 // 32


def test_imagenet_state_dict_loads_by_torchvision_names(monkeypatch):
    torch.manual_seed(1)
    source = tvm.mobilenet_v3_large(weights=None).state_dict()  # with the classifier, as the file holds
    monkeypatch.setattr(backbone_module, "_load_imagenet", lambda weights: source)
    trunk = build_trunk("mobilenet_v3_large", "imagenet")
    own = trunk.state_dict()
    assert all(torch.equal(own[k], source[k]) for k in own)  # trunk keys are "features.<i>...", as torchvision's
    assert not any(k.startswith("classifier") for k in own)
    assert BACKBONES["mobilenet_v3_large"].weights.IMAGENET1K_V1 is not None


def test_a2j_on_mobilenet_config_and_checkpoint(tmp_path):
    from a2j.checkpoint import load_checkpoint, metadata_for, save_checkpoint
    from a2j.data.specs import get_spec

    torch.manual_seed(0)
    model = a2j_mobilenet_v3_large(num_joints=14, input_size=64).eval()
    assert model.config == A2JConfig(backbone="mobilenet_v3_large", num_joints=14, depth=True, input_size=64,
                                     pretrained=model.config.pretrained)
    x = torch.randn(2, 1, 64, 64)
    with torch.no_grad():
        out = model(x)
    assert tuple(out.joints.shape) == (2, 14, 3) and tuple(out.anchor_logits.shape) == (2, 16 * 16, 14)
    path = save_checkpoint(tmp_path / "m.safetensors", model,
                           metadata_for(get_spec("nyu"), "mobilenet_v3_large", input_size=64))
    again, meta = load_checkpoint(path)
    with torch.no_grad():
        torch.testing.assert_close(again.eval()(x).joints, out.joints)


def test_mobilenet_exports_to_onnx(tmp_path):
    pytest.importorskip("onnxruntime")
    from a2j.runtime.evalset import synthetic_crops
    from a2j.runtime.export import DeployedA2J, export_onnx, onnx_session

    torch.manual_seed(0)
    model = a2j_mobilenet_v3_large(num_joints=14, input_size=32).eval()
    path = export_onnx(model, {"input_size": 32, "dataset": "nyu"}, tmp_path / "m.onnx", dynamo=False)
    crops = synthetic_crops(2, 32, seed=3)
    got = onnx_session(path).run(["joints"], {"crop": crops})[0]
    with torch.no_grad():
        ref = DeployedA2J(model)(torch.from_numpy(crops))[0].numpy()
    assert abs(got - ref).max() < 1e-3
