"""Training from a pack (``a2j data pack``): LitData streaming, the same items as unpacked training.

A packed record holds a frame's depth region, its place in the frame, labels and prior.
``packed_sample`` turns it back into a ``Sample`` whose depth is the frame with the region at
its place and zeros elsewhere — pixels no crop of the recipe the pack was made for can reach —
so the unchanged ``A2JDataset`` crop and augmentation code makes the item: bit for bit the item
the unpacked pipeline makes from the original frame with the same draws.

``PackedDataset`` is a LitData ``StreamingDataset`` (a local folder or ``s3://`` / ``gs://`` URL):
LitData shuffles (per epoch, seeded), shards across DDP ranks and workers, and its
``StreamingDataLoader`` saves and restores the position inside an epoch; the augmentation of
frame i in epoch e is drawn from ``(seed, e, i)``, so a resumed run sees the same items.
``a2j.training.datamodule.PackedData`` checks a recipe against a pack and makes its loaders.
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
from collections.abc import Sequence
from typing import Any

import numpy as np
from litdata import StreamingDataLoader, StreamingDataset

from a2j.data.dataset import A2JDataset
from a2j.data.pack import META_FILE, PACK_FORMAT
from a2j.data.reach import Reach
from a2j.data.specs import DatasetSpec
from a2j.data.types import Sample

__all__ = ["read_pack_meta", "packed_sample", "PackedDataset", "ResumableLoader", "check_reach", "pack_url"]


def pack_url(url: str, name: str) -> str:
    """``name`` inside the pack at ``url`` (a folder or an object-store URL)."""
    return url.rstrip("/") + "/" + name


def read_pack_meta(url: str) -> dict[str, Any]:
    """``a2j-pack.json`` of a pack folder or URL (FileNotFoundError / ValueError when it is not a pack)."""
    if "://" not in url:
        path = os.path.join(os.path.expanduser(url), META_FILE)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"data.packed={url}: {path} not found (not a folder written by `a2j data pack`)")
        text = open(path).read()
    else:
        from litdata.streaming.fs_provider import _get_fs_provider  # the client LitData streams with

        with tempfile.TemporaryDirectory() as tmp:
            local = os.path.join(tmp, META_FILE)
            try:
                _get_fs_provider(url).download_file(pack_url(url, META_FILE), local)
            except Exception as err:  # noqa: BLE001 - any client error: say which file
                raise FileNotFoundError(f"data.packed={url}: cannot read {pack_url(url, META_FILE)}: {err}") from None
            text = open(local).read()
    meta = json.loads(text)
    if meta.get("format") != PACK_FORMAT:
        raise ValueError(f"data.packed={url}: {META_FILE} field 'format' is {meta.get('format')!r}, this a2j reads "
                         f"format {PACK_FORMAT}: re-pack with `a2j data pack`")
    if meta.get("status") != "complete":
        raise ValueError(f"data.packed={url}: the pack is incomplete ({META_FILE} field 'status' is "
                         f"{meta.get('status')!r}); re-run the same `a2j data pack` command to finish it")
    return meta


def frame_from_region(region_depth: np.ndarray, region: np.ndarray, frame_size: np.ndarray) -> np.ndarray:
    """(H, W) float32 frame: the stored region at its place, 0 (no measurement) elsewhere."""
    W, H = (int(v) for v in frame_size)
    x0, y0, x1, y1 = (int(v) for v in region)
    depth = np.zeros((H, W), np.float32)  # calloc: only the region's pages are touched
    depth[y0:y1, x0:x1] = region_depth
    return depth


def packed_sample(record: dict[str, Any], spec: DatasetSpec, depth: np.ndarray | None = None) -> Sample:
    """A packed record -> ``Sample`` (prior attached, depth loaded from the region; ``depth``: the
    frame already rebuilt, see ``frame_from_region``)."""
    if depth is None:
        depth = frame_from_region(record["depth"], record["region"], record["frame_size"])
    hand = spec.kind == "hand"
    prior = np.asarray(record["prior"], np.float64)
    joints = np.asarray(record["joints_uvd"], np.float64)
    return Sample(name=str(record["name"]), spec=spec, _loader=lambda: depth, joints_uvd=joints,
                  intrinsics=spec.intrinsics, center=prior if hand else None, box=None if hand else prior)


class _Slot(Sequence[Sample]):
    """The one-frame "reader" ``A2JDataset`` reads: whatever sample was put in last."""

    def __init__(self, spec: DatasetSpec, n: int) -> None:
        self.spec, self.n, self.sample = spec, n, None

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, index):  # type: ignore[override]
        return self.sample


class PackedDataset(StreamingDataset):
    """A LitData ``StreamingDataset`` over one half of a pack whose items are ``A2JDataset`` items.

    ``spec`` (the resolved training spec), ``train``/``augment``/``mode`` as ``A2JDataset``;
    ``seed`` fixes both LitData's shuffle and the augmentation draws (frame i, epoch e).
    ``index`` in an item is the frame's index in the packed split.
    """

    def __init__(self, input_dir: str, *, spec: DatasetSpec, frames_in_split: int, train: bool, augment=None,
                 mode: str = "a2j", seed: int = 0, shuffle: bool = False, drop_last: bool | None = None,
                 **streaming: Any) -> None:
        # batch_decode=0: one record decoded per item. LitData's default decodes windows of 256
        # records, which under shuffling re-decodes a window for almost every item (~3 ms vs
        # 60 us per record measured). "full": a whole-chunk permutation rather than 256-blocks.
        streaming = {"batch_decode": 0, "item_shuffle_window": "full", **streaming}
        super().__init__(input_dir, shuffle=shuffle, seed=seed, drop_last=drop_last, **streaming)
        self.spec = spec
        # prior="sample": the stored prior (the reader's, as unpacked training uses).
        self.items = A2JDataset(_Slot(spec, frames_in_split), train=train, augment=augment, mode=mode,
                                prior="sample", seed=seed)

    def _chunk_of(self, index: Any) -> str:
        """The chunk file (or at least the pack folder) that holds item ``index``."""
        folder = str(getattr(self.input_dir, "path", None) or getattr(self.input_dir, "url", "") or "the pack")
        try:
            chunk = getattr(index, "chunk_index", None)
            if chunk is None:
                chunk = self.cache._get_chunk_index_from_index(int(index))[1]
            return f"{folder}/{self.cache._reader.config._chunks[chunk]['filename']}"
        except Exception:  # noqa: BLE001 - LitData's internals differ between versions: the folder then
            return folder

    def _frame(self, record: dict[str, Any]) -> np.ndarray:
        """``frame_from_region`` into one buffer per process: only the last region is zeroed again
        (a fresh 640x480 frame costs a page fault per 4 kB). Safe because an item holds no view of
        the frame: the crop code always writes new arrays."""
        W, H = (int(v) for v in record["frame_size"])
        x0, y0, x1, y1 = (int(v) for v in record["region"])
        buf, last = getattr(self, "_buffer", None), getattr(self, "_last_region", None)
        if buf is None or buf.shape != (H, W):
            buf = self._buffer = np.zeros((H, W), np.float32)
        elif last is not None:
            a, b, c, e = last
            buf[b:e, a:c] = 0.0
        buf[y0:y1, x0:x1] = record["depth"]
        self._last_region = (x0, y0, x1, y1)
        return buf

    def __getitem__(self, index: Any) -> dict:
        try:
            record = super().__getitem__(index)
        except (struct.error, ValueError, TypeError, KeyError, IndexError, OverflowError, UnicodeDecodeError,
                EOFError) as err:
            # LitData decodes a record from the sizes in its header: a damaged header fails inside its
            # serializers (struct.error, a reshape...), naming nothing
            raise ValueError(f"{self._chunk_of(index)}: a record cannot be decoded ({type(err).__name__}: "
                             f"{str(err)[:120]}); the chunk is corrupt: pack the data again (a2j data pack)") from None
        self.items.reader.sample = packed_sample(record, self.spec, self._frame(record))
        self.items.set_epoch(self.current_epoch)
        return self.items[int(record["index"])]


class ResumableLoader(StreamingDataLoader):
    """LitData's loader; a restored position is replayed in the first epoch after
    ``load_state_dict`` only.

    LitData keeps "restoring" until an epoch's iteration runs to its end; Lightning stops after the
    epoch's last batch without asking for one more, so every later epoch of a resumed run would
    replay the (exhausted) restored position and yield nothing.
    """

    _replay_pending = False

    def load_state_dict(self, obj: dict[str, Any]) -> None:
        super().load_state_dict(obj)
        self._replay_pending = True

    def __iter__(self) -> Any:
        if self.restore and not self._replay_pending:
            self.restore = False
        self._replay_pending = False
        yield from super().__iter__()


def check_reach(url: str, meta: dict[str, Any], need: Reach, spec: DatasetSpec) -> None:
    """ValueError (saying to re-pack) when the training recipe reads beyond the packed regions."""
    stored = Reach(**meta["reach"])
    problems = need.exceeds(stored)
    packed_cube = meta["spec"].get("cube_xy")
    if spec.cube_xy is not None and packed_cube is not None and spec.cube_xy > packed_cube + 1e-9:
        problems.append(f"data.cube_xy {spec.cube_xy:g} mm > {packed_cube:g} mm")
    if problems:
        raise ValueError(f"data.packed={url}: this recipe reads beyond the packed regions ({'; '.join(problems)}); "
                         f"{META_FILE} field 'reach' is {meta['reach']}: re-pack with `a2j data pack` for this "
                         "recipe (same --config and overrides as a2j train)")
