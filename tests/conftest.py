"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# The "still working" lines of a silent command (a2j.cli.heartbeat) depend on how loaded the machine
# is: off for the suite, so that outputs are the same on every run; tests/test_heartbeat.py turns them on.
os.environ["A2J_HEARTBEAT_S"] = "0"


def _reference_dir() -> Path:
    env = os.environ.get("A2J_REFERENCE")
    return Path(env) if env else REPO.parent / "shared" / "reference"


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """``../shared/reference`` (or $A2J_REFERENCE); skips the test cleanly when absent."""
    path = _reference_dir()
    if not path.is_dir():
        pytest.skip(f"reference files not found at {path}")
    return path


@pytest.fixture(scope="module")
def one_torch_thread():
    """Run a module's tests on one torch thread (the 2 CI cores are shared with data workers)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def offline_torch_hub(tmp_path, monkeypatch) -> Path:
    """An empty torch cache under tmp_path on a machine with no network; returns its checkpoints dir.

    Put a file there to stand in for torchvision's ImageNet weights.
    """
    import urllib.error

    import torch

    def no_network(url, dst, *args, **kwargs):
        raise urllib.error.URLError("network is unreachable (test)")

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setattr(torch.hub, "download_url_to_file", no_network)
    return tmp_path / "torch" / "hub" / "checkpoints"


def random_icvl_predictor(folder: Path):
    """A Predictor of a random ICVL R-18 at 64² saved in ``folder`` (the oracle tests replace its network)."""
    import torch

    from a2j import Predictor
    from a2j.checkpoint import metadata_for, save_checkpoint
    from a2j.data.specs import get_spec
    from a2j.models import a2j_resnet18

    torch.manual_seed(0)
    spec = get_spec("icvl")
    ckpt = save_checkpoint(folder / "icvl.safetensors", a2j_resnet18(num_joints=spec.num_joints, input_size=64),
                           metadata_for(spec, "resnet18", input_size=64))
    return Predictor(ckpt, device="cpu")
