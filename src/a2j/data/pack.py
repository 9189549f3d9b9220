"""``a2j data pack``: a dataset read once, written as LitData chunks of what training can read.

Per frame the pack stores only the depth region a training recipe can ever sample (the crop box
of the frame's prior grown by the recipe's reach, ``a2j.data.reach``), raw in the dataset's unit
(uint16 for millimetre data, float16 for ITOP's metres, checked lossless), next to the labels,
the valid mask, the prior, the un-augmented crop and the frame name. Layout of ``OUT``::

    a2j-pack.json     what the pack holds and was made for (format, dataset spec, reach, split,
                      validation hold-out, frames, skipped frames); written last on completion
    train/            LitData dataset (index.json + chunk-*.bin): the training frames
    val/              the validation frames (data.val_fraction / data.val_seed of the recipe)

The validation frames are chosen at pack time with the same deterministic split as unpacked
training (``a2j.data.views.split_indices``), so a packed run trains and validates on
the same frames as an unpacked one; training refuses a pack made with another hold-out.

Frames are written in shards of ``shard_frames`` consecutive frames, each one
``litdata.optimize(mode="append")`` call; ``a2j-pack.json`` lists the finished shards and the chunk
files they left in each ``index.json``, so an interrupted pack re-run with the same arguments skips
them. A shard cut short is written again: its chunks are dropped from ``index.json`` first (also
when LitData had appended it before the kill), so no frame is packed twice.
Unreadable frames are named and left out.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from a2j.data.crop import crop_for
from a2j.data.priors import prior_for
from a2j.data.reach import Reach
from a2j.data.readers import open_dataset
from a2j.data.specs import DatasetSpec, spec_to_dict
from a2j.data.views import split_indices
from a2j.fileio import is_lock_file, lock_folder, write_json_atomic

__all__ = ["PACK_FORMAT", "META_FILE", "PackSummary", "pack_dataset", "pack_item", "depth_dtype_for"]

PACK_FORMAT = 1
META_FILE = "a2j-pack.json"
_DTYPES = ("uint16", "float16", "float32", "uint8")


def depth_dtype_for(spec: DatasetSpec) -> str:
    """The raw storage type of a dataset's depth: the spec's ``depth_storage`` (MSRA's float32 .bin),
    else 16-bit PNG millimetres -> uint16, ITOP's float16 metres -> float16, 8-bit levels -> uint8.
    Each frame is checked to convert losslessly."""
    return spec.depth_storage or {"mm": "uint16", "m": "float16", "uint8": "uint8"}[spec.depth_unit]


def pack_item(reader, index: int, reach: Reach, dtype: str) -> dict[str, Any]:
    """The record of frame ``index`` of ``reader`` (raises for an unusable frame)."""
    spec = reader.spec
    sample = reader[index]
    depth = sample.load_depth()
    if depth.ndim != 2:
        raise ValueError(f"depth frame has shape {depth.shape}, expected (H, W)")
    H, W = depth.shape
    prior = prior_for(sample, depth)
    # The a2j crop box (never clipped) contains the authors' clipped one: one region serves both modes.
    crop = crop_for(spec, prior, (W, H), intrinsics=sample.intrinsics, mode="a2j")
    x0, y0, x1, y1 = reach.region(crop, (W, H))
    region = depth[y0:y1, x0:x1]
    stored = region.astype(dtype)
    if not np.array_equal(stored.astype(np.float32), region, equal_nan=True):
        raise ValueError(f"depth is not exactly representable as {dtype}; re-pack with --depth-dtype float32")
    K, C = spec.num_joints, 2 if spec.is_2d else 3
    if sample.joints_uvd is None:
        joints = np.full((K, C), np.nan)
    else:
        joints = np.asarray(sample.joints_uvd, dtype=np.float64)[:, :C]
    return {
        "index": int(index),
        "name": str(sample.name),
        "depth": np.ascontiguousarray(stored),
        "region": np.array([x0, y0, x1, y1], np.int32),
        "frame_size": np.array([W, H], np.int32),
        "joints_uvd": np.ascontiguousarray(joints),
        "valid": np.isfinite(joints).all(axis=1),
        "prior": np.asarray(prior, np.float64),
        "crop": crop.to_array(),
    }


class _ShardWriter:
    """The ``fn`` of ``litdata.optimize``: frame index -> record, or None (frame named in a side file)."""

    def __init__(self, open_reader: Callable[[], Any], reach: Reach, dtype: str, skipped_file: Path) -> None:
        self.open_reader = open_reader
        self.reach = reach
        self.dtype = dtype
        self.skipped_file = skipped_file
        self._reader = None

    def __call__(self, index: int) -> dict[str, Any] | None:
        if self._reader is None:
            self._reader = self.open_reader()
        try:
            return pack_item(self._reader, index, self.reach, self.dtype)
        except (OSError, ValueError, KeyError) as err:  # unreadable / corrupt / unusable frame
            try:
                name = self._reader.names[index]
            except Exception:  # noqa: BLE001 - the name is only for the message
                name = f"frame {index}"
            line = json.dumps({"index": int(index), "name": str(name), "error": f"{type(err).__name__}: {err}"})
            with open(self.skipped_file, "a") as f:  # one short line per write: O_APPEND keeps lines whole
                f.write(line + "\n")
            return None


@dataclass
class PackSummary:
    out: Path
    frames: dict[str, int] = field(default_factory=dict)     # written frames per half (train/val)
    skipped: list[dict[str, Any]] = field(default_factory=list)  # {"index", "name", "error"}
    shards_done: int = 0
    shards_skipped: int = 0                                  # finished by an earlier run
    seconds: float = 0.0
    bytes: int = 0

    def line(self) -> str:
        total = sum(self.frames.values())
        parts = ", ".join(f"{k} {v}" for k, v in self.frames.items())
        resumed = f", {self.shards_skipped} shard(s) from an earlier run" if self.shards_skipped else ""
        return (f"packed {total} frames ({parts}) into {self.out} ({self.bytes / 1e6:.1f} MB) in "
                f"{self.seconds:.1f} s{resumed}; {len(self.skipped)} frame(s) skipped")


def _folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def pack_dataset(
    dataset: str,
    root: str | Path,
    split: str,
    out: str | Path,
    *,
    reach: Reach,
    val_fraction: float = 0.0,
    val_seed: int = 0,
    reader_options: dict[str, Any] | None = None,
    recipe: str = "",
    depth_dtype: str = "auto",
    shard_frames: int = 1000,
    chunk_bytes: str = "64MB",
    compression: str | None = None,
    num_workers: int = 1,
    progress: bool = True,
    log: Callable[[str], None] = print,
    check_reader: Callable[[Any], None] | None = None,
) -> PackSummary:
    """Pack split ``split`` of ``dataset`` at ``root`` into the local folder ``out`` (see module doc).

    ``check_reader(reader)`` runs on the opened reader before anything is written (the CLI refuses
    there a split without the centre/box file its recipe needs, as training does).

    Re-running with the same arguments resumes an interrupted pack; other arguments on an
    existing pack are a ValueError (choose another ``out`` or delete it).
    """
    import litdata

    t0 = time.perf_counter()
    out = Path(out)
    if "://" in str(out):
        raise ValueError(f"--out {out}: pack to a local folder, then copy it to object storage "
                         "(aws s3 sync / gcloud storage rsync); training streams it from there")
    with lock_folder(out, "data pack"):
        options = dict(reader_options or {})
        reader = open_dataset(dataset, root, split=split, **options)
        if len(reader) == 0:
            raise ValueError(f"{root}: the {split!r} split of {dataset} has no frames")
        if check_reader is not None:
            check_reader(reader)
        spec = reader.spec
        dtype = depth_dtype_for(spec) if depth_dtype == "auto" else depth_dtype
        if dtype not in _DTYPES:
            raise ValueError(f"--depth-dtype {depth_dtype!r}: expected auto or one of {', '.join(_DTYPES)}")
        if shard_frames < 1:
            raise ValueError(f"shard_frames must be >= 1, got {shard_frames}")
        train_idx, val_idx = split_indices(len(reader), val_fraction, val_seed)
        # as in training: frames without a hand (person) have no pose to learn
        present = np.asarray(getattr(reader, "present", np.ones(len(reader), dtype=bool)), dtype=bool)
        train_idx, val_idx = train_idx[present[train_idx]], val_idx[present[val_idx]]
        settings = {
            "format": PACK_FORMAT, "dataset": spec.name, "split": split, "root": str(Path(root).resolve()),
            "reader_options": {k: str(v) for k, v in options.items()}, "frames_in_split": len(reader),
            **({"empty_frames_left_out": int((~present).sum())} if not present.all() else {}),
            "val_fraction": float(val_fraction), "val_seed": int(val_seed), "reach": reach.to_dict(),
            "recipe": recipe, "depth_dtype": dtype, "shard_frames": int(shard_frames),
            "compression": compression, "spec": spec_to_dict(spec),
        }
        meta_path = out / META_FILE
        meta: dict[str, Any] = {"status": "packing", **settings, "shards_done": [], "skipped": []}
        if meta_path.is_file():
            old = json.loads(meta_path.read_text())
            changed = [k for k in settings
                       if json.dumps(old.get(k), sort_keys=True) != json.dumps(settings[k], sort_keys=True)]
            if changed:
                raise ValueError(f"{meta_path}: this folder holds a pack made with other settings "
                                 f"({', '.join(changed)}); choose another --out or delete it")
            meta = old
        elif out.exists() and any(not is_lock_file(p.name) for p in out.iterdir()):
            raise ValueError(f"--out {out}: folder exists and is not an a2j pack; choose a new or empty folder")
        out.mkdir(parents=True, exist_ok=True)
        work = out / ".a2j-pack"
        work.mkdir(exist_ok=True)
        write_json_atomic(meta_path, meta)

        halves = [("train", train_idx), ("val", val_idx)]
        # A kill after LitData appended a shard to index.json but before a2j-pack.json recorded it would
        # leave that shard in twice once it is written again: index.json goes back to the recorded chunks.
        recorded = meta.setdefault("chunks", {})
        for half, _ in halves:
            _reconcile(out / half, recorded.get(half, []))
        shards = [(h, k, idx[k * shard_frames:(k + 1) * shard_frames])
                  for h, idx in halves for k in range(math.ceil(len(idx) / shard_frames))]
        done = set(meta["shards_done"])
        summary = PackSummary(out=out, shards_skipped=sum(f"{h}/{k}" in done for h, k, _ in shards))

        def open_reader():
            return open_dataset(dataset, root, split=split, **options)

        bar = None
        rate: float | None = None  # bytes per frame of the shards written so far
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(reader), unit="frame", desc=f"pack {spec.name} {split}", dynamic_ncols=True)
            bar.update(sum(len(i) for h, k, i in shards if f"{h}/{k}" in done))
        try:
            for half, k, indices in shards:
                key = f"{half}/{k}"
                if key in done:
                    continue
                skipped_file = work / f"skipped-{half}-{k:05d}.jsonl"
                skipped_file.write_text("")
                writer = _ShardWriter(open_reader, reach, dtype, skipped_file)
                _check_space(out, writer, indices, rate, compression)
                before = _folder_bytes(out)
                with _litdata_caches(work / "litdata-cache"):
                    _optimize_shard(litdata, writer, [int(i) for i in indices], out / half, chunk_bytes,
                                    compression, num_workers, skipped_file)
                meta["skipped"] += [json.loads(x) for x in skipped_file.read_text().splitlines() if x.strip()]
                meta["shards_done"].append(key)
                recorded[half] = _chunk_files(out / half)
                done.add(key)
                rate = max(rate or 0.0, (_folder_bytes(out) - before) / max(1, len(indices)))
                write_json_atomic(meta_path, meta)
                if bar is not None:
                    bar.update(len(indices))
        finally:
            if bar is not None:
                bar.close()

        counts = {}
        for half, _ in halves:
            index_file = out / half / "index.json"
            counts[half] = _count(index_file) if index_file.is_file() else 0
        meta.update(status="complete", frames=counts)
        write_json_atomic(meta_path, meta)
        summary.frames = counts
        summary.skipped = meta["skipped"]
        summary.shards_done = len(shards)
        summary.seconds = time.perf_counter() - t0
        summary.bytes = _folder_bytes(out)
        for s in summary.skipped:
            log(f"skipped {s['name']}: {s['error']}")
        return summary


def _check_space(out: Path, writer: _ShardWriter, indices: Any, rate: float | None, compression: str | None) -> None:
    """OSError ENOSPC naming ``out`` when the next shard will not fit on its disk.

    Checked before the shard, because LitData (0.2.76) does not stop on a full disk: its worker
    reports the error and then waits for ever on a helper process, and so does the pack. The size
    comes from the shards written so far, else from the largest of three of this shard's frames
    (a third of that when compressed)."""
    if rate is None:
        sizes = []
        reader = writer.open_reader()
        for i in {int(indices[0]), int(indices[len(indices) // 2]), int(indices[-1])}:
            try:
                item = pack_item(reader, i, writer.reach, writer.dtype)
            except (OSError, ValueError, KeyError):  # an unusable frame: the shard's writer names it
                continue
            sizes.append(sum(v.nbytes for v in item.values() if isinstance(v, np.ndarray)) + 512)
        rate = max(sizes, default=0) / (3 if compression else 1)
    need = int(rate * len(indices) * 1.25) + (1 << 20)  # a margin, and the index files
    free = shutil.disk_usage(out).free
    if free < need:
        raise OSError(errno.ENOSPC, f"No space left on device: the next shard needs about {need / 1e6:.1f} MB, "
                      f"{free / 1e6:.1f} MB are free (free space, then run the same command to continue)", str(out))


_CACHE_VARS = {"DATA_OPTIMIZER_CACHE_FOLDER": "chunks", "DATA_OPTIMIZER_DATA_CACHE_FOLDER": "data"}


@contextmanager
def _litdata_caches(folder: Path) -> Iterator[None]:
    """LitData's optimize caches chunks and data under the system temp folder (``/tmp/chunks``,
    ``/tmp/data``) unless these variables name others: here a folder inside the pack's work folder,
    removed afterwards; a folder the user named in them is kept as it is."""
    saved = {k: os.environ.get(k) for k in _CACHE_VARS}
    for key, sub in _CACHE_VARS.items():
        if saved[key] is None:
            os.environ[key] = str(folder / sub)  # inherited by LitData's forked workers
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
        shutil.rmtree(folder, ignore_errors=True)


def _chunk_files(folder: Path) -> list[str]:
    """The chunk files ``folder/index.json`` lists, in order (none without an index)."""
    index = folder / "index.json"
    return [str(c["filename"]) for c in json.loads(index.read_text())["chunks"]] if index.is_file() else []


def _reconcile(folder: Path, recorded: list[str]) -> None:
    """Bring ``folder``'s LitData index back to the chunks of the shards ``a2j-pack.json`` records as done:
    chunks appended by a shard whose end was not recorded are dropped from the index and deleted."""
    index = folder / "index.json"
    if not index.is_file():
        return
    data = json.loads(index.read_text())
    names = [str(c["filename"]) for c in data["chunks"]]
    if names == recorded:
        return
    if names[:len(recorded)] != recorded:
        raise ValueError(f"{index}: lists other chunks than {META_FILE} records for this pack; delete the folder "
                         "and pack again")
    for name in names[len(recorded):]:
        (folder / name).unlink(missing_ok=True)
    if recorded:
        data["chunks"] = data["chunks"][:len(recorded)]
        write_json_atomic(index, data)
    else:
        index.unlink()


def _count(index_file: Path) -> int:
    return sum(int(c["chunk_size"]) for c in json.loads(index_file.read_text())["chunks"])


def _optimize_shard(litdata, writer: _ShardWriter, indices: list[int], out: Path, chunk_bytes: str,
                    compression: str | None, num_workers: int, skipped_file: Path) -> None:
    """One shard appended to the LitData dataset ``out``."""
    kwargs: dict[str, Any] = {}
    if compression:
        # Per-record zstd: training reads records in shuffled order, one at a time; LitData's
        # default frames of 256 records would be decompressed whole for every record read.
        kwargs["compression"], kwargs["compression_level"] = compression, "sample"
    try:
        litdata.optimize(writer, indices, str(out), chunk_bytes=chunk_bytes, num_workers=max(1, num_workers),
                         mode="append", reorder_files=False, keep_data_ordered=True, verbose=False,
                         start_method="fork" if os.name == "posix" else None, **kwargs)
    except (RuntimeError, ValueError) as err:
        # LitData cannot write a shard whose every frame was skipped (no item to infer the
        # format from); that is not an error of the pack.
        skipped = sum(1 for x in skipped_file.read_text().splitlines() if x.strip())
        if skipped < len(indices):
            raise
        del err
