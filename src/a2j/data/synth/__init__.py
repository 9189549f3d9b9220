"""Synthetic depth data: an articulated hand and body made of capsules, rendered as real depth
maps through a dataset's intrinsics (background, sensor noise, holes) and written in each
dataset's native layout, so that the readers read them unchanged.

Main entry points: :func:`write_dataset` (what ``a2j synth`` runs), :func:`render_hand_frame`,
:func:`render_body_frame` and, for everything a frame carries, :func:`synth_frame`.
"""

from __future__ import annotations

from a2j.data.synth.frames import SynthFrame, render_body_frame, render_frame, render_hand_frame, synth_frame
from a2j.data.synth.generate import DATASET_NAMES, SynthSummary, check_synth_complete, write_dataset
from a2j.data.synth.scene import PRESET_NAMES, ScenePreset, preset

__all__ = [
    "check_synth_complete",
    "DATASET_NAMES", "PRESET_NAMES", "ScenePreset", "SynthFrame", "SynthSummary", "preset",
    "render_body_frame", "render_frame", "render_hand_frame", "synth_frame", "write_dataset",
]
