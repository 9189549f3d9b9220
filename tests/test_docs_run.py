"""Every command of README.md and docs/*.md, run as a user would (bash, the installed ``a2j``), on
tiny rendered data in the docs' layouts, and every Python snippet (slow).

Each doc file runs top to bottom in a folder of its own holding what its commands name: the
datasets (``/data/nyu`` and ``$NYU`` are a rendered NYU folder here), checkpoints (``NYU.pth`` an
authors'-layout file with random weights, ``model.safetensors`` a small a2j one) and frames.
What a command may not do here is declared below, with why: changes that only make it small
(``EDIT``: fewer frames, a few steps), commands this machine cannot run (``SKIP``: a camera, GPUs,
a cluster, the network), and the reference files a command needs (``REFERENCE``). A command of
the docs that is neither run nor declared fails the suite, and so does a declaration whose
command the docs no longer hold. tests/test_docs_commands.py parses every command (fast).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import torch

from _docs import DOC_FILES, Command, blocks, commands

# ------------------------------------------------------------------------------------ what is run
# Measurement recipes (minutes to hours each, and their numbers are the point): parsed, not run.
PARSE_ONLY = {"docs/benchmarks.md": "benchmark recipes of minutes to hours; docs/benchmarks.md records what they gave"}

_TESTS = "the test suite itself (CI runs it; .ci/run runs it in a fresh venv)"
_GPUS = "needs several GPUs"
_CLUSTER = "needs a cluster (several nodes, or SLURM)"
SKIP = {
    "python3 -m venv .venv '&&' . .venv/bin/activate '&&' pip install torch==2.14.1 torchvision==0.29.1 -e . '&&' "
    "a2j demo --out a2j-demo": "the fresh-clone install and the 9-minute demo: measured by hand for the README; "
                               "tests/test_demo_cli.py runs a2j demo at a tiny size",
    "python3 -m venv .venv '&&' . .venv/bin/activate '&&' pip install -q torch==2.14.1 torchvision==0.29.1 -e "
    "'.[dev]' '&&' ruff check src tests '&&' lint-imports '&&' python -m pytest -q -n 2 -m 'not slow'": _TESTS,
    "a2j live model.safetensors --source realsense --backend auto": "needs an Intel RealSense camera",
    "a2j live model.safetensors --source realsense --save overlays/": "needs an Intel RealSense camera",
    "a2j live my_hands.onnx --source realsense --show": "needs an Intel RealSense camera and a display",
    "a2j live my_hands.onnx --source k4a --rerun": "needs an Azure Kinect / Orbbec Femto camera",
    "a2j train --config my_hands.yaml trainer.devices=2 trainer.strategy=ddp": _GPUS,
    "a2j train --config nyu data.root=/data/nyu trainer.precision=16-mixed": "16-bit mixed precision needs a GPU",
    "a2j train --config nyu data.root=/data/nyu trainer.devices=4 trainer.strategy=ddp data.batch_size=16": _GPUS,
    "a2j train --config nyu data.packed=/data/nyu-pack trainer.devices=8 trainer.strategy=ddp data.num_workers=2":
        _GPUS,
    "pip install 'a2j[openvino]'": "installs packages (CI's environment has them)",
}
SKIP_PREFIX = {"torchrun": _CLUSTER, "srun": _CLUSTER, "aws": "needs an S3 bucket"}

# Only to make a command small or point it at a stand-in: the command as written otherwise.
TINY_TRAIN = ("model.backbone=resnet18 model.pretrained=false model.input_size=64 data.batch_size=2 "
              "data.num_workers=0 trainer.max_steps=2 trainer.progress_bar=false")
EDIT: dict[str, dict] = {
    # every runtime of an R-50 takes 9 minutes here: two of them (tests/test_benchmark_model_json.py runs all)
    "a2j benchmark model --backbones resnet50 --sizes 176 --batches 1": {
        "append": "--iters 1 --warmup 1 --eval-crops 2 --backends torch,onnxruntime"},
    "a2j benchmark data --dataset nyu": {"append": "--frames 6 --repeats 1"},
    # nine tiny trainings take a minute: one fold here (tests/test_crossval_msra.py runs all nine)
    "a2j folds --config msra --data-root /data/msra --out runs/msra-folds": {"append": "--folds 0"},
    "a2j evaluate --dataset nyu ICCV19_NYU_A2J.txt nyu_keypointsUVD_test.mat --json nyu.json": {"expect": "8.610 mm"},
    "a2j evaluate --dataset itop-side predictions_A2J_resultUVD.mat itop_side_keypoints3D_test.mat": {
        "expect": "88.02"},
    # alternatives to a run made earlier on the page, into the same run folder: that run is moved aside
    "a2j train --config my_hands.yaml": {"fresh": "runs/my_hands"},
    "a2j train --config nyu data.packed=/data/nyu-pack": {"fresh": "runs/nyu"},
    # a two-step training validates never, so it exports last.safetensors and no best one
    "a2j test --data-root data/synth-nyu --checkpoint runs/det/best.safetensors --centers det_test.txt --out det.txt": {
        "replace": [("runs/det/best.safetensors", "runs/det/last.safetensors")]},
    "R=../shared/reference": {"replace": [("../shared/reference", "$A2J_REFERENCE")]},
    "a2j compare --dataset nyu --ground-truth '$R/nyu/groundtruth_uvd.txt' '$R/nyu/predictions/*.txt' --highlight "
    "A2J --out report_nyu": {"expect": "report_nyu/report.md"},
}
# The commands that need ../shared/reference (skipped, named, when it is absent).
REFERENCE = ("ICCV19_NYU_A2J.txt", "predictions_A2J_resultUVD.mat", "groundtruth_uvd.txt", "$R")
# Paths of the docs that name a user's dataset folder: here the rendered stand-ins.
PATHS = [("/data/nyu_hand_dataset_v2", "nyu"), ("/data/nyu-pack", "nyu-pack"), ("/data/nyu", "nyu"),
         ("/data/my_hands", "my_hands"), ("/data/icvl", "icvl"), ("/data/itop", "itop"), ("/data/k2hpd", "k2hpd"),
         ("/data/hands2017", "hands2017"), ("/data/msra", "msra")]


@dataclass
class Plan:
    command: Command
    run: str | None       # the bash line to run, None when skipped
    why: str = ""         # why it is skipped or changed
    expect: str = ""      # printed when it succeeds
    fresh: str = ""       # a run folder of an earlier alternative, moved aside first
    needs_reference: bool = False
    notes: list[str] = field(default_factory=list)


def plan(command: Command) -> Plan:
    code = command.code
    if code in SKIP:
        return Plan(command, None, SKIP[code])
    if command.words[0] in SKIP_PREFIX:
        return Plan(command, None, SKIP_PREFIX[command.words[0]])
    edit = EDIT.get(code, {})
    line = command.shell
    for a, b in [*PATHS, *edit.get("replace", [])]:
        line = line.replace(a, b)
    argv = command.a2j_argv() or []
    if argv[:1] in (["train"], ["folds"]) and "--list-presets" not in argv and "--print-config" not in argv:
        line += " " + TINY_TRAIN
    if argv[:1] == ["synth"]:  # fewer frames of the same layout
        line = re.sub(r"--frames \d+", "--frames 3", re.sub(r"--test-frames \d+", "--test-frames 2", line))
    if edit.get("append"):
        line += " " + edit["append"]
    return Plan(command, line, expect=edit.get("expect", ""), fresh=edit.get("fresh", ""),
                needs_reference=any(r in code for r in REFERENCE))


def test_every_declaration_names_a_command_of_the_docs():
    codes = {c.code for f in DOC_FILES for c in commands(f)}
    stale = sorted(k for k in [*SKIP, *EDIT] if k not in codes)
    assert stale == [], f"declared but no longer in the docs: {stale}"


# ------------------------------------------------------------------------------------- the inputs
@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The datasets, checkpoints and frames the docs name, made once."""
    from a2j.checkpoint import metadata_for, save_checkpoint
    from a2j.data.specs import get_spec
    from a2j.data.synth import write_dataset
    from a2j.models import a2j_resnet18
    from test_official_checkpoint import official_state_dict

    root = tmp_path_factory.mktemp("docs-inputs")
    for name in ("nyu", "icvl", "itop-side", "itop-top", "k2hpd", "hands2017"):
        write_dataset(name, root / name, frames=4, test_frames=2, seed=0, progress=False)
    write_dataset("msra", root / "msra", frames=16, test_frames=2, seed=0, progress=False)  # 2 frames a subject
    write_dataset("custom", root / "my_hands", frames=6, test_frames=2, seed=0, progress=False)
    itop = root / "itop"  # one ITOP folder holds both views, as the dataset ships
    shutil.copytree(root / "itop-side", itop)
    for f in (root / "itop-top").iterdir():
        if f.name != "a2j-synth.json":
            shutil.copy(f, itop / f.name)
    frames = root / "my_frames"
    frames.mkdir()
    for i, f in enumerate(sorted((root / "nyu" / "test").glob("depth_1_*.png"))[:2]):
        shutil.copy(f, frames / f"frame{i}.png")
    ckpts = root / "ckpt"
    ckpts.mkdir()
    for file, (k, depth) in {"NYU.pth": (14, True), "ITOP_side.pth": (15, True), "K2HPD.pth": (19, False),
                             "HANDS2017.pth": (21, True)}.items():
        torch.save(official_state_dict(k, depth=depth, seed=1), ckpts / file)
    torch.manual_seed(0)
    for name in ("nyu", "icvl", "itop-side", "itop-top", "k2hpd", "hands2017"):
        spec = get_spec(name)
        model = a2j_resnet18(num_joints=spec.num_joints, depth=not spec.is_2d, input_size=64)
        save_checkpoint(ckpts / f"{name}.safetensors", model, metadata_for(spec, "resnet18", input_size=64))
    return root


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        dst.symlink_to(src, target_is_directory=True)  # read only by the commands
    else:
        os.link(src, dst)  # a2j replaces files by rename: the shared inode is never written


