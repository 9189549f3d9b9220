"""ICVL reader against a hand-written ICVL layout: 16-bit PNGs and label text lines."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from a2j.data.readers import open_dataset

W, H, K = 320, 240, 16
FX, FY, CX, CY = 240.99, 240.96, 160.0, 120.0


def _line(path: str, uvd: np.ndarray) -> str:
    return path + " " + " ".join(f"{x:.4f}" for x in uvd.reshape(-1)) + "\n"


def _frame(value: int) -> np.ndarray:
    d = np.zeros((H, W), np.uint16)
    d[50, 60] = value
    d[239, 319] = 4000
    return d


@pytest.fixture()
def icvl_root(tmp_path):
    rng = np.random.default_rng(1)
    labels = np.round(rng.uniform([20, 20, 200], [300, 220, 500], (4, K, 3)), 4)
    seq = tmp_path / "Training" / "Depth" / "201403121135"
    seq.mkdir(parents=True)
    lines = []
    for i in range(4):
        rel = f"201403121135/image_{i:04d}.png"
        if i != 2:  # line 3 points at a file the release does not ship
            cv2.imwrite(str(tmp_path / "Training" / "Depth" / rel), _frame(1000 + i))
        lines.append(_line(rel, labels[i]))
    (tmp_path / "Training" / "labels.txt").write_text("".join(lines))
    for name, count in (("test_seq_1", 2), ("test_seq_2", 3)):
        folder = tmp_path / "Testing" / "Depth" / name
        folder.mkdir(parents=True)
        text = ""
        for i in range(count):
            cv2.imwrite(str(folder / f"image_{i:04d}.png"), _frame(300 + 10 * count + i))
            text += _line(f"{name}/image_{i:04d}.png", labels[i])
        (tmp_path / "Testing" / f"{name}.txt").write_text(text)
    return tmp_path, labels


def test_train_skips_and_counts_missing_files(icvl_root):
    root, labels = icvl_root
    reader = open_dataset("icvl", root, "train")
    assert len(reader) == 3
    assert reader.names == [f"201403121135/image_{i:04d}.png" for i in (0, 1, 3)]
    assert len(reader.skipped) == 1 and reader.skipped[0].startswith("1 of 4 label lines")
    assert "labels.txt, line 3" in reader.skipped[0]
    s = reader[2]
    assert s.load_depth()[50, 60] == 1003 and s.load_depth()[239, 319] == 4000
    np.testing.assert_allclose(s.joints_uvd, labels[3])
    u, v, d = labels[3].T
    np.testing.assert_allclose(s.joints_xyz, np.stack([(u - CX) * d / FX, (v - CY) * d / FY, d], -1))


def test_centre_file_covering_all_lines_is_indexed(icvl_root):
    root, _ = icvl_root
    centres = np.array([[1, 1, 300], [2, 2, 300], [3, 3, 300], [4, 4, 300]], float)
    np.savetxt(root / "c.txt", centres)
    reader = open_dataset("icvl", root, "train", centers=root / "c.txt")
    np.testing.assert_array_equal(reader.centers, centres[[0, 1, 3]])


def test_test_split_concatenates_both_sequences(icvl_root):
    root, labels = icvl_root
    reader = open_dataset("icvl", root, "test")
    assert len(reader) == 5
    assert reader.names[:3] == ["test_seq_1/image_0000.png", "test_seq_1/image_0001.png", "test_seq_2/image_0000.png"]
    assert reader[3].load_depth()[50, 60] == 331
    np.testing.assert_allclose(reader[4].joints_uvd, labels[2])


def test_short_line_names_file_and_line(icvl_root):
    root, _ = icvl_root
    with open(root / "Testing" / "test_seq_2.txt", "a") as f:
        f.write("test_seq_2/image_0009.png 1 2 3\n")
    with pytest.raises(ValueError, match=r"test_seq_2\.txt, line 4: expected a name and 48 numbers, got 4 fields"):
        open_dataset("icvl", root, "test")


def test_8_bit_png_is_named(icvl_root):
    root, _ = icvl_root
    cv2.imwrite(str(root / "Testing" / "Depth" / "test_seq_1" / "image_0000.png"), np.zeros((H, W), np.uint8))
    with pytest.raises(ValueError, match=r"image_0000\.png: expected a 16-bit single-channel depth PNG"):
        open_dataset("icvl", root, "test")[0].load_depth()
