"""Property-based tests (Hypothesis) of every file parser: dataset layouts, prediction files and
the frame loaders of ``a2j predict``.

Two properties:
- a valid file reads back exactly what was written (round trip);
- truncated, random or mutated bytes either raise ValueError / FileNotFoundError (a clean refusal,
  naming the file) or give an array of the right shape with finite values: never another
  exception, never NaN handed on.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from a2j.data.frames import read_depth
from a2j.data.readers import open_dataset
from a2j.data.readers.msra import read_msra_bin
from a2j.data.synth import write_dataset
from a2j.evaluation.predictions import (
    read_a2j_predictions,
    read_hands2017,
    read_keypoints,
    read_uvd_txt,
    write_a2j_predictions,
    write_hands2017,
    write_uvd_txt,
)

FAST = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
CLEAN = (ValueError, FileNotFoundError)

# A mutation of a file's bytes: cut it, overwrite a few bytes, or replace it by random bytes.
MUTATIONS = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0, 1)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)),
                                        min_size=1, max_size=8)),
    st.tuples(st.just("random"), st.binary(max_size=300)),
)


def mutate(data: bytes, mutation) -> bytes:
    kind, arg = mutation
    if kind == "truncate":
        return data[: int(len(data) * arg)]
    if kind == "random":
        return arg
    raw = bytearray(data)
    for where, value in arg:
        if raw:
            raw[int(where * len(raw))] = value
    return bytes(raw)


def _tmp() -> Path:
    return Path(tempfile.mkdtemp(prefix="a2j-fuzz-"))


def _finite(array: np.ndarray, ndim: int) -> None:
    assert isinstance(array, np.ndarray) and array.ndim == ndim
    assert np.isfinite(array).all(), "a parser handed on a non-finite value"


# ------------------------------------------------------------------------------ dataset layouts
_LAYOUTS = ("nyu", "icvl", "msra", "hands2017", "itop-side", "k2hpd", "custom")


@pytest.fixture(scope="module")
def layouts(tmp_path_factory) -> dict[str, Path]:
    """Each dataset's native layout, two synthetic frames per split (a2j.data.synth)."""
    base = tmp_path_factory.mktemp("layouts")
    roots = {}
    for name in _LAYOUTS:
        roots[name] = base / name
        write_dataset(name, roots[name], 2, split="test" if name != "msra" else "both", progress=False)
    return roots


def _split(name: str) -> str:
    return "all" if name == "msra" else "test"


def _read_all(name: str, root: Path) -> None:
    """Open the split and load every frame; check the arrays a reader hands on."""
    reader = open_dataset(name, root, _split(name))
    if reader.joints_uvd is not None:
        assert reader.joints_uvd.shape[0] == len(reader)
    for i in range(len(reader)):
        depth = reader.load_depth(i)
        _finite(depth, 2)
        assert depth.dtype == np.float32


@pytest.mark.parametrize("name", _LAYOUTS)
def test_layout_reads_back(layouts, name):
    """The unmutated layout opens and every frame is finite (the round trip itself is test_synth_writers')."""
    _read_all(name, layouts[name])


@pytest.mark.parametrize("name", _LAYOUTS)
@FAST
@given(data=st.data(), mutation=MUTATIONS)
def test_mutated_dataset_file_is_refused_or_read(layouts, name, data, mutation):
    """One file of the layout (labels, .mat, PNG, .bin, .h5, meta.json, ...) mutated."""
    files = sorted(p.relative_to(layouts[name]) for p in layouts[name].rglob("*") if p.is_file())
    # HDF5 is fuzzed here by truncation only: libhdf5 is not built for hostile bytes, and a random flip
    # that crashed it would kill the worker. Changed bytes: the seeded corpus in test_readers_itop.py.
    if name.startswith("itop"):
        mutation = ("truncate", mutation[1]) if mutation[0] == "truncate" else ("truncate", 0.5)
    target = data.draw(st.sampled_from(files))
    root = _tmp()
    try:
        shutil.copytree(layouts[name], root, dirs_exist_ok=True)
        path = root / target
        path.write_bytes(mutate(path.read_bytes(), mutation))
        try:
            _read_all(name, root)
        except CLEAN:
            pass
    finally:
        shutil.rmtree(root, ignore_errors=True)