def workspace(inputs: Path, folder: Path, reference: Path | None, doc: str = "") -> dict[str, str]:
    """``folder`` with what the docs name (for ``doc``); returns the environment the commands run in."""
    folder.mkdir()
    for name in ("nyu", "icvl", "itop", "k2hpd", "hands2017", "msra", "my_hands", "my_frames"):
        _link(inputs / name, folder / name)
    _link(inputs / "my_frames", folder / "recordings")
    c = inputs / "ckpt"
    for file in ("NYU.pth", "ITOP_side.pth", "K2HPD.pth", "HANDS2017.pth"):
        _link(c / file, folder / file)
    for file in ("model.safetensors", "nyu.safetensors", "a2j-demo/a2j_demo.safetensors"):
        _link(c / "nyu.safetensors", folder / file)
    for name in ("nyu", "icvl", "itop-side", "itop-top", "k2hpd", "hands2017"):
        _link(c / f"{name}.safetensors", folder / "runs" / name / "best.safetensors")
    for f in ("nyu/nyu_center_test.mat", "itop/itop_side_bndbox_test.mat", "k2hpd/k2hpd_bndbox_test.mat"):
        _link(inputs / f, folder / Path(f).name)
    if doc != "docs/custom_data.md":  # there `a2j test` writes it, and refuses to replace one
        rows = [line.split() for line in (inputs / "my_hands" / "test.txt").read_text().splitlines()
                if line[:1] != "#"]
        (folder / "my_hands_test.txt").write_text("".join(" ".join(r[1:]) + "\n" for r in rows))  # a2j test's format
    if reference is not None:  # copies: no command may ever write into ../shared/reference
        for src, dst in (("nyu/predictions/ICCV19_NYU_A2J.txt", "ICCV19_NYU_A2J.txt"),
                         ("nyu/nyu_keypointsUVD_test.mat", "nyu_keypointsUVD_test.mat"),
                         ("itop_side/predictions_A2J_resultUVD.mat", "predictions_A2J_resultUVD.mat"),
                         ("itop_side/itop_side_keypoints3D_test.mat", "itop_side_keypoints3D_test.mat"),
                         ("icvl/groundtruth_uvd.txt", "groundtruth_uvd.txt"), ("icvl/predictions", "predictions"),
                         ("icvl/predictions/ICCV19_ICVL_A2J.txt", "mine.txt")):
            (shutil.copytree if (reference / src).is_dir() else shutil.copy)(reference / src, folder / dst)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
               NYU="nyu", ICVL="icvl", ITOP="itop", K2HPD="k2hpd", H17="hands2017",
               TORCH_HOME=str(folder / "torch"), OMP_NUM_THREADS="1", A2J_REFERENCE=str(reference or ""))
    return env


