"""A corpus of bad inputs through every command, as one table.

Each row runs ``a2j.cli.main(argv)`` in-process and checks what a user sees: the exit status
(2 bad input, 1 a failure of the machine), no traceback, the offending file (or flag) named on
stderr, and nothing left behind (no result, report, folder or temporary file).
"""

from __future__ import annotations

import errno
import json
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame, write_dataset
from a2j.evaluation.predictions import write_a2j_predictions, write_hands2017, write_uvd_txt
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")

S = 64  # crop side of the tiny test checkpoints


@dataclass
class WS:
    """Shared, read-only inputs of the corpus (built once per module)."""

    root: Path
    nyu_ckpt: Path
    icvl_ckpt: Path
    icvl: Path
    gt: Path
    pred: Path
    frame: Path


def _ckpt(path: Path, dataset: str) -> Path:
    spec = get_spec(dataset)
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, depth=not spec.is_2d, input_size=S)
    return save_checkpoint(path, model, metadata_for(spec, "resnet18", input_size=S))


def _icvl_uvd(n: int = 30) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.stack([rng.uniform(100, 220, (n, 16)), rng.uniform(60, 180, (n, 16)),
                     rng.uniform(300, 500, (n, 16))], axis=-1)


@pytest.fixture(scope="module")
def ws(tmp_path_factory) -> WS:
    root = tmp_path_factory.mktemp("corpus")
    icvl = root / "icvl"
    write_dataset("icvl", icvl, 2, split="test", progress=False)
    gt = _icvl_uvd()
    write_uvd_txt(root / "gt.txt", gt)
    write_uvd_txt(root / "pred.txt", gt + 2.0)
    frame = root / "frame.npy"
    np.save(frame, synth_frame(preset("nyu"), 0, "test", 0).depth)
    return WS(root, _ckpt(root / "nyu.safetensors", "nyu"), _ckpt(root / "icvl.safetensors", "icvl"),
              icvl, root / "gt.txt", root / "pred.txt", frame)


@dataclass
class Case:
    argv: list[str]
    named: str                       # must appear on stderr (the file or flag at fault)
    absent: list[Path] = field(default_factory=list)  # must not exist afterwards
    patch: Callable | None = None    # monkeypatch.setattr-style fault injection


def _write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


def _png(path: Path, width: int | None = None, height: int | None = None) -> Path:
    """A 16-bit depth PNG; ``width``/``height`` rewrite the IHDR fields (a damaged/hostile header)."""
    ok, data = cv2.imencode(".png", np.full((32, 32), 500, np.uint16))
    raw = bytearray(data.tobytes())
    if width is not None:
        raw[16:20] = width.to_bytes(4, "big")
        raw[20:24] = height.to_bytes(4, "big")
    return _write(path, bytes(raw))


def _lines(ws: WS) -> list[str]:
    return ws.pred.read_text().splitlines()


def _pred_with(t: Path, ws: WS, line: int, value: str) -> Path:
    lines = _lines(ws)
    tokens = lines[line].split()
    tokens[4] = value
    lines[line] = " ".join(tokens)
    return _write(t / "bad_pred.txt", "\n".join(lines) + "\n")


def _enospc(path_hint: str):
    def patch(mp):
        import a2j.fileio.atomic

        def replace(src, dst):
            raise OSError(errno.ENOSPC, "No space left on device")
        mp.setattr(a2j.fileio.atomic.os, "replace", replace)
    return patch


def _eacces(mp):
    import a2j.fileio.atomic

    def mkstemp(*args, dir=None, prefix="", suffix="", **kwargs):  # as the kernel names it: the temporary
        raise PermissionError(errno.EACCES, "Permission denied", str(Path(dir) / f"{prefix}x1y2{suffix}"))
    mp.setattr(a2j.fileio.atomic.tempfile, "mkstemp", mkstemp)


