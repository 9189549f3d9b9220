"""`a2j train data.packed=...`: a run streamed from a pack (two loader workers), killed with
SIGKILL mid-epoch and resumed, ends with weights bit-identical to the same run uninterrupted (CPU,
same seed); two DDP ranks stream disjoint shares; a recipe wider than the pack is refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("litdata")

from safetensors.torch import load_file  # noqa: E402

from a2j.data.synth import write_dataset  # noqa: E402

OVERRIDES = {
    "data.input_size": 64, "data.batch_size": 4, "data.num_workers": 2, "data.val_fraction": 0.25,
    "optim.epochs": 2, "optim.decay_every": 1, "optim.decay_factor": 0.5, "trainer.accelerator": "cpu",
    "trainer.devices": 1, "trainer.progress_bar": "false", "trainer.tensorboard": "false",
    "trainer.log_every_n_steps": 1, "trainer.checkpoint_every_n_steps": 1,
}


def _cmd(pack, run_dir, *extra: str) -> list[str]:
    values = {**OVERRIDES, "data.packed": str(pack), "trainer.run_dir": str(run_dir)}
    return [sys.executable, "-m", "a2j", "train", "--config", "synth-hand", *(f"{k}={v}" for k, v in values.items()),
            *extra]


@pytest.mark.slow
def test_packed_run_killed_and_resumed_matches_uninterrupted(tmp_path) -> None:
    root = tmp_path / "nyu"
    write_dataset("nyu", root, 16, split="train", progress=False)
    pack = tmp_path / "pack"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    packed = subprocess.run([sys.executable, "-m", "a2j", "data", "pack", "--dataset", "nyu", "--data-root", str(root),
                             "--out", str(pack), "--config", "synth-hand", "data.val_fraction=0.25", "--no-progress"],
                            env=env, capture_output=True, text=True, timeout=120)
    assert packed.returncode == 0, packed.stderr[-2000:]

    whole = subprocess.run(_cmd(pack, tmp_path / "whole"), env=env, capture_output=True, text=True, timeout=300)
    assert whole.returncode == 0, whole.stderr[-3000:]

    run_dir = tmp_path / "cut"
    last = run_dir / "checkpoints" / "last.ckpt"
    proc = subprocess.Popen(_cmd(pack, run_dir), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not last.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate()
    assert proc.returncode == -signal.SIGKILL, f"the run ended before it was killed: {err[-2000:]}"
    import torch

    step0 = torch.load(last, map_location="cpu", weights_only=True)["global_step"]
    assert 1 <= step0 < 6  # 12 training frames, batch 4: 3 steps per epoch, 2 epochs: stopped mid-run
    resumed = subprocess.run(_cmd(pack, run_dir, "--resume"), env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-3000:]

    a, b = load_file(tmp_path / "whole" / "last.safetensors"), load_file(run_dir / "last.safetensors")
    assert a.keys() == b.keys()
    assert [k for k in a if not torch.equal(a[k], b[k])] == []


def test_training_refuses_a_pack_made_for_a_narrower_recipe(tmp_path) -> None:
    from a2j.data.pack import pack_dataset
    from a2j.data.reach import Reach
    from a2j.training.datamodule import A2JDataModule
    from a2j.training.loading import load_config

    root = tmp_path / "nyu"
    write_dataset("nyu", root, 6, split="train", progress=False)
    pack_dataset("nyu", root, "train", tmp_path / "pack", reach=Reach(jitter=1.0), val_fraction=0.25,
                 progress=False)
    over = [f"data.packed={tmp_path / 'pack'}", "data.val_fraction=0.25"]
    with pytest.raises(ValueError, match=r"augment\.jitter 3 px > 1 px.*re-pack"):
        A2JDataModule(load_config("synth-hand", over))
    with pytest.raises(ValueError, match=r"val_fraction"):
        A2JDataModule(load_config("synth-hand", [f"data.packed={tmp_path / 'pack'}", "augment.jitter=1",
                                                 "augment.rotation=0", "augment.scale=1,1"]))
    data = A2JDataModule(load_config("synth-hand", [*over, "augment.jitter=1", "augment.rotation=0",
                                                    "augment.scale=1,1"]))
    assert (len(data.train_indices), len(data.val_indices)) == (4, 2)


LAUNCH = """
import json, sys
import torch
from lightning.pytorch.callbacks import Callback
from a2j.training.loading import load_config
from a2j.training.run import train

