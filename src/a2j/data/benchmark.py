"""``a2j benchmark data``: samples/s on one core for reading, cropping and augmenting.

Frames are synthetic (an elliptic blob at a known depth in front of a wall, with holes), kept in
memory as 16-bit PNG bytes so "reading" measures decoding without disk I/O.

``packed_benchmark`` (the "packed item" rows) works from local disk instead: ``a2j synth`` frames
in the dataset's native layout (NYU: RGB-packed PNGs), packed with ``a2j data pack`` for the same
augmentation, once for each crop mode (the reach differs: a full-frame warp reads about 3x the box,
the authors' crop-then-rotate order only box + jitter); the packed item (record read + crop +
augment) is timed next to the ``A2JDataset`` item on the original files, on one core and through
loaders with one worker per core. a2j's pipeline
(one affine warp from the full frame to S×S, noise drawn at S×S only, vectorised NumPy after) is
timed next to ``baseline_sample``: the same steps written plainly per sample, the way the authors'
code does them (full-frame noise, integer crop, nearest resize, clamp, normalise, rotation warp,
erasing), with the same random draws. Passes alternate between the two so that load on a shared
machine hits both alike; the best pass of each is reported.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from a2j.codec import A2JCodec
from a2j.data.augment import AugmentConfig, AugmentParams, augment_sample, sample_params
from a2j.data.crop import compute_crop, crop_depth
from a2j.data.dataset import A2JDataset
from a2j.data.pack import pack_dataset
from a2j.data.packed import PackedDataset, ResumableLoader
from a2j.data.reach import reach_for
from a2j.data.readers import open_dataset
from a2j.data.specs import DatasetSpec
from a2j.data.synth import write_dataset
from a2j.data.types import Sample

__all__ = ["SyntheticFrame", "synthetic_frames", "decode_png", "baseline_sample", "run_benchmark", "format_report",
           "packed_benchmark", "BENCH_AUGMENT"]

#: The full training augmentation timed: the paper's recipe plus random erasing.
BENCH_AUGMENT = AugmentConfig.paper_hand().with_(erase_prob=0.5, name="paper-hand+erasing")

_UNIT_TO_PNG = {"mm": 1.0, "m": 1000.0, "uint8": 1.0}  # PNG holds uint16 mm (or 8-bit levels)
# Per depth unit: blob depth range, wall distance behind it, in-plane depth slope per pixel.
_SCENE = {"mm": ((500.0, 900.0), 400.0, 0.1), "m": ((2.5, 4.0), 1.5, 0.001), "uint8": ((60.0, 120.0), 80.0, 0.05)}


@dataclass
class SyntheticFrame:
    png: bytes             # 16-bit PNG of the depth
    joints_uvd: np.ndarray  # (K, 3|2)
    prior: np.ndarray       # (3,) centre for hands, (4,) box for bodies


def synthetic_frames(spec: DatasetSpec, n: int, seed: int = 0) -> list[SyntheticFrame]:
    """``n`` frames of ``spec.image_size``: a blob at a known depth before a wall, 1 % holes."""
    rng = np.random.default_rng(seed)
    W, H = spec.image_size
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    hand = spec.kind == "hand"
    frames = []
    for _ in range(n):
        (d_lo, d_hi), behind, slope = _SCENE[spec.depth_unit]
        d = rng.uniform(d_lo, d_hi)
        cu, cv = rng.uniform(0.3, 0.7) * W, rng.uniform(0.3, 0.7) * H
        ru = (spec.cube_xy * abs(spec.intrinsics.fx) / d) * 0.6 if hand else 0.12 * W
        rv = ru * 1.3 if hand else 0.35 * H
        inside = ((u - cu) / ru) ** 2 + ((v - cv) / rv) ** 2 < 1
        depth = np.where(inside, d + (u - cu) * slope, d + behind).astype(np.float32)
        depth[rng.random((H, W)) < 0.01] = 0.0
        K = spec.num_joints
        t = rng.uniform(0, 2 * np.pi, K)
        r = np.sqrt(rng.uniform(0, 0.8, K))
        uvd = np.column_stack([cu + r * ru * np.cos(t), cv + r * rv * np.sin(t), np.full(K, d)])
        if spec.is_2d:
            uvd = uvd[:, :2]
        if hand:
            prior = np.array([cu, cv, d])
        else:
            prior = np.array([cu - ru - 10, cv - rv - 10, cu + ru + 10, cv + rv + 10])
        scale = _UNIT_TO_PNG[spec.depth_unit]
        stored = np.round(depth * scale).astype(np.uint8 if spec.depth_unit == "uint8" else np.uint16)
        ok, buf = cv2.imencode(".png", stored)
        if not ok:
            raise RuntimeError("benchmark: PNG encoding failed")
        frames.append(SyntheticFrame(buf.tobytes(), uvd, prior))
    return frames


def decode_png(png: bytes, spec: DatasetSpec) -> np.ndarray:
    """PNG bytes -> (H, W) float32 depth in ``spec.depth_unit``."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    depth = img.astype(np.float32)
    if spec.depth_unit == "m":
        depth *= np.float32(1e-3)
    return depth