# ------------------------------------------------------------------------------------ the table
# id -> (expected exit status, builder(t, ws) -> Case)
CASES: dict[str, tuple[int, Callable[[Path, WS], Case]]] = {
    # ---- synth
    "synth/frames-0": (2, lambda t, ws: Case(["synth", "--dataset", "nyu", "--frames", "0", str(t / "s")],
                                             "frames=0", [t / "s"])),
    "synth/out-is-file": (2, lambda t, ws: Case(["synth", "--dataset", "nyu", "--frames", "1", "--quiet",
                                                 str(_write(t / "f.txt", "x"))], "f.txt")),
    "synth/out-under-file": (2, lambda t, ws: Case(["synth", "--dataset", "nyu", "--frames", "1", "--quiet",
                                                    str(_write(t / "f.txt", "x") / "s")], "f.txt")),
    "synth/unknown-dataset": (2, lambda t, ws: Case(["synth", "--dataset", "nyx", str(t / "s")], "nyx", [t / "s"])),
    # ---- data check / stats
    "data-check/root-missing": (2, lambda t, ws: Case(["data", "check", "--dataset", "icvl", "--data-root",
                                                       str(t / "nope"), "--no-progress"], "nope")),
    "data-check/root-is-file": (2, lambda t, ws: Case(["data", "check", "--dataset", "icvl", "--data-root",
                                                       str(_write(t / "r.txt", "x")), "--no-progress"], "r.txt")),
    "data-check/option-without-value": (2, lambda t, ws: Case(["data", "check", "--dataset", "icvl", "--data-root",
                                                               str(ws.icvl), "--option", "kinect", "--no-progress"],
                                                              "kinect")),
    "data-check/unknown-split": (2, lambda t, ws: Case(["data", "check", "--dataset", "icvl", "--data-root",
                                                        str(ws.icvl), "--split", "val", "--no-progress"], "val")),
    "data-check/short-o-gone": (2, lambda t, ws: Case(["data", "check", "--dataset", "icvl", "--data-root",
                                                       str(ws.icvl), "-o", "x=1"], "-o")),
    "data-stats/json-is-folder": (2, lambda t, ws: Case(["data", "stats", "--dataset", "icvl", "--split", "test",
                                                         "--data-root", str(ws.icvl), "--json", str(t),
                                                         "--no-progress"], str(t))),
    "data-stats/unknown-dataset": (2, lambda t, ws: Case(["data", "stats", "--dataset", "icvI", "--data-root",
                                                          str(ws.icvl), "--no-progress"], "icvI")),
    "data-stats/centers-garbage": (2, lambda t, ws: Case(["data", "stats", "--dataset", "icvl", "--split", "test",
                                                          "--data-root", str(ws.icvl), "--centers",
                                                          str(_write(t / "c.npy", b"\x93NUMPY garbage")),
                                                          "--no-progress"], "c.npy")),
    # ---- evaluate
    "evaluate/pred-missing": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(t / "p.txt"), str(ws.gt)],
                                                    "p.txt")),
    "evaluate/overflow-1e300": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl",
                                                       str(_pred_with(t, ws, 6, "1e300")), str(ws.gt),
                                                       "--json", str(t / "m.json")],
                                                      "bad_pred.txt: line 7", [t / "m.json"])),
    "evaluate/nan": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(_pred_with(t, ws, 2, "nan")),
                                            str(ws.gt), "--json", str(t / "m.json")], "bad_pred.txt: line 3",
                                           [t / "m.json"])),
    "evaluate/joint-count": (2, lambda t, ws: Case(["evaluate", "--dataset", "nyu", str(ws.pred), str(ws.gt)],
                                                   "gt.txt: line 1 has 48 numbers")),
    "evaluate/json-is-folder": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(ws.pred), str(ws.gt),
                                                       "--json", str(t)], str(t))),
    "evaluate/json-under-file": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(ws.pred), str(ws.gt),
                                                        "--json", str(_write(t / "f", "x") / "m.json")], "f")),
    "evaluate/binary-garbage": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl",
                                                       str(_write(t / "p.txt", bytes(range(256)))), str(ws.gt)],
                                                      "p.txt")),
    "evaluate/empty-file": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(_write(t / "p.txt", "")),
                                                   str(ws.gt)], "p.txt: file is empty")),
    "evaluate/comments-only": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl",
                                                      str(_write(t / "p.txt", "# a\n# b\n")), str(ws.gt)],
                                                     "p.txt: holds comment lines only")),
    "evaluate/decimal-comma": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl",
                                                      str(_pred_with(t, ws, 0, "1,5")), str(ws.gt)],
                                                     "bad_pred.txt: line 1, value 5: '1,5' is not a number")),
    "evaluate/hands2017-duplicate-frame": (2, lambda t, ws: Case(
        ["evaluate", "--dataset", "hands2017", str(_hands2017(t, duplicate=True)), str(_hands2017(t / "gt"))],
        "line 3: frame 'frame/images/image_D00000001.png' is listed twice (also line 1)")),
    "evaluate/npz-string-array": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(_npz(t, "strings")),
                                                         str(ws.gt)], "p.npz")),
    "evaluate/npz-zero-frames": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(_npz(t, "empty")),
                                                        str(ws.gt)], "p.npz")),
    "evaluate/mat-corrupt": (2, lambda t, ws: Case(["evaluate", "--dataset", "icvl",
                                                    str(_write(t / "p.mat", b"MATLAB 5.0 garbage" * 9)), str(ws.gt)],
                                                   "p.mat")),
    "evaluate/disk-full": (1, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(ws.pred), str(ws.gt),
                                                  "--json", str(t / "m.json")], "m.json: No space left on device",
                                                 [t / "m.json"], _enospc("m.json"))),
    "evaluate/permission": (1, lambda t, ws: Case(["evaluate", "--dataset", "icvl", str(ws.pred), str(ws.gt),
                                                   "--json", str(t / "m.json")],
                                                  "m.json: Permission denied (no file can be created in",
                                                  [t / "m.json"], _eacces)),
    # ---- compare
    "compare/overflow": (2, lambda t, ws: Case(["compare", "--dataset", "icvl", "--ground-truth", str(ws.gt),
                                                f"A={ws.pred}", f"B={_pred_with(t, ws, 4, '1e300')}",
                                                "--out", str(t / "rep")], "bad_pred.txt: line 5", [t / "rep"])),
    "compare/out-is-file": (2, lambda t, ws: Case(["compare", "--dataset", "icvl", "--ground-truth", str(ws.gt),
                                                   f"A={ws.pred}", "--out", str(_write(t / "rep", "x"))], "rep")),
    "compare/unknown-highlight": (2, lambda t, ws: Case(["compare", "--dataset", "icvl", "--ground-truth",
                                                         str(ws.gt), f"A={ws.pred}", "--highlight", "Z",
                                                         "--out", str(t / "rep")], "'Z'", [t / "rep"])),
    "compare/pred-missing": (2, lambda t, ws: Case(["compare", "--dataset", "icvl", "--ground-truth", str(ws.gt),
                                                    f"A={t / 'none.txt'}", "--out", str(t / "a" / "rep")],
                                                   "none.txt", [t / "a"])),
    "compare/disk-full": (1, lambda t, ws: Case(["compare", "--dataset", "icvl", "--ground-truth", str(ws.gt),
                                                 f"A={ws.pred}", "--out", str(t / "rep")],
                                                "No space left on device", [t / "rep"], _enospc("rep"))),
    # ---- predict
    "predict/out-is-file": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(ws.frame), "--out",
                                                   str(_write(t / "o", "x"))], "o")),
    "predict/out-under-file": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(ws.frame), "--out",
                                                      str(_write(t / "o", "x") / "r")], "o")),
    "predict/input-missing": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(t / "no.png"), "--out",
                                                     str(t / "r")], "no.png", [t / "r"])),
    "predict/png-oversized-header": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt),
                                                            str(_png(t / "big.png", 100000, 100000)),
                                                            "--out", str(t / "r")], "big.png", [t / "r"])),
    "predict/png-oversized-skip-bad": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt),
                                                              str(_png(t / "big.png", 70000, 70000)), "--skip-bad",
                                                              "--out", str(t / "r")], "big.png", [t / "r"])),
    "predict/onnx-corrupt": (2, lambda t, ws: Case(["predict", str(_write(t / "m.onnx", b"\x08\x07garbage")),
                                                    str(ws.frame), "--out", str(t / "r")], "m.onnx", [t / "r"])),
    "predict/npy-truncated": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt),
                                                     str(_write(t / "d.npy", ws.frame.read_bytes()[:500])),
                                                     "--out", str(t / "r")], "d.npy", [t / "r"])),
    "predict/npy-strings": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(_npy(t / "d.npy", "strings")),
                                                   "--out", str(t / "r")], "d.npy", [t / "r"])),
    "predict/npy-zero-frames": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(_npy(t / "d.npy", "empty")),
                                                       "--out", str(t / "r")], "d.npy", [t / "r"])),
    "predict/strip-1x5000": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(_npy(t / "strip.npy", "strip")),
                                                    "--out", str(t / "r")], "strip.npy", [t / "r"])),
    "predict/flat-frame": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(_npy(t / "flat.npy", "flat")),
                                                  "--out", str(t / "r")], "flat.npy", [t / "r"])),
    "predict/all-nan-frame": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(_npy(t / "nan.npy", "nan")),
                                                     "--out", str(t / "r")], "nan.npy", [t / "r"])),
    "predict/centers-count": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(ws.frame), "--centers",
                                                     str(_write(t / "c.txt", "1 2 500\n3 4 500\n")), "--out",
                                                     str(t / "r")], "c.txt", [t / "r"])),
    "predict/center-not-numbers": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(ws.frame), "--center",
                                                          "a,b,c", "--out", str(t / "r")], "--center", [t / "r"])),
    "predict/anchor-joint-unknown": (2, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(ws.frame),
                                                            "--anchor-joint", "tail", "--out", str(t / "r")],
                                                           "tail", [t / "r"])),
    "predict/checkpoint-missing": (2, lambda t, ws: Case(["predict", str(t / "m.safetensors"), str(ws.frame),
                                                          "--out", str(t / "r")], "m.safetensors", [t / "r"])),
    "predict/checkpoint-garbage": (2, lambda t, ws: Case(["predict", str(_write(t / "m.safetensors", b"\x01" * 64)),
                                                          str(ws.frame), "--out", str(t / "r")], "m.safetensors",
                                                         [t / "r"])),
    "predict/disk-full": (1, lambda t, ws: Case(["predict", str(ws.nyu_ckpt), str(ws.frame), "--no-overlay",
                                                 "--out", str(t / "r")], "No space left on device",
                                                [t / "r" / "frame.json", t / "r" / "predictions.csv"], _enospc("r"))),
    "predict/png-mode-gray-on-16-bit": (2, lambda t, ws: Case(
        ["predict", str(ws.nyu_ckpt), str(_png(t / "d.png")), "--png-mode", "gray", "--out", str(t / "r")],
        "d.png: --png-mode gray needs an 8-bit gray PNG, but this is a 16-bit PNG", [t / "r"])),
    "predict/npy-colour-image": (2, lambda t, ws: Case(
        ["predict", str(ws.nyu_ckpt), str(_npy(t / "rgb.npy", "hw3")), "--out", str(t / "r")],
        "rgb.npy: shape (48, 64, 3) looks like an (H, W, 3) colour image", [t / "r"])),
    "predict/text-named-npy": (2, lambda t, ws: Case(
        ["predict", str(ws.nyu_ckpt), str(_write(t / "notes.npy", "1 2 3\n")), "--out", str(t / "r")],
        "notes.npy: not a .npy file (no NumPy header", [t / "r"])),
    "predict/object-npy": (2, lambda t, ws: Case(
        ["predict", str(ws.nyu_ckpt), str(_npy(t / "obj.npy", "object")), "--out", str(t / "r")],
        "obj.npy: holds Python objects, not a numeric depth array", [t / "r"])),
    # ---- export
    "export/read-only-folder": (1, lambda t, ws: Case(
        ["export", str(ws.nyu_ckpt), "--out", str(t / "m.pt"), "--format", "torchscript"],
        "m.pt: Permission denied (no file can be created in", [t / "m.pt"], _eacces)),
    "export/out-is-folder": (2, lambda t, ws: Case(["export", str(ws.nyu_ckpt), str(t), "--format", "torchscript"],
                                                   str(t))),
    "export/onnx-wrong-suffix": (2, lambda t, ws: Case(["export", str(ws.nyu_ckpt), str(t / "m.pt"), "--format",
                                                        "onnx"], "m.pt", [t / "m.pt"])),
    "export/checkpoint-garbage": (2, lambda t, ws: Case(["export", str(_write(t / "c.safetensors", b"\x00" * 99)),
                                                         str(t / "m.pt"), "--format", "torchscript"],
                                                        "c.safetensors", [t / "m.pt"])),
    "export/checkpoint-missing": (2, lambda t, ws: Case(["export", str(t / "c.safetensors"), str(t / "m.pt"),
                                                         "--format", "torchscript"], "c.safetensors", [t / "m.pt"])),
    # ---- live (folder replay)
    "live/folder-without-path": (2, lambda t, ws: Case(["live", str(ws.nyu_ckpt), "--source", "folder"], "--path")),
    "live/path-missing": (2, lambda t, ws: Case(["live", str(ws.nyu_ckpt), "--source", "folder", "--path",
                                                 str(t / "frames")], "frames")),
    "live/save-is-file": (2, lambda t, ws: Case(["live", str(ws.nyu_ckpt), "--source", "folder", "--path",
                                                 str(ws.frame), "--save", str(_write(t / "s", "x"))], "s")),
    "live/no-usable-frame": (2, lambda t, ws: Case(["live", str(ws.nyu_ckpt), "--source", "folder", "--path",
                                                    str(_npy(t / "in" / "flat.npy", "flat")), "--save",
                                                    str(t / "overlays")], "no frame could be predicted",
                                                   [t / "overlays"])),
    # ---- benchmark data
    "benchmark-data/frames-0": (2, lambda t, ws: Case(["benchmark", "data", "--frames", "0"], "--frames")),
    "benchmark-data/json-is-folder": (2, lambda t, ws: Case(["benchmark", "data", "--frames", "1", "--repeats", "1",
                                                             "--json", str(t)], str(t))),
    "benchmark-data/unknown-dataset": (2, lambda t, ws: Case(["benchmark", "data", "--dataset", "nyx", "--frames",
                                                              "1"], "nyx")),
    # ---- test
    "test/data-root-missing": (2, lambda t, ws: Case(["test", "--dataset", "icvl", "--data-root", str(t / "none"),
                                                      "--checkpoint", str(ws.icvl_ckpt), "--out", str(t / "p.txt")],
                                                     "none", [t / "p.txt"])),
    "test/out-is-folder": (2, lambda t, ws: Case(["test", "--dataset", "icvl", "--data-root", str(ws.icvl),
                                                  "--checkpoint", str(ws.icvl_ckpt), "--out", str(t)], str(t))),
    "test/json-is-folder": (2, lambda t, ws: Case(["test", "--dataset", "icvl", "--data-root", str(ws.icvl),
                                                   "--checkpoint", str(ws.icvl_ckpt), "--out", str(t / "p.txt"),
                                                   "--json", str(t)], str(t), [t / "p.txt"])),
    "test/unknown-format": (2, lambda t, ws: Case(["test", "--dataset", "icvl", "--data-root", str(ws.icvl),
                                                   "--checkpoint", str(ws.icvl_ckpt), "--out", str(t / "p.txt"),
                                                   "--format", "xls"], "xls", [t / "p.txt"])),
    "test/truncated-frame-in-worker": (2, lambda t, ws: Case(["test", "--dataset", "icvl", "--data-root",
                                                              str(_truncated_icvl(t, ws)), "--checkpoint",
                                                              str(ws.icvl_ckpt), "--out", str(t / "p.txt"),
                                                              "--workers", "1", "--centers", str(t / "c.txt")],
                                                             "image_0000.png", [t / "p.txt"])),
    "test/metrics-json-gone": (2, lambda t, ws: Case(["test", "--dataset", "icvl", "--data-root", str(ws.icvl),
                                                      "--checkpoint", str(ws.icvl_ckpt), "--out", str(t / "p.txt"),
                                                      "--metrics-json", str(t / "m.json")], "--metrics-json",
                                                     [t / "p.txt", t / "m.json"])),
    # ---- convert-official
    "convert-official/missing": (2, lambda t, ws: Case(["convert-official", str(t / "N.pth"), str(t / "o.safetensors"),
                                                        "--dataset", "nyu"], "N.pth", [t / "o.safetensors"])),
    "convert-official/garbage": (2, lambda t, ws: Case(["convert-official", str(_write(t / "N.pth", b"\x80\x02}q")),
                                                        str(t / "o.safetensors"), "--dataset", "nyu"], "N.pth",
                                                       [t / "o.safetensors"])),
    "convert-official/already-a2j": (2, lambda t, ws: Case(["convert-official", str(ws.nyu_ckpt),
                                                            str(t / "o.safetensors"), "--dataset", "nyu"],
                                                           "nyu.safetensors", [t / "o.safetensors"])),
    "convert-official/out-is-folder": (2, lambda t, ws: Case(["convert-official", str(ws.nyu_ckpt), str(t),
                                                              "--dataset", "nyu"], str(t))),
    # ---- train (command-line level)
    "train/no-config": (2, lambda t, ws: Case(["train"], "--config")),
    "train/config-missing": (2, lambda t, ws: Case(["train", "--config", str(t / "my.yaml")], "my.yaml")),
    "train/unknown-override": (2, lambda t, ws: Case(["train", "--config", "nyu", "bogus.key=1", "--print-config"],
                                                     "bogus.key=1")),
    "train/resume-missing": (2, lambda t, ws: Case(["train", "--resume", str(t / "run")], "config.json", [t / "run"])),
    "train/run-dir-is-file": (2, lambda t, ws: Case(
        ["train", "--config", "nyu", "data.dataset=icvl", f"data.root={ws.icvl}", "model.pretrained=false",
         f"trainer.run_dir={_write(t / 'afile', 'x')}"], f"trainer.run_dir {t / 'afile'}: exists and is not a folder")),
}


