"""The A2J network: decoding, layouts, shapes, gradients, determinism, tracing (spec §2)."""

from __future__ import annotations

import pytest
import torch
import torchvision

from a2j.losses import A2JLoss
from a2j.models import (
    A2J,
    A2JOutput,
    a2j_resnet18,
    a2j_resnet34,
    a2j_resnet50,
    a2j_resnet101,
    aggregate,
    anchor_grid,
    informative_anchors,
)

BUILDERS = {"resnet18": a2j_resnet18, "resnet34": a2j_resnet34, "resnet50": a2j_resnet50, "resnet101": a2j_resnet101}


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the test machine is shared
    yield
    torch.set_num_threads(threads)


# ----------------------------------------------------------------------------- aggregation
def test_one_hot_anchor_decodes_exactly_to_anchor_plus_offset() -> None:
    g = torch.Generator().manual_seed(0)
    anchors = anchor_grid(32, 32)  # (64, 2)
    b, k = 2, 3
    chosen = torch.tensor([[5, 20, 63], [0, 33, 48]])  # anchor per (sample, joint)
    logits = torch.zeros(b, 64, k)
    logits.scatter_(1, chosen.unsqueeze(1), 1e4)  # exp(-1e4) == 0: softmax exactly one-hot
    offsets = torch.randn(b, 64, k, 2, generator=g) * 5
    depths = torch.randn(b, 64, k, generator=g) * 50
    joints = aggregate(anchors, logits, offsets, depths)
    for i in range(b):
        for j in range(k):
            a = chosen[i, j]
            assert joints[i, j, :2].tolist() == (anchors[a] + offsets[i, a, j]).tolist()
            assert joints[i, j, 2].item() == depths[i, a, j].item()
    assert aggregate(anchors, logits, offsets).shape == (b, k, 2)  # 2D mode


def test_weighted_aggregation_matches_float64_reference() -> None:
    g = torch.Generator().manual_seed(1)
    anchors = anchor_grid(48, 32)
    logits = torch.randn(2, anchors.shape[0], 4, generator=g)
    offsets = torch.randn(2, anchors.shape[0], 4, 2, generator=g)
    depths = torch.randn(2, anchors.shape[0], 4, generator=g)
    w = torch.softmax(logits.double(), 1)
    ref_uv = torch.einsum("bak,bakt->bkt", w, anchors.double()[None, :, None] + offsets.double())
    ref_d = torch.einsum("bak,bak->bk", w, depths.double())
    out = aggregate(anchors, logits, offsets, depths)
    torch.testing.assert_close(out.double(), torch.cat([ref_uv, ref_d[..., None]], -1), rtol=1e-5, atol=1e-4)


def test_informative_anchors_threshold() -> None:
    probs = torch.tensor([0.5, 0.3, 0.19, 0.01])
    logits = probs.log().view(1, 4, 1)
    assert informative_anchors(logits).view(-1).tolist() == [True, True, True, False]
    assert informative_anchors(logits, threshold=0.25).view(-1).tolist() == [True, True, False, False]


def test_model_channel_layout_decodes_to_known_joints() -> None:
    """Output convs zeroed and biases set by a2j's documented channel layout (heads.py)."""
    k = 2
    model = a2j_resnet18(num_joints=k, input_size=32).eval()
    chosen = {0: (1, 2), 1: (2, 1)}  # joint -> in-cell (r, s); r ≠ s catches a u/v swap
    offset = {0: (1.5, -2.0), 1: (-0.25, 3.0)}  # (du, dv)
    depth = {0: 7.0, 1: -4.0}
    with torch.no_grad():
        for head in (model.offset_head, model.depth_head, model.proposal_head):
            head.output.weight.zero_()
            head.output.bias.zero_()
        for j in range(k):
            r, s = chosen[j]
            model.proposal_head.output.bias[(4 * r + s) * k + j] = 60.0  # channel a·K + j
            for a in range(16):
                model.offset_head.output.bias[(a * k + j) * 2 + 0] = offset[j][0]  # t = 0: u
                model.offset_head.output.bias[(a * k + j) * 2 + 1] = offset[j][1]  # t = 1: v
                model.depth_head.output.bias[a * k + j] = depth[j]
        out = model(torch.randn(2, 1, 32, 32))
    # weight 1/4 on the chosen anchor of each of the 2×2 cells: mean cell origin is (8, 8)
    for j in range(k):
        r, s = chosen[j]
        expected = [8 + 2 + 4 * s + offset[j][0], 8 + 2 + 4 * r + offset[j][1], depth[j]]
        torch.testing.assert_close(out.joints[:, j], torch.tensor([expected, expected]), rtol=0, atol=1e-4)


