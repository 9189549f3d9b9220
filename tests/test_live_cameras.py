"""`a2j live --source k4a` (Azure Kinect / Orbbec Femto through pyk4a) with a fake pyk4a module:
the device's own intrinsics and millimetres reach the predictor; a missing package and a missing
device each give one line naming what is missing; and `--rerun FILE` records the live frames."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.inference.live import k4a_source
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")
K = np.array([[504.2, 0.0, 321.5], [0.0, 504.9, 329.1], [0.0, 0.0, 1.0]])


def _fake_pyk4a(depth_mm: np.ndarray | None, fail_start: bool = False) -> types.ModuleType:
    mod = types.ModuleType("pyk4a")
    mod.ColorResolution = types.SimpleNamespace(OFF="off")
    mod.DepthMode = types.SimpleNamespace(NFOV_UNBINNED="nfov", NFOV_2X2BINNED="nfov2", WFOV_2X2BINNED="wfov2",
                                          WFOV_UNBINNED="wfov")
    mod.FPS = types.SimpleNamespace(FPS_5=5, FPS_15=15, FPS_30=30)
    mod.CalibrationType = types.SimpleNamespace(DEPTH="depth")
    mod.Config = lambda **kw: kw
    mod.started = []

    class Calibration:
        def get_camera_matrix(self, which):
            assert which == "depth"
            return K

    class PyK4A:
        def __init__(self, config, device_id=0):
            self.config, self.device_id = config, device_id
            self.calibration = Calibration()

        def start(self):
            if fail_start:
                raise RuntimeError("Failed to open device")
            mod.started.append(self.config)

        def stop(self):
            pass

        def get_capture(self):
            return types.SimpleNamespace(depth=depth_mm.copy())

    mod.PyK4A = PyK4A
    return mod


def test_missing_package_is_one_line(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "pyk4a", None)  # import pyk4a -> ImportError
    with pytest.raises(OSError) as info:
        next(k4a_source("mm"))
    assert "pip install 'a2j[k4a]'" in str(info.value) and "pyk4a" in str(info.value)
    assert len(str(info.value).splitlines()) == 1


def test_missing_device_is_one_line(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "pyk4a", _fake_pyk4a(None, fail_start=True))
    with pytest.raises(OSError) as info:
        next(k4a_source("mm", device=1))
    assert "no Azure Kinect / Orbbec Femto device 1" in str(info.value)
    assert len(str(info.value).splitlines()) == 1


def test_frames_carry_the_device_intrinsics_and_unit(monkeypatch) -> None:
    raw = np.full((576, 640), 1234, np.uint16)
    fake = _fake_pyk4a(raw)
    monkeypatch.setitem(sys.modules, "pyk4a", fake)
    name, depth, intr = next(k4a_source("m", depth_mode="WFOV_UNBINNED", fps=15))
    assert name == "k4a_000000" and depth.dtype == np.float32
    np.testing.assert_allclose(depth, 1.234)  # device mm -> a metre model's unit
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == (504.2, 504.9, 321.5, 329.1)
    assert fake.started[0]["depth_mode"] == "wfov" and fake.started[0]["camera_fps"] == 15
    with pytest.raises(ValueError, match="5, 15 or 30"):
        next(k4a_source("mm", fps=60))


def test_live_k4a_with_rerun_recording(tmp_path, monkeypatch, capsys) -> None:
    rerun_chunk = pytest.importorskip("rerun.chunk")
    spec = get_spec("hands2017")  # a y-down camera like the Kinect's
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, input_size=64)
    ckpt = save_checkpoint(tmp_path / "h.safetensors", model, metadata_for(spec, "resnet18", input_size=64))
    depth = synth_frame(preset("hands2017"), 0, "test", 0).depth
    monkeypatch.setitem(sys.modules, "pyk4a", _fake_pyk4a(np.round(depth).astype(np.uint16)))
    rrd = tmp_path / "live.rrd"
    assert main(["live", str(ckpt), "--source", "k4a", "--max-frames", "2", "--rerun", str(rrd),
                 "--device", "cpu"]) == 0
    assert "2 frames" in capsys.readouterr().out
    paths = {chunk.entity_path for chunk in rerun_chunk.RrdReader(str(rrd)).stream()}
    assert {"/world/camera", "/world/skeleton", "/world/points"} <= paths