def _hands2017(t: Path, duplicate: bool = False) -> Path:
    """HANDS2017 submission lines (21 joints, camera mm); ``duplicate``: frame 1 listed again on line 3."""
    rng = np.random.default_rng(1)
    xyz = np.stack([rng.uniform(-50, 50, (4, 21)), rng.uniform(-50, 50, (4, 21)), rng.uniform(400, 600, (4, 21))], -1)
    names = [f"frame/images/image_D{i:08d}.png" for i in (1, 2, 1 if duplicate else 3, 4)]
    path = t / "h17.txt"
    t.mkdir(parents=True, exist_ok=True)
    write_hands2017(path, xyz, names)
    return path


def _npz(t: Path, kind: str) -> Path:
    path = t / "p.npz"
    t.mkdir(parents=True, exist_ok=True)
    if kind == "strings":
        meta = json.dumps({"format": "a2j-predictions", "dataset": "icvl"})
        np.savez(path, uvd=np.full((30, 16, 3), "x"), metadata=np.asarray(meta))
    else:
        write_a2j_predictions(path, np.zeros((1, 16, 3)) + 300, dataset="icvl")
        meta = json.dumps({"format": "a2j-predictions", "dataset": "icvl"})
        np.savez(path, uvd=np.zeros((0, 16, 3)), metadata=np.asarray(meta))
    return path