def _reference() -> Path | None:
    from conftest import _reference_dir

    path = _reference_dir()
    return path if path.is_dir() else None


# ---------------------------------------------------------------------------------------- commands
RUN_FILES = [f for f in DOC_FILES
             if f not in PARSE_ONLY and any(not c.synopsis and plan(c).run is not None for c in commands(f))]


@pytest.mark.slow
@pytest.mark.parametrize("doc", RUN_FILES)
def test_doc_commands_run(doc, inputs, tmp_path):
    reference = _reference()
    folder = tmp_path / "ws"
    env = workspace(inputs, folder, reference, doc)
    if doc == "docs/training.md":  # its channels-last line trains on "a folder of a2j synth"
        _link(inputs / "nyu", folder / "data" / "synth-nyu")
    for yaml in (b for f in DOC_FILES for b in blocks(f) if b.lang == "yaml"):
        name = re.match(r"# (\S+\.yaml)", yaml.text)
        if name:
            (folder / name.group(1)).write_text(yaml.text)
    ran, skipped, times = 0, [], []
    before = sorted(reference.rglob("*")) if reference is not None else []
    for p in map(plan, commands(doc)):
        if p.command.synopsis:
            continue  # not runnable: its flags are checked by test_docs_commands.py
        if p.run is None or (p.needs_reference and reference is None):
            skipped.append(f"{p.command.where}: {p.why or 'needs ../shared/reference'}")
            continue
        # one shell per doc line; R= lines set what the next lines of the block use
        prefix = "".join(f"{q.run}; " for q in map(plan, commands(doc)) if q.run and q.run.startswith("R="))
        if p.fresh and (folder / p.fresh).exists():
            (folder / p.fresh).rename(folder / f"{p.fresh}-earlier-{ran}")
        # an output file the workspace (or an earlier line) already holds is moved aside, as on a user's
        # machine that runs the line the first time: a2j refuses to replace it without --overwrite
        words = p.command.a2j_argv() or []
        for flag, value in zip(words, words[1:], strict=False):
            if flag in ("--out", "--json", "--jsonl") and "--overwrite" not in words and (folder / value).is_file():
                (folder / value).rename(folder / f"{value}-earlier-{ran}")
        start = time.perf_counter()
        done = subprocess.run(["bash", "-c", prefix + p.run], cwd=folder, env=env, capture_output=True, text=True,
                              timeout=900)
        times.append(f"{time.perf_counter() - start:.0f} s {p.command.where}")
        out = done.stdout + done.stderr
        assert done.returncode == 0, f"{p.command.where}: `{p.run}` exited {done.returncode}:\n{out[-3000:]}"
        assert "Traceback" not in out, f"{p.command.where}: `{p.run}`:\n{out[-3000:]}"
        assert p.expect in out, f"{p.command.where}: `{p.run}` did not print {p.expect!r}:\n{out[-2000:]}"
        ran += 1
    assert (sorted(reference.rglob("*")) if reference is not None else []) == before, "../shared/reference changed"
    print(f"{doc}: {ran} commands ran ({', '.join(times)}); not run here: " + ("; ".join(skipped) or "none"))
    assert ran > 0


