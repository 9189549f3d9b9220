"""Property-based test (Hypothesis) of the checkpoint loader: a truncated, random or mutated
checkpoint file is refused with ValueError / FileNotFoundError, or loads as a model; never
another exception. (The file-kind detection itself is being rewritten; this asserts only the
contract the command line relies on.)"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from a2j.checkpoint import load_checkpoint, metadata_for, save_checkpoint
from a2j.data.specs import get_spec
from a2j.models import A2J, a2j_resnet18
from test_fuzz_parsers import MUTATIONS, mutate  # the same mutations as the parser fuzzing

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def checkpoint_bytes(tmp_path_factory) -> bytes:
    spec = get_spec("icvl")
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, input_size=32)
    path = save_checkpoint(tmp_path_factory.mktemp("ckpt") / "m.safetensors", model,
                           metadata_for(spec, "resnet18", input_size=32))
    return Path(path).read_bytes()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutation=MUTATIONS, suffix=st.sampled_from([".safetensors", ".ckpt", ".pth"]))
def test_mutated_checkpoint_is_refused_or_loads(checkpoint_bytes, mutation, suffix):
    root = Path(tempfile.mkdtemp(prefix="a2j-fuzz-ckpt-"))
    try:
        path = root / f"m{suffix}"
        path.write_bytes(mutate(checkpoint_bytes, mutation))
        try:
            model, meta = load_checkpoint(path, dataset="icvl")
        except (ValueError, FileNotFoundError):
            return
        assert isinstance(model, A2J) and isinstance(meta, dict)
    finally:
        shutil.rmtree(root, ignore_errors=True)