def _npy(path: Path, kind: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        "strings": np.array([["a", "b"], ["c", "d"]]),
        "empty": np.zeros((0, 480, 640), np.float32),
        "strip": np.full((1, 5000), 600, np.float32),
        "flat": np.full((480, 640), 600, np.float32),
        "nan": np.full((480, 640), np.nan, np.float32),
        "hw3": np.full((48, 64, 3), 600, np.float32),
        "object": np.array([{"depth": 1}], dtype=object),
    }
    np.save(path, arrays[kind], allow_pickle=kind == "object")
    return path


def _truncated_icvl(t: Path, ws: WS) -> Path:
    """A copy of the ICVL test split whose first frame is cut in half; centres given, so that only the
    DataLoader worker reads the frame."""
    import shutil

    root = t / "icvl"
    shutil.copytree(ws.icvl, root)
    first = sorted((root / "Testing" / "Depth").rglob("*.png"))[0]
    first.write_bytes(first.read_bytes()[: len(first.read_bytes()) // 2])
    lines = [ln for ln in (root / "Testing").glob("*.txt")]
    n = sum(len(p.read_text().splitlines()) for p in lines)
    _write(t / "c.txt", "".join("160 120 400\n" for _ in range(n)))
    return root


@pytest.mark.parametrize("case_id", list(CASES))
def test_bad_input(case_id, ws, tmp_path, capsys, monkeypatch):
    code, build = CASES[case_id]
    t = tmp_path / "case"
    t.mkdir()
    case = build(t, ws)
    if case.patch is not None:
        case.patch(monkeypatch)
    got = main(case.argv)
    err = capsys.readouterr().err
    assert got == code, f"{case_id}: exit {got}, expected {code}; stderr:\n{err}"
    assert "Traceback" not in err, err
    assert case.named in err, f"{case_id}: {case.named!r} not named in:\n{err}"
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1, f"{case_id}: expected one error line:\n{err}"
    for path in case.absent:
        assert not path.exists(), f"{case_id}: {path} left behind"
    leftovers = [p for p in t.rglob("*") if p.name.endswith(".tmp")]
    assert not leftovers, f"{case_id}: temporary files left: {leftovers}"


def test_corpus_size():
    """The issue asks for at least 45 cases here (w9 and w10 add theirs in their own files)."""
    assert len(CASES) >= 45
    commands = {case_id.split("/")[0] for case_id in CASES}
    assert {"synth", "data-check", "data-stats", "evaluate", "compare", "predict", "export", "live",
            "benchmark-data", "test", "convert-official", "train"} <= commands


# ------------------------------------------------------------------------------ beyond the table
def test_real_full_disk_on_tmpfs(ws, tmp_path):
    """A real full disk (a 64 KiB tmpfs, where mounting is allowed): exit 1, the path named, nothing left."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        (mount / "fill").write_bytes(b"\0" * 60 * 1024)
        proc = subprocess.run([sys.executable, "-m", "a2j", "compare", "--dataset", "icvl", "--ground-truth",
                               str(ws.gt), f"A={ws.pred}", "--out", str(mount / "rep")],
                              capture_output=True, text=True)
        assert proc.returncode == 1, proc.stderr
        assert "Traceback" not in proc.stderr
        assert f"{mount / 'rep'}" in proc.stderr and "No space left on device" in proc.stderr
        assert sorted(p.name for p in mount.iterdir()) == ["fill"]
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


def test_torch_errors_keep_their_traceback(ws, tmp_path, monkeypatch):
    """A RuntimeError from inside torch is a bug (or the machine), not bad input: it is not hidden."""
    import a2j.inference.predictor as predictor

    def broken(*args, **kwargs):
        raise RuntimeError("mat1 and mat2 shapes cannot be multiplied (1x2 and 3x4)")
    monkeypatch.setattr(predictor.Predictor, "predict_batch", broken)
    with pytest.raises(RuntimeError, match="mat1 and mat2"):
        main(["predict", str(ws.nyu_ckpt), str(ws.frame), "--out", str(tmp_path / "r")])
    assert not (tmp_path / "r").exists()


def test_a_missing_module_of_a2j_itself_keeps_its_traceback(ws, tmp_path, monkeypatch):
    """A missing optional package is the machine (exit 1); a missing a2j module is a bug."""
    import a2j.inference.predictor as predictor

    def broken(*args, **kwargs):
        raise ModuleNotFoundError("No module named 'a2j.inference.gone'", name="a2j.inference.gone")
    monkeypatch.setattr(predictor.Predictor, "predict_batch", broken)
    with pytest.raises(ModuleNotFoundError, match="a2j.inference.gone"):
        main(["predict", str(ws.nyu_ckpt), str(ws.frame), "--out", str(tmp_path / "r")])


def test_skip_bad_skips_only_the_bad_frame(ws, tmp_path, capsys):
    """--skip-bad: an oversized PNG header (once a cv2 error) and an all-NaN frame are reported and
    skipped; the good frame is predicted, and no NaN reaches a file."""
    big = _png(tmp_path / "in" / "big.png", 70000, 70000)
    nan = _npy(tmp_path / "in" / "nan.npy", "nan")
    out = tmp_path / "r"
    assert main(["predict", str(ws.nyu_ckpt), str(big), str(nan), str(ws.frame), "--skip-bad", "--out",
                 str(out)]) == 0
    err = capsys.readouterr().err
    assert "big.png" in err and "nan.npy" in err and "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == ["frame.json", "frame.png", "predictions.csv"]
    record = json.loads((out / "frame.json").read_text())  # standard JSON: no NaN token
    assert np.isfinite(np.asarray(record["joints_uvd"], dtype=float)).all()


def test_nan_pixels_inside_the_crop_give_a_finite_pose(ws, tmp_path):
    """NaN pixels are "no measurement": a frame with a NaN patch on the hand gives finite joints, the
    same as with those pixels set to 0."""
    depth = np.load(ws.frame)
    v, u = np.nonzero(depth > 0)
    holed = depth.copy()
    holed[v[len(v) // 2] - 3: v[len(v) // 2] + 3, u[len(u) // 2] - 3: u[len(u) // 2] + 3] = np.nan
    zeroed = np.nan_to_num(holed, nan=0.0)
    np.save(tmp_path / "nan.npy", holed)
    np.save(tmp_path / "zero.npy", zeroed)
    assert main(["predict", str(ws.nyu_ckpt), str(tmp_path / "nan.npy"), str(tmp_path / "zero.npy"),
                 "--no-overlay", "--out", str(tmp_path / "r")]) == 0
    a = json.loads((tmp_path / "r" / "nan.json").read_text())["joints_uvd"]
    b = json.loads((tmp_path / "r" / "zero.json").read_text())["joints_uvd"]
    assert np.isfinite(a).all() and a == b


def test_result_names_never_collide(ws, tmp_path, capsys):
    """a.npy, a.png and a_2.npy: three results with three names (JSON files and CSV rows)."""
    import csv

    depth = np.load(ws.frame)
    folder = tmp_path / "in"
    folder.mkdir()
    np.save(folder / "a.npy", depth)
    cv2.imwrite(str(folder / "a.png"), depth.astype(np.uint16))
    np.save(folder / "a_2.npy", depth)
    out = tmp_path / "r"
    assert main(["predict", str(ws.nyu_ckpt), str(folder), "--no-overlay", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("*.json")) == ["a.npy.json", "a.png.json", "a_2.json"]
    with open(out / "predictions.csv") as f:
        assert sorted(row["name"] for row in csv.DictReader(f)) == ["a.npy", "a.png", "a_2"]


def test_result_names_scheme():
    """The naming levels: plain stem, then the extension, then the folder, then a number."""
    from a2j.data.frames import FrameRef
    from a2j.inference.outputs import result_names

    refs = [FrameRef(Path("x/a.png"), None, "a"), FrameRef(Path("y/a.png"), None, "a"),
            FrameRef(Path("x/a.npy"), None, "a"), FrameRef(Path("x/b.npy"), 3, "b_000003"),
            FrameRef(Path("x/b_000003.png"), None, "b_000003"), FrameRef(Path("x/c.png"), None, "c"),
            FrameRef(Path("x/C.npy"), None, "C")]
    assert result_names(refs) == ["x_a.png", "y_a.png", "a.npy", "b.npy_000003", "b_000003.png", "c.png", "C.npy"]


def test_text_files_with_commas_bom_and_comments_read_right(ws, tmp_path, capsys):
    """CSV-style lines, a UTF-8 byte-order mark and # comments: the same metrics as the plain file."""
    plain = tmp_path / "plain.json"
    assert main(["evaluate", "--dataset", "icvl", str(ws.pred), str(ws.gt), "--json", str(plain)]) == 0
    lines = _lines(ws)
    text = "\ufeff# predictions, exported from a spreadsheet\n" + "\n".join(
        ", ".join(ln.split()) if i % 2 else ln for i, ln in enumerate(lines)) + "\n"
    odd = _write(tmp_path / "odd.txt", text.encode("utf-8"))
    again = tmp_path / "odd.json"
    assert main(["evaluate", "--dataset", "icvl", str(odd), str(ws.gt), "--json", str(again)]) == 0
    assert json.loads(again.read_text()) == json.loads(plain.read_text())


def test_export_check_failure_writes_nothing(ws, tmp_path, monkeypatch, capsys):
    """An export that differs from PyTorch beyond --tolerance exits 1 and leaves no file."""
    import a2j.runtime.export as export

    monkeypatch.setattr(export, "check_export", lambda *a, **k: 3.5)
    out = tmp_path / "m.pt"
    assert main(["export", str(ws.nyu_ckpt), str(out), "--format", "torchscript"]) == 1
    err = capsys.readouterr().err
    assert "differs from PyTorch by 3.5" in err and str(out) in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("through_link", [False, True])
def test_a_rejected_export_keeps_what_out_held(ws, tmp_path, monkeypatch, through_link):
    """Checked first, replaced after: a rejected export leaves the earlier file (and a link to it) as it was,
    even with --overwrite; a passing one then replaces the link's target."""
    import a2j.runtime.export as export

    real = export.check_export
    earlier = tmp_path / "kept" / "model.onnx"
    earlier.parent.mkdir()
    earlier.write_bytes(b"OLD\n")
    out = tmp_path / "model.onnx"
    if through_link:
        out.symlink_to(earlier)
    else:
        out = earlier
    monkeypatch.setattr(export, "check_export", lambda *a, **k: 0.5)
    argv = ["export", str(ws.nyu_ckpt), "--out", str(out), "--format", "onnx", "--overwrite"]
    assert main([*argv, "--tolerance", "0"]) == 1
    assert earlier.read_bytes() == b"OLD\n" and out.exists()
    assert sorted(p.name for p in earlier.parent.iterdir()) == ["model.onnx"]  # no temporary left
    monkeypatch.setattr(export, "check_export", real)
    assert main(argv) == 0
    assert earlier.stat().st_size > 1000 and (out.is_symlink() == through_link)


def test_train_data_root_is_data_root_override(tmp_path, capsys):
    """`a2j train --data-root DIR` is shorthand for the override data.root=DIR."""
    assert main(["train", "--config", "nyu", "--data-root", str(tmp_path), "--print-config"]) == 0
    assert json.loads(capsys.readouterr().out)["data"]["root"] == str(tmp_path)


def test_old_positional_forms_still_read(ws, tmp_path, capsys):
    """`--out` is the documented flag; the older positional output (and the checkpoint of `a2j test`)
    still work, and giving both differently is refused."""
    assert main(["synth", "--dataset", "icvl", "--frames", "1", "--split", "test", "--quiet",
                 str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "a2j-synth.json").is_file()
    assert main(["synth", "--dataset", "icvl", "--frames", "1", "--quiet", str(tmp_path / "b"),
                 "--out", str(tmp_path / "c")]) == 2
    assert "--out given twice" in capsys.readouterr().err
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()


def test_offline_imagenet_weights_is_a_machine_failure(tmp_path, monkeypatch, capsys):
    """A RuntimeError raised from an OSError (no network for the ImageNet weights) exits 1 in one line."""
    import urllib.error

    from a2j import cli

    def offline(*args, **kwargs):
        try:
            raise urllib.error.URLError("no route to host")
        except OSError as err:
            raise RuntimeError("could not load the ImageNet weights resnet18-f37072fd.pth (offline)") from err
    args = cli.build_parser().parse_args(["predict", "x.safetensors", "y.png", "--out", str(tmp_path / "r")])
    args._run = offline  # the command's body fails as the backbone loader does offline
    monkeypatch.setattr(cli.argparse.ArgumentParser, "parse_known_args", lambda self, argv=None: (args, []))
    assert cli.main([]) == 1
    err = capsys.readouterr().err
    assert "resnet18-f37072fd.pth" in err and "Traceback" not in err
