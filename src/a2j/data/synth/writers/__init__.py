"""One writer per native dataset layout. Each has the signature
``write(out: Path, preset: ScenePreset, seed: int, splits: dict[str, int], run: Rendering) -> dict[str, int]``
and returns the number of frames it wrote per split."""

from __future__ import annotations

from a2j.data.synth.writers.custom import write_custom
from a2j.data.synth.writers.hands2017 import write_hands2017
from a2j.data.synth.writers.icvl import write_icvl
from a2j.data.synth.writers.itop import write_itop
from a2j.data.synth.writers.k2hpd import write_k2hpd
from a2j.data.synth.writers.msra import write_msra
from a2j.data.synth.writers.nyu import write_nyu

__all__ = ["WRITERS"]

# dataset name -> (scene preset, writer); "custom" picks its preset from the requested kind.
WRITERS = {
    "nyu": ("nyu", write_nyu),
    "icvl": ("icvl", write_icvl),
    "msra": ("msra", write_msra),
    "hands2017": ("hands2017", write_hands2017),
    "itop-side": ("itop-side", write_itop),
    "itop-top": ("itop-top", write_itop),
    "k2hpd": ("k2hpd", write_k2hpd),
    "custom": (None, write_custom),
}
