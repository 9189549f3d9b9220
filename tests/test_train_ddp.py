"""Distributed correctness on CPU: two DDP processes (gloo, launched by torchrun as on a cluster)
train a few steps; both ranks end with identical weights, equal (within float tolerance) to
one process trained on the combined batches.

Why this can hold exactly: DDP averages the gradients of the per-rank mean losses, which is
the gradient of the mean over the combined batch when the ranks' batches are equal in size —
provided no layer mixes samples. BatchNorm in training mode does (batch statistics differ per
rank) and PyTorch's SyncBatchNorm has no CPU kernel, so the test trains with
``model.freeze_bn=true`` (BatchNorm on its running statistics, affine weights still learned).
No shuffling and no augmentation, so that rank r's i-th frame of step s is frame 2(sB+i)+r
and the single process's step-s batch of 2B frames holds exactly the frames of both ranks.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
import torch

from _train_data import tiny_overrides, write_hand_dataset

LAUNCH = textwrap.dedent("""
    import sys
    import torch
    from lightning.pytorch.callbacks import Callback
    from a2j.training.loading import load_config
    from a2j.training.run import train

    out = sys.argv[1]

    class Dump(Callback):
        def _dump(self, trainer, pl_module, tag):
            state = {k: v.detach().cpu().clone() for k, v in pl_module.model.state_dict().items()}
            torch.save(state, f"{out}/{tag}_rank{trainer.global_rank}.pt")

        def on_train_start(self, trainer, pl_module):
            self._dump(trainer, pl_module, "start")

        def on_train_end(self, trainer, pl_module):
            self._dump(trainer, pl_module, "end")

    torch.set_num_threads(1)
    train(load_config("synth-hand", sys.argv[2:]), callbacks=(Dump(),), log=lambda *a: None)
""")


@pytest.mark.slow
def test_two_gloo_ranks_equal_one_process_on_the_combined_batch(tmp_path) -> None:
    root = write_hand_dataset(tmp_path / "data", n=16)
    script = tmp_path / "launch.py"
    script.write_text(LAUNCH)
    common = {"data.val_fraction": 0, "data.shuffle": "false", "augment.enabled": "false",
              "model.freeze_bn": "true", "optim.epochs": 1, "data.input_size": 64, "trainer.export": "false",
              "trainer.checkpoint_every_n_steps": 0}
    env = {**os.environ, "OMP_NUM_THREADS": "1", "TMPDIR": str(tmp_path)}  # torchrun leaves its log folders there

    ddp_out, one_out = tmp_path / "ddp", tmp_path / "one"
    ddp_out.mkdir()
    one_out.mkdir()
    ddp = tiny_overrides(root, tmp_path / "run_ddp", **common, **{
        "data.batch_size": 4, "trainer.devices": 2, "trainer.strategy": "ddp"})
    one = tiny_overrides(root, tmp_path / "run_one", **common, **{"data.batch_size": 8})
    launcher = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    r = subprocess.run([*launcher, str(script), str(ddp_out), *ddp], env=env, capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0, r.stderr[-4000:]
    r = subprocess.run([sys.executable, str(script), str(one_out), *one], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-4000:]

    rank0, rank1 = (torch.load(ddp_out / f"end_rank{i}.pt", weights_only=True) for i in (0, 1))
    single = torch.load(one_out / "end_rank0.pt", weights_only=True)
    start = torch.load(one_out / "start_rank0.pt", weights_only=True)
    assert torch.load(ddp_out / "start_rank0.pt", weights_only=True).keys() == start.keys()
    for key in single:
        assert torch.equal(rank0[key], rank1[key]), f"ranks differ in {key}"
    # Adam's first steps are nearly sign(gradient) * lr, so a weight whose gradient is ~0 may step
    # either way on float rounding: compare the whole weight vector, not the worst entry.
    keys = [k for k in single if single[k].is_floating_point()]
    moved = torch.cat([(single[k] - start[k]).flatten().double() for k in keys]).norm()
    gap = torch.cat([(rank0[k] - single[k]).flatten().double() for k in keys]).norm()
    assert moved > 1e-2  # two Adam steps of lr 1e-3 moved the weights ...
    assert gap < 1e-3 * moved, (float(gap), float(moved))  # ... and DDP moved them the same way
