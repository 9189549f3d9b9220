"""a2j's custom layout (``docs/datasets.md``): ``meta.json``, ``depth/<split>_%06d.png`` (16-bit mm),
``train.txt`` / ``test.txt`` (``<path> u1 v1 d1 … uK vK dK``, d in mm) and the priors
``centers_<split>.txt`` (hands: ``u v d``) or ``boxes_<split>.txt`` (bodies: ``x0 y0 x1 y1``)."""

from __future__ import annotations

import json
from pathlib import Path

from a2j.data.specs import get_spec
from a2j.data.synth.joints import CUSTOM_HAND_NAMES, CUSTOM_HAND_SKELETON
from a2j.data.synth.scene import ScenePreset
from a2j.data.synth.writers.common import (
    Rendering,
    depth_to_uint16,
    fmt_row,
    frames,
    note_frame,
    write_bytes,
    write_png,
    write_text,
)

__all__ = ["write_custom", "custom_meta"]


def custom_meta(p: ScenePreset) -> dict:
    """The ``meta.json`` record of a custom-layout preset."""
    meta: dict = {"name": f"synthetic custom {p.kind}", "kind": p.kind, "depth_unit": "mm",
                  "intrinsics": list(p.intrinsics.as_tuple()), "image_size": list(p.image_size)}
    if p.kind == "hand":
        meta.update(joint_names=list(CUSTOM_HAND_NAMES), skeleton=[list(e) for e in CUSTOM_HAND_SKELETON],
                    input_size=176, cube_xy=110.0, cube_depth=150.0)
    else:
        itop = get_spec("itop-side")  # the custom body uses ITOP's 15 joints
        meta.update(joint_names=list(itop.joint_names), skeleton=[list(e) for e in itop.skeleton], input_size=288)
    return meta


def write_custom(out: Path, p: ScenePreset, seed: int, splits: dict[str, int],
                 run: Rendering) -> dict[str, int]:
    """Write the custom layout for each split in ``splits`` (name -> frame count)."""
    write_bytes(out / "meta.json", (json.dumps(custom_meta(p), indent=2) + "\n").encode())
    for split, n in splits.items():
        labels = ["# <depth png> u1 v1 d1 ... (pixels, mm); written by a2j synth"]
        priors = []
        for i, f in frames(p, seed, split, n, f"custom-{p.kind} {split}", run):
            rel = f"depth/{split}_{i + 1:06d}.png"
            write_png(out / rel, depth_to_uint16(f.depth))
            note_frame(f, split, rel)
            labels.append(f"{rel} {fmt_row(f.joints_uvd)}")
            priors.append(fmt_row(f.center if p.kind == "hand" else f.box))
        write_text(out / f"{split}.txt", labels)
        write_text(out / (f"centers_{split}.txt" if p.kind == "hand" else f"boxes_{split}.txt"), priors)
    return dict(splits)