def baseline_sample(
    depth: np.ndarray, joints: np.ndarray, prior: np.ndarray, spec: DatasetSpec, cfg: AugmentConfig,
    p: AugmentParams, rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The plain per-sample implementation: (S, S) float32 input and (K, C) targets."""
    S = spec.input_size
    H, W = depth.shape
    if spec.kind == "hand":
        fx, fy, cx, cy = spec.intrinsics.as_tuple()
        u, v, d = prior
        x, y = (u - cx) * d / fx, (v - cy) * d / fy
        us = [(x - spec.cube_xy) * fx / d + cx, (x + spec.cube_xy) * fx / d + cx]
        vs = [(y + spec.cube_xy) * fy / d + cy, (y - spec.cube_xy) * fy / d + cy]
        box = [min(us), min(vs), max(us), max(vs)]
        theta, mu = d, 1.0
    else:
        box, theta, mu = list(prior), 0.0, spec.depth_scale
    x0 = max(box[0] + p.jitter[0], 0)
    y0 = max(box[1] + p.jitter[1], 0)
    x1 = min(box[2] + p.jitter[2], W - 1)
    y1 = min(box[3] + p.jitter[3], H - 1)
    if p.noise:  # noise drawn over the whole frame, then cropped
        noise = rng.standard_normal((H, W)) * (cfg.noise_sigma * spec.std)
        depth = np.where(depth != 0, depth + noise, depth).astype(np.float32)
    patch = depth[int(y0):int(y1), int(x0):int(x1)].copy()
    img = cv2.resize(patch, (S, S), interpolation=cv2.INTER_NEAREST).astype(np.float32)
    if spec.kind == "hand":
        img[img >= theta + spec.cube_depth] = theta
        img[img <= theta - spec.cube_depth] = theta
        img = img - theta
    img = img * p.depth_factor
    img = (img - spec.mean) / spec.std
    rot = cv2.getRotationMatrix2D((S / 2, S / 2), p.angle, p.scale)
    img = cv2.warpAffine(img.astype(np.float32), rot, (S, S))
    if p.erase is not None:
        t, left, h, w = p.erase
        img[t:t + h, left:left + w] += p.erase_values.astype(np.float32) * np.float32(cfg.erase_noise)
    lab = np.ones((len(joints), 3))
    lab[:, 0] = (joints[:, 0] - x0) * S / (x1 - x0)
    lab[:, 1] = (joints[:, 1] - y0) * S / (y1 - y0)
    target = np.zeros_like(joints, dtype=np.float64)
    target[:, :2] = lab @ rot.T
    if joints.shape[1] == 3:
        target[:, 2] = (joints[:, 2] - theta) * mu * p.depth_factor
    return img, target


def run_benchmark(spec: DatasetSpec, frames: int = 200, repeats: int = 5, seed: int = 0) -> dict:
    """Time reading, cropping and crop + augmentation for a2j and the baseline; returns the figures."""
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    data = synthetic_frames(spec, frames, seed)
    depths = [decode_png(f.png, spec) for f in data]
    cfg = BENCH_AUGMENT
    draw = np.random.default_rng(seed + 1)
    params = [sample_params(cfg, draw, spec.input_size) for _ in data]
    crop_kw = "center" if spec.kind == "hand" else "box"

    def reading() -> None:
        for f in data:
            decode_png(f.png, spec)

    codec = A2JCodec(spec.input_size)

    def a2j_crop() -> None:
        for dep, f in zip(depths, data, strict=True):
            c = compute_crop(spec, **{crop_kw: f.prior})
            crop_depth(dep, c, spec)
            codec.encode(f.joints_uvd, c.to_array())

    def base_crop() -> None:
        rng = np.random.default_rng(seed)
        for dep, f in zip(depths, data, strict=True):
            baseline_sample(dep, f.joints_uvd, f.prior, spec, cfg, AugmentParams(), rng)

    def a2j_aug() -> None:
        rng = np.random.default_rng(seed)
        for dep, f, p in zip(depths, data, params, strict=True):
            c = compute_crop(spec, **{crop_kw: f.prior})
            augment_sample(dep, f.joints_uvd, c, spec, cfg, rng, params=p)

    def base_aug() -> None:
        rng = np.random.default_rng(seed)
        for dep, f, p in zip(depths, data, params, strict=True):
            baseline_sample(dep, f.joints_uvd, f.prior, spec, cfg, p, rng)

    samples = [Sample(f"synthetic/{i}", spec, (lambda f=f: decode_png(f.png, spec)), joints_uvd=f.joints_uvd,
                      intrinsics=spec.intrinsics, **{crop_kw: f.prior}) for i, f in enumerate(data)]
    dataset = A2JDataset(samples, train=True, augment=cfg, prior="sample", seed=seed)

    def dataset_items() -> None:
        for i in range(len(dataset)):
            dataset[i]

    stages = {"reading": reading, "crop": a2j_crop, "baseline_crop": base_crop, "augment": a2j_aug,
              "baseline_augment": base_aug, "dataset_item": dataset_items}
    best = dict.fromkeys(stages, float("inf"))
    for fn in stages.values():  # warm-up (allocations, OpenCV's first calls)
        fn()
    for _ in range(repeats):  # interleaved passes: shared-machine load hits every stage alike
        for name, fn in stages.items():
            t = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t)
    rate = {k: frames / v for k, v in best.items()}
    return {
        "dataset": spec.name,
        "frames": frames,
        "image_size": list(spec.image_size),
        "input_size": spec.input_size,
        "augmentation": cfg.name,
        "threads": 1,
        "samples_per_s": rate["augment"],
        "baseline_samples_per_s": rate["baseline_augment"],
        "speedup": rate["augment"] / rate["baseline_augment"],
        "reading_samples_per_s": rate["reading"],
        "crop_samples_per_s": rate["crop"],
        "baseline_crop_samples_per_s": rate["baseline_crop"],
        "dataset_item_samples_per_s": rate["dataset_item"],
        "machine": f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores".strip(),
        "versions": {"numpy": np.__version__, "opencv": cv2.__version__, "torch": torch.__version__},
    }


def _best_rates(fns: dict, repeats: int) -> dict[str, float]:
    """Items/s of each ``fn`` (it returns its item count), best of ``repeats`` interleaved passes."""
    best = dict.fromkeys(fns, float("inf"))
    count = dict.fromkeys(fns, 0)
    for _ in range(repeats):  # interleaved: shared-machine load hits every stage alike
        for k, fn in fns.items():
            t = time.perf_counter()
            count[k] = fn()
            best[k] = min(best[k], time.perf_counter() - t)
    return {k: count[k] / best[k] for k in fns}


def _loader_epoch(loader) -> int:
    return sum(len(batch["index"]) for batch in loader)


def packed_benchmark(spec: DatasetSpec, frames: int = 200, repeats: int = 3, seed: int = 0,
                     workers: int | None = None, folder: str | Path | None = None) -> dict:
    """Packed vs unpacked training items from local disk, per crop mode (see the module doc)."""
    from torch.utils.data import DataLoader

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    workers = workers or os.cpu_count() or 1
    cfg = BENCH_AUGMENT
    with tempfile.TemporaryDirectory(prefix="a2j-bench-pack-", dir=folder) as tmp:
        root = Path(tmp) / "frames"
        write_dataset(spec.name, root, frames, seed=seed, split="train", progress=False)
        reader = open_dataset(spec.name, root, "train")
        original = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
        rows = {}
        variants = [("a2j", None), ("authors", None)]
        try:
            import zstd  # noqa: F401 - LitData's zstd codec (the a2j[stream] extra)

            variants.append(("authors", "zstd"))
        except ImportError:
            pass
        packs = {}
        for mode, compression in variants:  # all packing (it forks) before any loader starts workers
            key = mode if compression is None else f"{mode}, {compression}"
            packs[key] = (mode, reach_for(cfg, mode), Path(tmp) / f"pack-{mode}-{compression}")
            pack_dataset(spec.name, root, "train", packs[key][2], reach=packs[key][1], progress=False,
                         log=lambda s: None, compression=compression)
        for key, (mode, reach, out) in packs.items():
            packed = PackedDataset(str(out / "train"), spec=reader.spec, frames_in_split=len(reader), train=True,
                                   augment=cfg, mode=mode, seed=seed, shuffle=True)
            unpacked = A2JDataset(reader, train=True, augment=cfg, mode=mode, prior="sample", seed=seed)
            one = {"packed": lambda packed=packed: sum(1 for _ in packed),
                   "unpacked": lambda u=unpacked: sum(1 for i in range(len(u)) if u[i] is not None)}
            one["packed"]()  # warm-up: page cache, OpenCV's first calls
            rate = _best_rates(one, repeats)
            # Persistent workers and a warm-up epoch: worker start-up is not item cost.
            pl = ResumableLoader(packed, batch_size=32, num_workers=workers, persistent_workers=True)
            ul = DataLoader(unpacked, batch_size=32, num_workers=workers, shuffle=True, persistent_workers=True)
            _loader_epoch(pl), _loader_epoch(ul)
            all_rates = _best_rates({"packed_all": lambda pl=pl: _loader_epoch(pl),
                                     "unpacked_all": lambda ul=ul: _loader_epoch(ul)}, repeats)
            rate.update(all_rates)
            pack_bytes = sum(p.stat().st_size for p in out.rglob("*.bin"))
            rows[key] = {"reach": reach.to_dict(), "pack_bytes": pack_bytes, **{f"{k}_samples_per_s": v
                                                                                for k, v in rate.items()}}
            for loader in (pl, ul):  # stop the persistent workers before the next loader forks
                workers_iter = getattr(loader, "_iterator", None)
                if workers_iter is not None:
                    workers_iter._shutdown_workers()
            del pl, ul
    return {"frames": len(reader), "workers": workers, "original_bytes": original, "modes": rows,
            "source": f"a2j synth --dataset {spec.name} --frames {frames} --split train --seed {seed}"}


def format_report(r: dict) -> str:
    """The table ``a2j benchmark data`` prints."""
    W, H = r["image_size"]
    lines = [
        f"a2j benchmark data: {r['dataset']}, {r['frames']} synthetic {W}x{H} frames -> {r['input_size']}x"
        f"{r['input_size']}, augmentation {r['augmentation']}, 1 thread (samples/s, best pass)",
        f"{'stage':<40}{'a2j':>12}{'baseline':>12}{'speed-up':>10}",
        f"{'reading (PNG decode, in memory)':<40}{r['reading_samples_per_s']:>12.0f}{'':>12}{'':>10}",
        f"{'crop + normalise (no augmentation)':<40}{r['crop_samples_per_s']:>12.0f}"
        f"{r['baseline_crop_samples_per_s']:>12.0f}{r['crop_samples_per_s'] / r['baseline_crop_samples_per_s']:>9.1f}x",
        f"{'crop + full augmentation':<40}{r['samples_per_s']:>12.0f}{r['baseline_samples_per_s']:>12.0f}"
        f"{r['speedup']:>9.1f}x",
        f"{'A2JDataset item (read + crop + augment)':<40}{r['dataset_item_samples_per_s']:>12.0f}",
    ]
    p = r.get("packed")
    if p:
        n = p["workers"]
        lines += ["", f"from local disk: {p['frames']} frames of `{p['source']}` ({p['original_bytes'] / 1e6:.1f} MB); "
                      f"a2j = packed item, baseline = A2JDataset item on the original files"]
        for mode, m in p["modes"].items():
            lines += [
                f"{f'packed item (read + augment), {mode}':<40}{m['packed_samples_per_s']:>12.0f}"
                f"{m['unpacked_samples_per_s']:>12.0f}{m['packed_samples_per_s'] / m['unpacked_samples_per_s']:>9.1f}x",
                f"{f'  the same, {n} cores ({n} loader workers)':<40}{m['packed_all_samples_per_s']:>12.0f}"
                f"{m['unpacked_all_samples_per_s']:>12.0f}"
                f"{m['packed_all_samples_per_s'] / m['unpacked_all_samples_per_s']:>9.1f}x",
                f"  pack {m['pack_bytes'] / 1e6:.1f} MB = {m['pack_bytes'] / p['original_bytes']:.2f} of the original "
                f"(reach: jitter {m['reach']['jitter']:g} px, zoom-out {m['reach']['zoom_out']:g}, "
                f"rotation {m['reach']['rotation']:g} deg)",
            ]
    return "\n".join(lines)