# ------------------------------------------------------------------------------ MSRA .bin
@st.composite
def msra_frames(draw):
    W, H = draw(st.integers(2, 24)), draw(st.integers(2, 24))
    left, top = draw(st.integers(0, W - 1)), draw(st.integers(0, H - 1))
    right, bottom = draw(st.integers(left + 1, W)), draw(st.integers(top + 1, H))
    box = draw(arrays(np.float32, (bottom - top, right - left), elements=st.floats(0, 3000, width=32)))
    return (W, H, left, top, right, bottom), box


def _msra_bytes(header, box) -> bytes:
    return np.asarray(header, "<i4").tobytes() + box.astype("<f4").tobytes()


@FAST
@given(frame=msra_frames())
def test_msra_bin_round_trip(frame):
    (W, H, left, top, right, bottom), box = frame
    root = _tmp()
    path = root / "000000_depth.bin"
    path.write_bytes(_msra_bytes(frame[0], box))
    depth = read_msra_bin(path)
    expected = np.zeros((H, W), np.float32)
    expected[top:bottom, left:right] = box
    np.testing.assert_array_equal(depth, expected)
    shutil.rmtree(root)


@FAST
@given(frame=msra_frames(), mutation=MUTATIONS)
def test_msra_bin_mutated(frame, mutation):
    root = _tmp()
    path = root / "000000_depth.bin"
    path.write_bytes(mutate(_msra_bytes(*frame), mutation))
    try:
        _finite(read_msra_bin(path), 2)
        _finite(read_depth(path), 2)
    except CLEAN:
        pass
    shutil.rmtree(root)


# ------------------------------------------------------------------------------ prediction files
# Values on a 1/4 grid print exactly with %.6f, so the text round trip is exact.
_QUARTERS = st.integers(-4000, 40000).map(lambda i: i / 4)


@FAST
@given(uvd=st.integers(1, 6).flatmap(lambda n: arrays(np.float64, (n, 14, 3), elements=_QUARTERS)))
def test_uvd_txt_round_trip(uvd):
    root = _tmp()
    write_uvd_txt(root / "p.txt", uvd)
    kp = read_uvd_txt(root / "p.txt", num_joints=14)
    np.testing.assert_array_equal(kp.values, uvd)
    assert kp.coords == "uvd" and list(kp.lines) == list(range(1, len(uvd) + 1))
    shutil.rmtree(root)


@FAST
@given(xyz=st.integers(1, 5).flatmap(lambda n: arrays(np.float64, (n, 21, 3), elements=_QUARTERS)))
def test_hands2017_round_trip(xyz):
    root = _tmp()
    names = [f"frame/images/image_D{i:08d}.png" for i in range(1, len(xyz) + 1)]
    write_hands2017(root / "h.txt", xyz, names, fmt="%.2f")
    kp = read_hands2017(root / "h.txt", num_joints=21)
    np.testing.assert_array_equal(kp.values, xyz)
    assert kp.frames == names
    shutil.rmtree(root)


@FAST
@given(uvd=st.integers(1, 4).flatmap(lambda n: arrays(np.float64, (n, 16, 3), elements=st.floats(-1e5, 1e5))))
def test_a2j_npz_round_trip(uvd):
    root = _tmp()
    write_a2j_predictions(root / "p.npz", uvd, dataset="icvl", frames=[f"f{i}" for i in range(len(uvd))])
    kp = read_a2j_predictions(root / "p.npz")
    np.testing.assert_array_equal(kp.values, uvd)
    shutil.rmtree(root)


def _prediction_files(root: Path) -> dict[str, bytes]:
    rng = np.random.default_rng(0)
    uvd = np.stack([rng.uniform(100, 220, (4, 16)), rng.uniform(60, 180, (4, 16)), rng.uniform(300, 500, (4, 16))], -1)
    write_uvd_txt(root / "p.txt", uvd)
    write_hands2017(root / "h.txt", uvd[..., [0, 1, 2]].repeat(2, axis=1)[:, :21])
    write_a2j_predictions(root / "p.npz", uvd, dataset="icvl")
    from scipy.io import savemat

    savemat(root / "p.mat", {"keypoints3D": uvd})
    return {p.name: p.read_bytes() for p in root.iterdir()}