out = sys.argv[1]

class Seen(Callback):
    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        with open(f"{out}/seen_rank{trainer.global_rank}.jsonl", "a") as f:
            f.write(json.dumps([trainer.current_epoch, batch["index"].tolist()]) + "\\n")

    def on_train_end(self, trainer, pl_module):
        torch.save({k: v.detach().clone() for k, v in pl_module.model.state_dict().items()},
                   f"{out}/end_rank{trainer.global_rank}.pt")

torch.set_num_threads(1)
train(load_config("synth-hand", sys.argv[2:]), callbacks=(Seen(),), log=lambda *a: None)
"""


@pytest.mark.slow
def test_two_gloo_ranks_stream_disjoint_shares_of_the_pack(tmp_path) -> None:
    import json

    import torch

    from a2j.data.pack import pack_dataset
    from a2j.data.reach import Reach

    root = tmp_path / "nyu"
    write_dataset("nyu", root, 20, split="train", progress=False)
    pack = tmp_path / "pack"
    pack_dataset("nyu", root, "train", pack, reach=Reach(jitter=3.0, zoom_out=1 / 0.9, rotation=30.0),
                 val_fraction=0.2, progress=False)
    script = tmp_path / "launch.py"
    script.write_text(LAUNCH)
    out = tmp_path / "out"
    out.mkdir()
    values = {**OVERRIDES, "data.packed": str(pack), "data.val_fraction": 0.2, "trainer.run_dir": str(tmp_path / "run"),
              "data.num_workers": 0,
              "trainer.devices": 2, "trainer.strategy": "ddp", "trainer.checkpoint_every_n_steps": 0,
              "data.batch_size": 2, "trainer.export": "false"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", str(script), str(out),
           *(f"{k}={v}" for k, v in values.items())]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "TMPDIR": str(tmp_path)}  # torchrun leaves its log folders there
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-4000:]
    seen = {rank: [json.loads(x) for x in (out / f"seen_rank{rank}.jsonl").read_text().splitlines()]
            for rank in (0, 1)}
    for epoch in (0, 1):
        a, b = ({i for e, idx in seen[rank] if e == epoch for i in idx} for rank in (0, 1))
        assert a and b and not a & b  # each rank its own share of the 16 training frames
        assert len(a) == len(b) == 8
    rank0, rank1 = (torch.load(out / f"end_rank{i}.pt", weights_only=True) for i in (0, 1))
    assert all(torch.equal(rank0[k], rank1[k]) for k in rank0)  # DDP kept the replicas equal
    assert (tmp_path / "run" / "checkpoints").is_dir()


@pytest.mark.parametrize("workers", [0, 2])
def test_a_corrupt_chunk_is_one_line_naming_it(tmp_path, workers) -> None:
    """An item header overwritten in place (same size: LitData's index still fits) stops training with
    one line naming the chunk file, exit 2, with or without loader workers."""
    import struct

    from a2j.data.pack import pack_dataset
    from a2j.data.reach import reach_for
    from a2j.training.datamodule import augment_config
    from a2j.training.loading import load_config

    root = tmp_path / "nyu"
    write_dataset("nyu", root, 8, split="train", progress=False)
    config = load_config("synth-hand", ["data.val_fraction=0.25"])
    pack = tmp_path / "pack"
    pack_dataset("nyu", root, "train", pack, reach=reach_for(augment_config(config), config.data.preprocessing),
                 val_fraction=0.25, progress=False)
    chunk = next((pack / "train").glob("chunk-*.bin"))
    data = bytearray(chunk.read_bytes())
    n = struct.unpack("<I", data[:4])[0]
    offsets = struct.unpack(f"<{n + 1}I", data[4:4 + 4 * (n + 1)])
    data[offsets[1]:offsets[1] + 16] = b"\xff" * 16
    chunk.write_bytes(bytes(data))
    done = subprocess.run(_cmd(pack, tmp_path / "run", f"data.num_workers={workers}", "optim.epochs=1"),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    lines = [ln for ln in done.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1 and chunk.name in lines[0] and "corrupt" in lines[0], done.stderr[-2000:]
