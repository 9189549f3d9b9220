"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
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


@pytest.fixture(scope="module")
def body_oracle(tmp_path_factory):
    """A Predictor of a random ITOP side-view R-18 at 64² whose network is an oracle: each crop gets the
    labels of the person (``state["truths"]``: (joints (K, 3), box (4,)) per person) whose box holds the
    crop's centre, encoded by the codec in the crop's coordinates; the first person's where none does."""
    import torch

    from a2j import Predictor
    from a2j.checkpoint import metadata_for, save_checkpoint
    from a2j.data.specs import get_spec
    from a2j.models import a2j_resnet18

    ITOP = get_spec("itop-side")
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path_factory.mktemp("oracle") / "itop.safetensors",
                           a2j_resnet18(num_joints=ITOP.num_joints, input_size=64),
                           metadata_for(ITOP, "resnet18", input_size=64))
    predictor = Predictor(ckpt, device="cpu")
    state: dict = {"truths": []}

    def answer(crop):
        u, v = (crop.x0 + crop.x1) / 2, (crop.y0 + crop.y1) / 2
        holds = [j for j, b in state["truths"] if b[0] <= u < b[2] and b[1] <= v < b[3]]
        return (holds[0] if holds else state["truths"][0][0]), np.nan

    install_oracle(predictor, state, answer)
    return predictor, state


def install_oracle(predictor, state: dict, answer) -> None:
    """Make ``predictor``'s network an oracle: every crop it prepares is remembered (``state["crops"]``),
    and the network answers each with ``answer(crop) -> (joints_uvd (K, 3) image px + depth, presence
    score)``, encoded by the codec in the crop's coordinates (uniform anchor weights, no spread)."""
    state["crops"] = []
    prepare = predictor.prepare

    def spy(depth, **kwargs):
        out = prepare(depth, **kwargs)
        state["crops"].append(out[1])
        return out

    def run(crops: np.ndarray):
        made, state["crops"] = state["crops"][-len(crops):], []
        rows, scores = [], []
        for crop in made:
            joints, score = answer(crop)
            rows.append(predictor.codec.encode(np.asarray(joints)[None], crop.to_array()[None])[0])
            scores.append(score)
        joints = np.stack(rows).astype(np.float32)
        k = joints.shape[1]
        return (joints, np.full((len(crops), len(predictor.anchors), k), 1.0 / len(predictor.anchors), np.float32),
                np.array(scores, np.float32), np.zeros((len(crops), k), np.float32))

    predictor.prepare, predictor._run = spy, run
