"""`a2j data pack` and training from the pack: items equal the unpacked pipeline's bit for bit
(NYU and ITOP layouts written by the synthetic writers), the recipe's reach is enforced, an
interrupted pack resumes without redoing finished shards, unreadable frames are named and skipped."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("litdata")

from a2j.data.augment import AugmentConfig  # noqa: E402
from a2j.data.dataset import A2JDataset  # noqa: E402
from a2j.data.pack import pack_dataset  # noqa: E402
from a2j.data.packed import PackedDataset, check_reach, read_pack_meta  # noqa: E402
from a2j.data.reach import Reach, reach_for  # noqa: E402
from a2j.data.readers import open_dataset  # noqa: E402
from a2j.data.synth import write_dataset  # noqa: E402

# Each recipe with the crop mode it is used in: the paper's (full-frame warp, rotation +-180,
# zoom-out 2, noise, here with erasing), the authors' NYU one (warp on the resized crop) and the
# authors' ITOP one in a2j mode (jitter 15 px, rotation 45, zoom-out 1.25).
RECIPES = [
    ("a2j", AugmentConfig.paper_hand().with_(erase_prob=0.5)),
    ("authors", AugmentConfig.authors_nyu()),
    ("a2j", AugmentConfig.authors_itop("side")),
]


@pytest.fixture(scope="module")
def synth_roots(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("synth")
    roots = {}
    for name in ("nyu", "itop-side"):
        write_dataset(name, base / name, 10, split="train", progress=False)
        roots[name] = base / name
    return roots


def _items_equal(a: dict, b: dict) -> list[str]:
    return [k for k in a if not (torch.equal(a[k], b[k]) if torch.is_tensor(a[k]) else a[k] == b[k])]


def _compare(name: str, root: Path, out: Path, mode: str, aug: AugmentConfig, packed_reach: Reach) -> list:
    pack_dataset(name, root, "train", out, reach=packed_reach, shard_frames=4, progress=False)
    reader = open_dataset(name, root, "train")
    unpacked = A2JDataset(reader, train=True, augment=aug, mode=mode, prior="sample", seed=7)
    packed = PackedDataset(str(out / "train"), spec=reader.spec, frames_in_split=len(reader), train=True,
                           augment=aug, mode=mode, seed=7, shuffle=True)
    diffs, seen = [], []
    for item in packed:
        unpacked.set_epoch(packed.current_epoch)
        ref = unpacked[item["index"]]
        seen.append(item["index"])
        diffs += [(item["index"], k) for k in _items_equal(ref, item)]
    assert sorted(seen) == list(range(len(reader)))  # every frame once, shuffled by LitData
    return diffs


@pytest.mark.parametrize("name", ["nyu", "itop-side"])
@pytest.mark.parametrize("recipe", range(len(RECIPES)))
def test_packed_item_equals_unpacked_item_bit_for_bit(synth_roots, tmp_path, name, recipe) -> None:
    mode, aug = RECIPES[recipe]
    assert _compare(name, synth_roots[name], tmp_path / "pack", mode, aug, reach_for(aug, mode)) == []


def test_a_region_smaller_than_the_reach_changes_items(synth_roots, tmp_path) -> None:
    # The control of the test above: packing for no augmentation, then augmenting, reads pixels
    # the pack left out, and the comparison sees it.
    mode, aug = RECIPES[0]
    assert _compare("nyu", synth_roots["nyu"], tmp_path / "pack", mode, aug, Reach())


def test_pack_records_the_recipe_and_refuses_a_wider_one(synth_roots, tmp_path) -> None:
    out = tmp_path / "pack"
    authors = AugmentConfig.authors_nyu()
    pack_dataset("nyu", synth_roots["nyu"], "train", out, reach=reach_for(authors, "authors"), val_fraction=0.2,
                 progress=False)
    meta = read_pack_meta(str(out))
    assert meta["reach"] == {"jitter": 5.0, "zoom_out": 1.0, "rotation": 0.0, "mode": "authors"}
    assert meta["frames"] == {"train": 8, "val": 2} and meta["depth_dtype"] == "uint16"
    spec = open_dataset("nyu", synth_roots["nyu"], "train").spec
    check_reach(str(out), meta, reach_for(authors, "authors"), spec)  # the recipe it was made for
    check_reach(str(out), meta, reach_for(authors.with_(jitter=3.0), "authors"), spec)  # narrower
    with pytest.raises(ValueError, match=r"augment\.jitter 6 px > 5 px.*re-pack") as err:
        check_reach(str(out), meta, reach_for(authors.with_(jitter=6.0), "authors"), spec)
    assert str(out) in str(err.value)
    with pytest.raises(ValueError, match=r"rotation/zoom-out margin.*re-pack"):
        check_reach(str(out), meta, reach_for(authors, "a2j"), spec)  # full-frame warp: rotation reaches out


def test_interrupted_pack_resumes_without_redoing_finished_shards(synth_roots, tmp_path, monkeypatch) -> None:
    import a2j.data.pack as pack

    root, reach = synth_roots["nyu"], reach_for(*RECIPES[1][::-1])
    whole = tmp_path / "whole"
    pack_dataset("nyu", root, "train", whole, reach=reach, shard_frames=3, progress=False)

    out = tmp_path / "cut"
    real = pack._optimize_shard
    calls = []

    def dies_on_third_shard(litdata, writer, indices, *args):
        calls.append(indices)
        if len(calls) == 3:
            raise KeyboardInterrupt  # as Ctrl-C in the middle of the third shard
        return real(litdata, writer, indices, *args)

    monkeypatch.setattr(pack, "_optimize_shard", dies_on_third_shard)
    with pytest.raises(KeyboardInterrupt):
        pack_dataset("nyu", root, "train", out, reach=reach, shard_frames=3, progress=False)
    assert json.loads((out / "a2j-pack.json").read_text())["status"] == "packing"
    with pytest.raises(ValueError, match="incomplete"):
        read_pack_meta(str(out))
    calls.clear()
    summary = pack_dataset("nyu", root, "train", out, reach=reach, shard_frames=3, progress=False)
    assert calls == [[6, 7, 8], [9]]  # shards 0 and 1 were finished: not read again
    assert summary.shards_skipped == 2 and summary.frames == {"train": 10, "val": 0}
    with pytest.raises(ValueError, match="other settings"):
        pack_dataset("nyu", root, "train", out, reach=Reach(jitter=9), shard_frames=3, progress=False)

    from litdata import StreamingDataset

    a, b = StreamingDataset(str(whole / "train")), StreamingDataset(str(out / "train"))
    assert len(a) == len(b) == 10
    for i in range(10):
        ra, rb = a[i], b[i]
        assert ra["index"] == rb["index"] == i and ra["name"] == rb["name"]
        assert np.array_equal(ra["depth"], rb["depth"]) and np.array_equal(ra["region"], rb["region"])


def test_unreadable_frames_are_named_and_skipped(synth_roots, tmp_path) -> None:
    import shutil

    root = tmp_path / "nyu"
    shutil.copytree(synth_roots["nyu"], root)
    reader = open_dataset("nyu", root, "train")
    broken = [reader.path(2), reader.path(5)]
    broken[0].write_bytes(b"not a png")
    os.remove(broken[1])
    summary = pack_dataset("nyu", root, "train", tmp_path / "pack", reach=Reach(jitter=5), shard_frames=4,
                           progress=False, log=lambda s: None)
    assert [s["index"] for s in summary.skipped] == [2, 5]
    assert [s["name"] for s in summary.skipped] == [reader.names[2], reader.names[5]]
    assert summary.frames == {"train": 8, "val": 0}
    from litdata import StreamingDataset

    ds = StreamingDataset(str(tmp_path / "pack" / "train"))
    assert sorted(ds[i]["index"] for i in range(len(ds))) == [0, 1, 3, 4, 6, 7, 8, 9]


def test_cli_pack_exit_status_and_summary(synth_roots, tmp_path, capsys) -> None:
    import shutil

    from a2j.cli import main

    root = tmp_path / "nyu"
    shutil.copytree(synth_roots["nyu"], root)
    reader = open_dataset("nyu", root, "train")
    reader.path(3).write_bytes(b"not a png")
    args = ["data", "pack", "--dataset", "nyu", "--data-root", str(root), "--config", "nyu",
            "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "some")]) == 0  # some frames skipped: a warning
    out, err = capsys.readouterr()
    assert "packed 9 frames" in out and reader.names[3] in err and "warning: 1 unreadable" in err
    meta = read_pack_meta(str(tmp_path / "some"))
    assert meta["recipe"] == "nyu" and meta["reach"]["mode"] == "authors"
    for i in range(len(reader)):
        reader.path(i).write_bytes(b"not a png")
    assert main([*args, "--out", str(tmp_path / "none")]) == 2  # nothing could be read


def test_cli_pack_needs_the_priors_training_needs(synth_roots, tmp_path, capsys) -> None:
    # Without the centre file, unpacked training refuses (crops would come from the labels); so
    # must the pack, naming the file, unless the recipe says data.label_priors=true.
    import shutil

    from a2j.cli import main

    root = tmp_path / "nyu"
    shutil.copytree(synth_roots["nyu"], root)
    (root / "nyu_center_train.mat").unlink()
    args = ["data", "pack", "--dataset", "nyu", "--data-root", str(root), "--config", "nyu", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "refused")]) == 2
    assert "nyu_center_train.mat" in capsys.readouterr().err
    assert not (tmp_path / "refused").exists()
    assert main([*args, "--out", str(tmp_path / "labels"), "data.label_priors=true"]) == 0
    assert json.loads((tmp_path / "labels" / "a2j-pack.json").read_text())["reader_options"]["label_priors"] == "True"


@pytest.mark.slow
def test_pack_killed_mid_shard_resumes_to_the_same_pack(synth_roots, tmp_path) -> None:
    import signal
    import subprocess
    import sys
    import time

    from litdata import StreamingDataset

    root = tmp_path / "nyu"
    write_dataset("nyu", root, 60, split="train", progress=False)
    args = [sys.executable, "-m", "a2j", "data", "pack", "--dataset", "nyu", "--data-root", str(root),
            "--config", "nyu", "--shard-frames", "10", "--no-progress", "data.val_fraction=0.1"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert subprocess.run([*args, "--out", str(whole)], capture_output=True, timeout=300).returncode == 0
    proc = subprocess.Popen([*args, "--out", str(cut)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    meta, deadline = cut / "a2j-pack.json", time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        if meta.is_file() and len(json.loads(meta.read_text())["shards_done"]) >= 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the pack finished before it was killed"
    assert json.loads(meta.read_text())["status"] == "packing"
    assert subprocess.run([*args, "--out", str(cut)], capture_output=True, timeout=300).returncode == 0
    for half in ("train", "val"):
        a, b = StreamingDataset(str(whole / half)), StreamingDataset(str(cut / half))
        ra = {a[i]["index"]: a[i] for i in range(len(a))}
        rb = [b[i] for i in range(len(b))]
        assert sorted(r["index"] for r in rb) == sorted(ra)  # every frame once, none twice
        for r in rb:
            assert r["name"] == ra[r["index"]]["name"] and np.array_equal(r["depth"], ra[r["index"]]["depth"])


def test_pack_metadata_is_read_from_object_storage_urls(synth_roots, tmp_path, monkeypatch) -> None:
    # The URL branch fetches a2j-pack.json with LitData's own storage client (faked here: no network).
    import shutil

    import litdata.streaming.fs_provider as fs

    pack_dataset("nyu", synth_roots["nyu"], "train", tmp_path / "bucket" / "pack", reach=Reach(jitter=5),
                 progress=False)
    asked = []

    class Fake:
        def download_file(self, remote: str, local: str) -> None:
            asked.append(remote)
            shutil.copy(tmp_path / "bucket" / remote.removeprefix("s3://bucket/"), local)

    monkeypatch.setattr(fs, "_get_fs_provider", lambda url, storage_options=None: Fake())
    meta = read_pack_meta("s3://bucket/pack/")
    assert asked == ["s3://bucket/pack/a2j-pack.json"] and meta["frames"]["train"] == 10
    with pytest.raises(FileNotFoundError, match="s3://bucket/other/a2j-pack.json"):
        read_pack_meta("s3://bucket/other")


def test_frame_buffer_holds_only_the_current_region(synth_roots, tmp_path) -> None:
    from a2j.data.packed import frame_from_region

    pack_dataset("nyu", synth_roots["nyu"], "train", tmp_path / "pack", reach=Reach(jitter=5), progress=False)
    reader = open_dataset("nyu", synth_roots["nyu"], "train")
    ds = PackedDataset(str(tmp_path / "pack" / "train"), spec=reader.spec, frames_in_split=len(reader), train=False)
    from litdata import StreamingDataset

    raw = StreamingDataset(str(tmp_path / "pack" / "train"))
    for i in range(3):
        record = raw[i]
        frame = ds._frame(record)
        expected = frame_from_region(record["depth"], record["region"], record["frame_size"])
        assert np.array_equal(frame, expected)  # earlier regions were cleared
        full = reader[record["index"]].load_depth()
        x0, y0, x1, y1 = record["region"]
        assert np.array_equal(frame[y0:y1, x0:x1], full[y0:y1, x0:x1]) and (frame != 0).sum() < (full != 0).sum()


def test_pack_leaves_nothing_in_the_system_temp_folder(synth_roots, tmp_path, monkeypatch) -> None:
    import tempfile

    # LitData's optimize keeps its chunk and data caches under the temp folder unless told otherwise
    system_tmp = tmp_path / "system-tmp"
    system_tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(system_tmp))
    for var in ("DATA_OPTIMIZER_CACHE_FOLDER", "DATA_OPTIMIZER_DATA_CACHE_FOLDER"):
        monkeypatch.delenv(var, raising=False)
    pack_dataset("nyu", synth_roots["nyu"], "train", tmp_path / "pack", reach=reach_for(RECIPES[0][1], "a2j"),
                 shard_frames=4, progress=False)
    assert read_pack_meta(str(tmp_path / "pack"))["status"] == "complete"
    assert sorted(p.name for p in system_tmp.iterdir()) == []
    assert not (tmp_path / "pack" / ".a2j-pack" / "litdata-cache").exists()  # its own cache is removed too
    assert all(os.environ.get(v) is None for v in ("DATA_OPTIMIZER_CACHE_FOLDER", "DATA_OPTIMIZER_DATA_CACHE_FOLDER"))


def test_a_kill_after_litdata_appended_a_shard_resumes_without_duplicates(synth_roots, tmp_path, monkeypatch) -> None:
    """The window the pack cannot close: LitData has appended the shard to index.json, a2j-pack.json does
    not record it yet. The resumed pack holds each frame once, in order."""
    import a2j.data.pack as pack

    root, reach = synth_roots["nyu"], reach_for(*RECIPES[1][::-1])
    out = tmp_path / "cut"
    real = pack._optimize_shard
    calls = []

    def killed_after_the_second_append(litdata, writer, indices, *args):
        calls.append(indices)
        real(litdata, writer, indices, *args)
        if len(calls) == 2:
            raise KeyboardInterrupt  # index.json has shard 1, the record does not

    monkeypatch.setattr(pack, "_optimize_shard", killed_after_the_second_append)
    with pytest.raises(KeyboardInterrupt):
        pack_dataset("nyu", root, "train", out, reach=reach, shard_frames=3, progress=False)
    monkeypatch.setattr(pack, "_optimize_shard", real)
    summary = pack_dataset("nyu", root, "train", out, reach=reach, shard_frames=3, progress=False)
    assert summary.frames == {"train": 10, "val": 0}

    from litdata import StreamingDataset

    ds = StreamingDataset(str(out / "train"))
    assert [ds[i]["index"] for i in range(len(ds))] == list(range(10))
