"""What the one writer does to what is already at the path: a link is followed, a FIFO or a
character device is written through and stays what it was, a folder, socket or block device is
refused, and the temporaries a killed writer left are cleaned on the next write. Every special
file is made under the test's temp folder; nothing here touches a system device node."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import sys
import threading
import time

import pytest

from a2j.fileio import atomic_write, write_json_atomic


def test_a_symlink_is_followed_and_its_target_replaced(tmp_path):
    target = tmp_path / "real" / "metrics.json"
    target.parent.mkdir()
    target.write_text("old\n")
    link = tmp_path / "metrics.json"
    link.symlink_to(target)
    write_json_atomic(link, {"mean": 1.5})
    assert link.is_symlink() and os.readlink(link) == str(target)  # the link itself is kept
    assert target.read_text() == '{\n  "mean": 1.5\n}\n'
    assert sorted(p.name for p in target.parent.iterdir()) == ["metrics.json"]


def test_a_chain_of_relative_links_and_a_dangling_one(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "b").symlink_to("c.txt")  # dangling: the file it names is created
    (tmp_path / "a").symlink_to("d/b")
    with atomic_write(tmp_path / "a", "w") as f:
        f.write("x")
    assert (tmp_path / "d" / "c.txt").read_text() == "x"
    assert (tmp_path / "a").is_symlink() and (tmp_path / "d" / "b").is_symlink()


def test_a_fifo_is_written_through_and_stays_a_fifo(tmp_path):
    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    write_json_atomic(fifo, {"a": 1})
    reader.join(10)
    assert got == [b'{\n  "a": 1\n}\n']
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.fifo"]


def _node(path, minor: int):
    """A character device node of the kernel's memory driver (major 1) under the temp folder:
    minor 3 behaves as a null device, 7 as a full one. Skips where device nodes cannot be made."""
    try:
        os.mknod(path, 0o600 | stat.S_IFCHR, os.makedev(1, minor))
        with open(path, "rb"):
            pass
    except OSError as err:
        pytest.skip(f"cannot make a device node here: {err}")
    return path


def test_a_character_device_is_written_through_and_kept(tmp_path):
    null = _node(tmp_path / "null", 3)
    write_json_atomic(null, {"a": 1})
    assert stat.S_ISCHR(os.stat(null).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null"]


def test_a_full_device_is_an_enospc_naming_the_path(tmp_path):
    full = _node(tmp_path / "full", 7)
    with pytest.raises(OSError) as caught:
        write_json_atomic(full, {"a": 1})
    assert caught.value.errno == 28 and caught.value.filename == str(full)
    assert stat.S_ISCHR(os.stat(full).st_mode)


def test_a_socket_and_a_folder_are_refused(tmp_path):
    path = tmp_path / "s.sock"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
        with pytest.raises(ValueError, match=r"s\.sock: is a socket"):
            write_json_atomic(path, {})
    assert stat.S_ISSOCK(os.lstat(path).st_mode)
    with pytest.raises(IsADirectoryError):
        write_json_atomic(tmp_path, {})


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_killed_writers_temporaries_are_cleaned_a_live_ones_kept(tmp_path):
    dead = tmp_path / f".model.onnx.{_dead_pid()}.abc123.tmp"
    live = tmp_path / f".model.onnx.{os.getpid()}.zzz999.tmp"
    old = tmp_path / ".model.onnx.k2j3h4g5.tmp"      # unnamed (no PID), untouched for an hour
    fresh = tmp_path / ".model.onnx.q9w8e7r6.tmp"    # unnamed, just written: perhaps still in use
    other = tmp_path / f".other.onnx.{_dead_pid()}.abc123.tmp"  # another target's: not this write's business
    for p in (dead, live, old, fresh, other):
        p.write_bytes(b"partial")
    hour_ago = time.time() - 3600
    os.utime(old, (hour_ago, hour_ago))
    with atomic_write(tmp_path / "model.onnx") as f:
        f.write(b"new")
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([live.name, fresh.name, other.name, "model.onnx"])


def _family():
    """Each writer of a2j.fileio's family with a value and how to read it back."""
    import numpy as np
    import scipy.io

    from a2j.fileio import write_bytes, write_json, write_mat, write_npz, write_png, write_text

    image = (np.arange(12, dtype=np.uint16) * 4000).reshape(3, 4)
    return {
        "bytes": (lambda p: write_bytes(p, b"\x00ab"), lambda p: p.read_bytes() == b"\x00ab"),
        "text": (lambda p: write_text(p, "é\n"), lambda p: p.read_text("utf-8") == "é\n"),
        "json": (lambda p: write_json(p, {"k": [1, 2]}, key_per_line=True),
                 lambda p: p.read_text() == '{\n "k": [1, 2]\n}\n'),
        "png": (lambda p: write_png(p, image),
                lambda p: np.array_equal(__import__("cv2").imread(str(p), -1), image)),
        "mat": (lambda p: write_mat(p, {"x": np.eye(2)}),
                lambda p: np.array_equal(scipy.io.loadmat(p)["x"], np.eye(2))),
        "npz": (lambda p: write_npz(p, {"x": np.arange(3)}, compressed=True),
                lambda p: np.array_equal(np.load(p)["x"], np.arange(3))),
    }


@pytest.mark.parametrize("kind", ["bytes", "text", "json", "png", "mat", "npz"])
def test_every_writer_of_the_family_follows_links_and_leaves_no_temporary(kind, tmp_path):
    write, read_back = _family()[kind]
    target = tmp_path / "real" / "out.bin"
    target.parent.mkdir()
    target.write_bytes(b"old")
    link = tmp_path / "out.bin"
    link.symlink_to(target)
    write(link)
    assert link.is_symlink() and read_back(target)
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.bin"]


def test_a_failed_write_of_the_family_keeps_the_earlier_file(tmp_path, monkeypatch):
    import numpy as np

    from a2j.fileio import write_png

    path = tmp_path / "f.png"
    path.write_bytes(b"earlier")
    with pytest.raises(ValueError, match="f.png"):
        write_png(path, np.zeros((2, 2), np.float32))  # not a PNG pixel type: refused before writing
    assert path.read_bytes() == b"earlier"


def test_a_mat_file_has_the_same_bytes_every_time(tmp_path):
    import numpy as np

    from a2j.fileio import write_mat

    write_mat(tmp_path / "a.mat", {"x": np.arange(4.0)})
    time.sleep(1.1)  # scipy's own header holds the clock to the second
    write_mat(tmp_path / "b.mat", {"x": np.arange(4.0)})
    assert (tmp_path / "a.mat").read_bytes() == (tmp_path / "b.mat").read_bytes()
