"""Dataset readers: each parses one dataset in the layout it ships in (docs/datasets.md). No cropping.

    reader = open_dataset("nyu", "/data/nyu_hand_dataset_v2", split="test")
    sample = reader[0]              # a2j.data.types.Sample
    depth = sample.load_depth()     # (480, 640) float32 mm, loaded now
"""

from __future__ import annotations

import inspect

from a2j.data.readers.base import PathLike, Reader
from a2j.data.readers.custom import CustomReader
from a2j.data.readers.hands2017 import Hands2017Reader
from a2j.data.readers.icvl import ICVLReader
from a2j.data.readers.itop import ITOPSideReader, ITOPTopReader
from a2j.data.readers.k2hpd import K2HPDReader
from a2j.data.readers.msra import MSRAReader
from a2j.data.readers.nyu import NYUReader

__all__ = ["READERS", "Reader", "open_dataset", "reader_options"]

# dataset name -> reader class (names as in a2j.data.specs, plus "custom")
READERS: dict[str, type[Reader]] = {
    "nyu": NYUReader,
    "icvl": ICVLReader,
    "msra": MSRAReader,
    "hands2017": Hands2017Reader,
    "itop-side": ITOPSideReader,
    "itop-top": ITOPTopReader,
    "k2hpd": K2HPDReader,
    "custom": CustomReader,
}


def reader_options(name: str) -> list[str]:
    """The keyword options a dataset's reader accepts (besides ``root`` and ``split``)."""
    params = inspect.signature(_reader_class(name).__init__).parameters
    return [p for p in params if p not in ("self", "root", "split")]


def _reader_class(name: str) -> type[Reader]:
    key = name.strip().lower().replace("_", "-")
    if key not in READERS:
        raise ValueError(f"unknown dataset {name!r}; known: {', '.join(READERS)}")
    return READERS[key]


def open_dataset(name: str, root: PathLike, split: str = "test", **options) -> Reader:
    """Open one split of a dataset lying in its native layout under ``root``.

    ``options`` are the reader's own (``reader_options(name)``), e.g. ``kinect=1, joints="all"``
    for NYU, ``test_subject=3`` for MSRA, and for all: ``centers=`` / ``boxes=`` (prior files),
    ``label_priors=False`` (no priors from labels).
    """
    cls = _reader_class(name)
    known = reader_options(name)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"{name}: unknown reader option(s) {', '.join(unknown)}; known: {', '.join(known)}")
    return cls(root, split, **options)