# ----------------------------------------------------------------------------- structure and shapes
def test_backbone_layer4_stride_and_dilation() -> None:
    r18 = a2j_resnet18(num_joints=1).backbone
    first, second = r18.layer4
    assert first.conv1.stride == (1, 1) and first.downsample[0].stride == (1, 1)
    assert first.conv1.dilation == (1, 1) and first.conv2.dilation == (1, 1)
    assert second.conv1.dilation == (1, 1) and second.conv2.dilation == (2, 2) and second.conv2.padding == (2, 2)
    with torch.device("meta"):
        r50 = a2j_resnet50(num_joints=1).backbone
        tv = torchvision.models.resnet50(replace_stride_with_dilation=[False, False, True])
    for ours, theirs in zip(r50.layer4, tv.layer4, strict=True):
        assert (ours.conv2.stride, ours.conv2.dilation) == (theirs.conv2.stride, theirs.conv2.dilation)
    assert [b.conv2.dilation for b in r50.layer4] == [(1, 1), (2, 2), (2, 2)]
    assert r50.layer4[0].conv2.stride == (1, 1)
    c3, c4 = r18(torch.randn(1, 3, 64, 64))
    assert c3.shape == (1, 256, 4, 4) and c4.shape == (1, 512, 4, 4)  # both at stride 16