@FAST
@given(which=st.sampled_from(["p.txt", "h.txt", "p.npz", "p.mat"]), mutation=MUTATIONS)
def test_mutated_prediction_file(which, mutation):
    root = _tmp()
    files = _prediction_files(root)
    path = root / which
    path.write_bytes(mutate(files[which], mutation))
    try:
        kp = read_keypoints(path, num_joints=(16, 21))
        _finite(kp.values, 3)
        assert kp.values.shape[0] >= 1 and kp.values.shape[-1] in (2, 3)
        assert np.abs(kp.values).max() <= 1e6
    except CLEAN:
        pass
    shutil.rmtree(root)


@FAST
@given(text=st.text(alphabet=st.sampled_from(list("0123456789.,-e+ \t\n#abnfi\ufeff")), max_size=400))
def test_random_prediction_text(text):
    root = _tmp()
    path = root / "p.txt"
    path.write_text(text, encoding="utf-8")
    try:
        kp = read_keypoints(path, num_joints=(16,))
        _finite(kp.values, 3)
        assert kp.values.shape[1:] == (16, 3)
    except CLEAN:
        pass
    shutil.rmtree(root)


# ------------------------------------------------------------------------------ frame loaders
def _frame_files(root: Path) -> dict[str, bytes]:
    rng = np.random.default_rng(0)
    depth = rng.uniform(300, 900, (24, 32)).astype(np.float32)
    cv2.imwrite(str(root / "raw.png"), depth.astype(np.uint16))
    v = depth.astype(np.uint16)
    cv2.imwrite(str(root / "packed.png"), np.stack([v & 255, v >> 8, np.zeros_like(v)], -1).astype(np.uint8))
    np.save(root / "f.npy", depth)
    np.save(root / "stack.npy", np.stack([depth, depth]))
    with h5py.File(root / "d.h5", "w") as f:
        f["data"] = np.stack([depth, depth]) / 1000
    return {p.name: p.read_bytes() for p in root.iterdir()}


@FAST
@given(depth=arrays(np.uint16, st.tuples(st.integers(1, 20), st.integers(1, 20))))
def test_png_and_npy_frames_round_trip(depth):
    root = _tmp()
    cv2.imwrite(str(root / "d.png"), depth)
    np.save(root / "d.npy", depth.astype(np.float32))
    np.testing.assert_array_equal(read_depth(root / "d.png", png_mode="raw"), depth.astype(np.float32))
    np.testing.assert_array_equal(read_depth(root / "d.npy"), depth.astype(np.float32))
    shutil.rmtree(root)


@FAST
@given(depth=arrays(np.float32, (6, 7), elements=st.floats(allow_nan=True, allow_infinity=True, width=32)))
def test_non_finite_depth_is_no_measurement(depth):
    """Every frame loader: NaN/inf pixels come back as 0, the others unchanged."""
    root = _tmp()
    np.save(root / "d.npy", depth)
    expected = np.where(np.isfinite(depth), depth, np.float32(0))
    np.testing.assert_array_equal(read_depth(root / "d.npy"), expected)
    header = np.array([7, 6, 0, 0, 7, 6], "<i4").tobytes()
    (root / "d.bin").write_bytes(header + depth.astype("<f4").tobytes())
    np.testing.assert_array_equal(read_depth(root / "d.bin"), expected)
    with h5py.File(root / "d.h5", "w") as f:
        f["data"] = depth[None]
    np.testing.assert_array_equal(read_depth(root / "d.h5", 0), expected)
    shutil.rmtree(root)


@FAST
@given(which=st.sampled_from(["raw.png", "packed.png", "f.npy", "stack.npy"]), mutation=MUTATIONS)
def test_mutated_frame_file(which, mutation):
    root = _tmp()
    files = _frame_files(root)
    path = root / which
    path.write_bytes(mutate(files[which], mutation))
    try:
        from a2j.data.frames import list_frames

        for ref in list_frames([path]):
            _finite(ref.load(), 2)
    except CLEAN:
        pass
    shutil.rmtree(root)


@FAST
@given(fraction=st.floats(0, 1, exclude_max=True))
def test_truncated_h5_frame_file(fraction):
    root = _tmp()
    files = _frame_files(root)
    path = root / "d.h5"
    path.write_bytes(files["d.h5"][: int(len(files["d.h5"]) * fraction)])
    try:
        from a2j.data.frames import list_frames

        for ref in list_frames([path]):
            _finite(ref.load(), 2)
    except CLEAN:
        pass
    shutil.rmtree(root)