# ---------------------------------------------------------------------------------------- snippets
def _blob(center=(320, 240), depth=550.0) -> np.ndarray:
    """A 640 x 480 frame in mm with a hand-sized blob in front of a wall."""
    v, u = np.mgrid[:480, :640]
    r = np.hypot(u - center[0], v - center[1])
    return np.where(r < 45, depth - 20 * np.cos(np.minimum(r, 45) / 45 * np.pi / 2), 1500.0).astype(np.float32)


def _givens(folder: Path) -> dict:
    """What the snippets take as given (their prose names them): inputs of the right shapes."""
    from a2j.data.readers import open_dataset

    reader = open_dataset("nyu", folder / "nyu", split="test")
    gt = np.asarray(reader.joints_uvd, np.float64)
    depth = _blob()
    return {"crop": torch.zeros(2, 1, 176, 176), "depth": depth, "frames": [depth, _blob((300, 250))],
            "centers": [(320, 240, 550), (300, 250, 550)], "gt_uvd": gt, "pred_uvd": gt + 1.5}


SNIPPETS = [b for f in DOC_FILES for b in blocks(f) if b.lang == "python"]
SNIPPET_EDITS = {  # the same snippets, small or pointed at the workspace
    "docs/datasets.md": [("/data/nyu_hand_dataset_v2", "nyu")],
    "docs/synthetic.md": [("frames=300, test_frames=100", "frames=3, test_frames=2")],
}


@pytest.mark.slow
@pytest.mark.parametrize("block", SNIPPETS, ids=[f"{b.file}:{b.line}" for b in SNIPPETS])
def test_python_snippet_runs(block, inputs, tmp_path, monkeypatch):
    import torchvision

    from a2j.models.backbone import resolve_weights
    from a2j.models.weights import A2J_ResNet50_Weights

    folder = tmp_path / "ws"
    env = workspace(inputs, folder, _reference())
    monkeypatch.chdir(folder)
    monkeypatch.setenv("TORCH_HOME", env["TORCH_HOME"])
    hub = Path(env["TORCH_HOME"]) / "hub" / "checkpoints"
    hub.mkdir(parents=True)
    # stand-ins for the two downloads the README snippet names: ImageNet's ResNet-50 and the authors' NYU.pth
    url = resolve_weights("resnet50", "imagenet").url
    torch.save(torchvision.models.resnet50().state_dict(), hub / url.rsplit("/", 1)[1])
    os.link(folder / "NYU.pth", hub / A2J_ResNet50_Weights.NYU.meta["file_name"])
    text = block.text
    for a, b in SNIPPET_EDITS.get(block.file, []):
        assert a in text, f"{block.file}: the snippet no longer holds {a!r}"
        text = text.replace(a, b)
    exec(compile(text, f"{block.file}:{block.line}", "exec"), _givens(folder))