def _check_shapes(out: A2JOutput, b: int, size: int, k: int, depth: bool) -> None:
    a = (size // 16) ** 2 * 16
    assert out.joints.shape == (b, k, 3 if depth else 2)
    assert out.anchor_logits.shape == (b, a, k)
    assert out.offsets.shape == (b, a, k, 2)
    assert (out.depths.shape == (b, a, k)) if depth else (out.depths is None)


@pytest.mark.parametrize("arch", ["resnet18", "resnet34"])
@pytest.mark.parametrize("size", [176, 288])
def test_output_shapes_small_backbones(arch: str, size: int) -> None:
    model = BUILDERS[arch](num_joints=14, input_size=size).eval()
    with torch.no_grad():
        out = model(torch.randn(1, 1, size, size))
    _check_shapes(out, 1, size, 14, True)
    assert model.anchors.shape == ((size // 16) ** 2 * 16, 2)
    assert torch.isfinite(out.joints).all()


@pytest.mark.parametrize("arch", list(BUILDERS))
@pytest.mark.parametrize("size, k, depth", [(176, 14, True), (288, 15, True), (288, 19, False)])
def test_output_shapes_every_backbone_meta(arch: str, size: int, k: int, depth: bool) -> None:
    # Shape propagation on the meta device: no compute, so R-50/101 at 288 stay cheap.
    with torch.device("meta"):
        model = BUILDERS[arch](num_joints=k, depth=depth, input_size=size)
        out = model(torch.empty(2, 1, size, size))
    _check_shapes(out, 2, size, k, depth)


@pytest.mark.slow
@pytest.mark.parametrize("arch", ["resnet50", "resnet101"])
def test_output_shapes_large_backbones_real(arch: str) -> None:
    model = BUILDERS[arch](num_joints=15, input_size=288).eval()
    with torch.no_grad():
        out = model(torch.randn(1, 1, 288, 288))
    _check_shapes(out, 1, 288, 15, True)
    assert torch.isfinite(out.joints).all()


def test_2d_mode_has_no_depth_branch() -> None:
    model = a2j_resnet18(num_joints=19, depth=False, input_size=64).eval()
    assert model.depth_head is None
    assert not any(k.startswith("depth_head") for k in model.state_dict())
    with torch.no_grad():
        _check_shapes(model(torch.randn(2, 1, 64, 64)), 2, 64, 19, False)


def test_bad_inputs_are_refused() -> None:
    model = a2j_resnet18(num_joints=3, input_size=32).eval()
    with pytest.raises(ValueError, match="multiple of 16"):
        model(torch.randn(1, 1, 40, 32))
    with pytest.raises(ValueError, match=r"\(B, 1, H, W\)"):
        model(torch.randn(1, 3, 32, 32))
    with pytest.raises(ValueError, match="multiple of 16"):
        a2j_resnet18(num_joints=3, input_size=100)


def test_anchors_are_a_non_persistent_buffer_following_the_module() -> None:
    model = a2j_resnet18(num_joints=3, input_size=32)
    assert "anchors" in dict(model.named_buffers()) and "anchors" not in model.state_dict()
    assert torch.equal(model.anchors, anchor_grid(32, 32))
    assert model.double().anchors.dtype == torch.float64


# ----------------------------------------------------------------------------- ablations
def test_no_anchor_proposal_branch_uses_uniform_weights() -> None:
    model = a2j_resnet18(num_joints=2, input_size=32, anchor_proposal=False).eval()
    assert model.proposal_head is None
    with torch.no_grad():
        out = model(torch.randn(1, 1, 32, 32))
    assert torch.equal(out.anchor_logits, torch.zeros(1, 64, 2))
    mean_uv = (model.anchors.double()[None, :, None] + out.offsets.double()).mean(1)
    torch.testing.assert_close(out.joints[..., :2].double(), mean_uv, rtol=1e-6, atol=1e-5)
    torch.testing.assert_close(out.joints[..., 2].double(), out.depths.double().mean(1), rtol=1e-6, atol=1e-5)


def test_shared_regression_branch() -> None:
    model = a2j_resnet18(num_joints=2, input_size=32, shared_regression=True).eval()
    assert model.depth_head is None and model.offset_head.output.out_channels == 16 * 2 * 3
    with torch.no_grad():
        _check_shapes(model(torch.randn(1, 1, 32, 32)), 1, 32, 2, True)


# ----------------------------------------------------------------------------- training behaviour
@pytest.mark.parametrize("switches", [{}, {"shared_regression": True}])
def test_every_parameter_receives_a_gradient(switches: dict) -> None:
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=3, input_size=32, **switches).train()
    out = model(torch.randn(2, 1, 32, 32))
    target = torch.rand(2, 3, 3) * 32
    A2JLoss()(out, target, model.anchors)["total"].backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        # A conv bias followed by training-mode BatchNorm is cancelled by the mean subtraction:
        # its gradient is zero up to rounding (kept for the authors' checkpoints).
        if not (name.endswith(".bias") and ".conv" in name and "head" in name):
            assert p.grad.abs().sum() > 0, name


def test_cpu_determinism() -> None:
    torch.manual_seed(123)
    m1 = a2j_resnet18(num_joints=4, input_size=32).eval()
    torch.manual_seed(123)
    m2 = a2j_resnet18(num_joints=4, input_size=32).eval()
    for (n, a), (_, b) in zip(m1.state_dict().items(), m2.state_dict().items(), strict=True):
        assert torch.equal(a, b), n
    x = torch.randn(2, 1, 32, 32)
    with torch.no_grad():
        o1, o2, o3 = m1(x), m1(x), m2(x)
    for t1, t2, t3 in zip(o1, o2, o3, strict=True):
        if t1 is None:  # no presence head
            assert t2 is None and t3 is None
            continue
        assert torch.equal(t1, t2) and torch.equal(t1, t3)


def test_autocast_keeps_aggregation_in_float32() -> None:
    model = a2j_resnet18(num_joints=3, input_size=32).eval()
    x = torch.randn(1, 1, 32, 32)
    with torch.no_grad():
        ref = model(x)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(x)
    assert all(t.dtype == torch.float32 for t in out if t is not None)
    torch.testing.assert_close(out.joints, ref.joints, rtol=0, atol=1.0)  # bf16 convs, fp32 sums


@pytest.mark.filterwarnings("ignore:`torch.jit.trace.* is deprecated:FutureWarning")
def test_jit_trace_matches_eager() -> None:
    model = a2j_resnet18(num_joints=3, input_size=32).eval()
    x = torch.randn(2, 1, 32, 32)
    with torch.no_grad(), pytest.warns(torch.jit.TracerWarning):  # shape checks are frozen: expected
        traced = torch.jit.trace(model, x)
        eager = model(x)
        got = traced(torch.clone(x))
    for t_eager, t_traced in zip(eager, got, strict=True):
        torch.testing.assert_close(t_traced, t_eager, rtol=0, atol=0)


@pytest.mark.slow
def test_onnx_export_matches_eager(tmp_path) -> None:
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    model = a2j_resnet18(num_joints=3, input_size=32).eval()
    x = torch.randn(1, 1, 32, 32)
    torch.onnx.export(model, (x,), tmp_path / "a2j.onnx", dynamo=True)
    got = ort.InferenceSession(str(tmp_path / "a2j.onnx")).run(None, {"x": x.numpy()})
    with torch.no_grad():
        eager = model(x)
    for t_eager, t_onnx in zip(eager, got, strict=True):
        torch.testing.assert_close(torch.from_numpy(t_onnx), t_eager, rtol=1e-4, atol=1e-4)


# ----------------------------------------------------------------------------- ImageNet weights
def test_imagenet_weights_offline_error_says_where_to_put_the_file(offline_torch_hub) -> None:
    target = offline_torch_hub / "resnet18-f37072fd.pth"
    with pytest.raises(RuntimeError, match="resnet18-f37072fd.pth") as err:
        a2j_resnet18(num_joints=3, backbone_weights="imagenet")
    assert str(target) in str(err.value) and "backbone_weights=None" in str(err.value)


def test_imagenet_weights_load_from_the_cache(offline_torch_hub) -> None:
    torch.manual_seed(5)
    state = torchvision.models.resnet18().state_dict()  # stands in for the ImageNet file
    offline_torch_hub.mkdir(parents=True)
    torch.save(state, offline_torch_hub / "resnet18-f37072fd.pth")
    weights = torchvision.models.ResNet18_Weights.IMAGENET1K_V1
    for spec in ("imagenet", weights):
        model = a2j_resnet18(num_joints=3, backbone_weights=spec)
        assert torch.equal(model.backbone.conv1.weight, state["conv1.weight"])
        assert torch.equal(model.backbone.layer4[1].conv2.weight, state["layer4.1.conv2.weight"])
    with pytest.raises(ValueError, match="not resnet18 weights"):
        a2j_resnet18(num_joints=3, backbone_weights=torchvision.models.ResNet50_Weights.IMAGENET1K_V1)
    with pytest.raises(ValueError, match="unknown backbone_weights"):
        a2j_resnet18(num_joints=3, backbone_weights="imagenet22k")



def test_fetch_imagenet_checks_the_cached_file_by_loading_it(offline_torch_hub) -> None:
    from a2j.models.backbone import fetch_imagenet

    offline_torch_hub.mkdir(parents=True)
    cached = offline_torch_hub / "resnet18-f37072fd.pth"
    cached.write_bytes(b"<html>404 Not Found</html>")  # what a failed download through a proxy leaves
    with pytest.raises(RuntimeError, match="could not load the ImageNet weights resnet18-f37072fd.pth"):
        fetch_imagenet("resnet18")
    torch.save(torchvision.models.resnet18().state_dict(), cached)
    fetch_imagenet("resnet18")  # a loadable file: nothing downloaded, nothing raised
    with pytest.raises(ValueError, match="unknown backbone 'resnet19'"):
        fetch_imagenet("resnet19")

def test_builders_are_keyword_only_and_return_a2j() -> None:
    with pytest.raises(TypeError):
        a2j_resnet18(3)  # type: ignore[misc]
    model = a2j_resnet18(num_joints=3, input_size=32)
    assert isinstance(model, A2J)
    assert model.config.to_dict() == {"backbone": "resnet18", "num_joints": 3, "depth": True, "input_size": 32,
                                      "anchor_proposal": True, "shared_regression": False, "head_channels": 256,
                                      "presence": False, "pretrained": False}
    # The config rebuilds the same network: same tensors, same shapes.
    rebuilt = A2J(model.config)
    assert {k: v.shape for k, v in rebuilt.state_dict().items()} == {k: v.shape for k, v in model.state_dict().items()}


def test_config_refuses_bad_fields_by_name() -> None:
    from a2j.models import A2JConfig

    for field, value in [("input_size", 100000), ("input_size", 100), ("num_joints", -1), ("backbone", "vgg"),
                         ("depth", "yes"), ("head_channels", 0), ("head_channels", True)]:
        with pytest.raises(ValueError, match=field):
            A2JConfig(**{field: value})
    with pytest.raises(ValueError, match="unknown model field"):
        A2JConfig.from_dict({"backbone": "resnet18", "heads": 3})


def test_head_channels_sets_the_width_of_every_head_and_survives_a_checkpoint(tmp_path) -> None:
    from a2j.checkpoint import load_checkpoint, metadata_for, save_checkpoint

    model = a2j_resnet18(num_joints=14, input_size=32, head_channels=48)
    # layer3 has 256 channels (proposal head), layer4 512 (offset and depth heads); 16 anchors per cell.
    for head, c_in, values in [(model.offset_head, 512, 2), (model.depth_head, 512, 1), (model.proposal_head, 256, 1)]:
        assert head.conv1.weight.shape == (48, c_in, 3, 3)
        for i in (2, 3, 4):
            assert getattr(head, f"conv{i}").weight.shape == (48, 48, 3, 3)
            assert getattr(head, f"bn{i}").weight.shape == (48,)
        assert head.output.weight.shape == (16 * 14 * values, 48, 3, 3)
    path = tmp_path / "narrow.safetensors"
    save_checkpoint(path, model, metadata_for("nyu", "resnet18", input_size=32))
    loaded, meta = load_checkpoint(path)
    assert meta["model"]["head_channels"] == 48
    assert loaded.offset_head.conv2.weight.shape == (48, 48, 3, 3)
    x = torch.randn(1, 1, 32, 32)
    model.eval()
    with torch.no_grad():
        assert torch.equal(loaded(x).joints, model(x).joints)
