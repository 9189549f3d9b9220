"""The runners of A2J (forward pass + decoding on a batch of crops), one for every backend of
:mod:`a2j.runtime.registry`: what ``a2j.Predictor`` (predict, test, live), ``a2j benchmark model``,
``a2j benchmark accuracy`` and ``--backend auto``'s probe run (:class:`a2j.runtime.runner.Runner`).

:func:`build_runner` builds a backend for a PyTorch model; :func:`file_runner` runs an exported
file (ONNX, TorchScript, OpenVINO IR) as written; :func:`fastest_runner` is ``--backend auto``.
:func:`open_runner` is the one way from a model file to a runner (the file's own backend,
:func:`backend_for`, a named one, or the fastest), which ``a2j.Predictor`` and so every command takes.

``--backend auto``: a short probe, run every time (nothing is cached): each candidate — torch eager
float32, ONNX Runtime float32, OpenVINO float32 and, where the CPU computes it natively, OpenVINO
bfloat16 — is built for the checkpoint, run on ``frames`` rendered frames of its dataset, compared
with eager float32 (:func:`a2j.runtime.accuracy.joint_change`) and timed at batch 1 (median of a few
runs, the candidates taking turns). The fastest candidate that keeps the accuracy rule
(:class:`a2j.runtime.accuracy.AccuracyRule`, the one ``a2j export`` applies, on the same labelled
rendered frames) wins; the choice and the reasons (the figure that refused a candidate) are
printed. int8 is not probed (the mixed recipe takes a minute or more): export an int8 file with
``a2j export --precision int8``, which applies the same rule, and run that file.
"""

from __future__ import annotations

import copy
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from a2j.checkpoint import load_checkpoint
from a2j.checkpoint.exported import read_exported
from a2j.checkpoint.kinds import ModelFile, open_model_file
from a2j.checkpoint.metadata import Metadata, preprocessing_of, spec_from_metadata
from a2j.data.specs import DATASETS, DatasetSpec
from a2j.runtime.accuracy import AccuracyRule, joint_change
from a2j.runtime.evalset import EvalSet, synthetic_crops, synthetic_eval_set
from a2j.runtime.export import DeployedA2J, complete_outputs, export_onnx, onnx_outputs, onnx_session, quantize_onnx
from a2j.runtime.lowprec import export_checked
from a2j.runtime.openvino import OpenVINORunner, cpu_has_bf16, nncf_module, quantize_int8
from a2j.runtime.registry import CHOICES, CPU_BACKENDS, NATIVE, OPENVINO_BACKENDS, PROBED, RULE_FRAMES, backend_info
from a2j.runtime.runner import Outputs, Runner, interleaved_ms, run_batched

__all__ = ["Runner", "build_runner", "file_runner", "available_cpu_backends", "fastest_runner", "backend_for",
           "open_runner"]


def available_cpu_backends() -> tuple[str, ...]:
    """The CPU backends this installation can run (OpenVINO ones when ``openvino`` and ``nncf`` import;
    bf16 where the CPU computes it natively)."""
    try:
        nncf_module()
        import openvino  # noqa: F401 - the optional extra a2j[openvino]
    except ImportError:
        return CPU_BACKENDS
    return CPU_BACKENDS + tuple(b for b in OPENVINO_BACKENDS if b != "openvino-bf16" or cpu_has_bf16())


def _eager(model: nn.Module, channels_last: bool = False, threads: int | None = None,
           device: torch.device | str = "cpu") -> Callable[[np.ndarray], Outputs]:
    wrapper = DeployedA2J(copy.deepcopy(model)).eval()
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    wrapper = wrapper.to(device=device, memory_format=fmt)

    def run(crops: np.ndarray) -> Outputs:
        # with the thread count the other runtimes get, or a comparison would compare unlike things;
        # the caller's count is restored, and nothing is set when the two agree (the benchmark's case)
        before = torch.get_num_threads()
        switch = bool(threads) and threads != before
        if switch:
            torch.set_num_threads(threads)
        try:
            with torch.inference_mode():
                outs = wrapper(torch.from_numpy(crops).to(device).contiguous(memory_format=fmt))
        finally:
            if switch:
                torch.set_num_threads(before)
        return complete_outputs([t.float().cpu().numpy() for t in outs])

    return run


def _torchscript(model: nn.Module, input_size: int) -> Callable[[np.ndarray], Outputs]:
    wrapper = DeployedA2J(copy.deepcopy(model)).eval()
    example = torch.zeros(2, 1, input_size, input_size)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit deprecation notices
        traced = torch.jit.trace(wrapper, example, check_trace=False)
        # freeze folds BatchNorm into the convolutions; optimize_for_inference picks oneDNN kernels
        module = torch.jit.optimize_for_inference(torch.jit.freeze(traced.eval()))

    def run(crops: np.ndarray) -> Outputs:
        with torch.no_grad():
            outs = module(torch.from_numpy(crops))
        return complete_outputs([t.numpy() for t in outs])

    return run


def _onnxruntime(path: Path, threads: int | None, device: str = "cpu") -> Callable[[np.ndarray], Outputs]:
    providers = ["CUDAExecutionProvider", "CPUExecutionProvider"] if device == "cuda" else None
    return onnx_outputs(onnx_session(path, threads=threads, providers=providers))


def _cuda(model: nn.Module, dtype: torch.dtype | None, graphs: bool) -> Callable[[np.ndarray], Outputs]:
    device = torch.device("cuda")
    wrapper = DeployedA2J(copy.deepcopy(model)).eval().to(device)

    def forward(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        with torch.autocast("cuda", dtype=dtype, enabled=dtype is not None):
            outs = wrapper(x)
        return tuple(t.float() for t in outs)

    def to_numpy(out: tuple[torch.Tensor, ...]) -> Outputs:
        return complete_outputs([t.cpu().numpy() for t in out])  # .cpu() synchronises

    if not graphs:
        def run(crops: np.ndarray) -> Outputs:
            with torch.inference_mode():
                return to_numpy(forward(torch.from_numpy(crops).to(device, non_blocking=True)))

        return run

    captured: dict[tuple[int, ...], tuple[torch.cuda.CUDAGraph, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]] = {}

    def capture(shape: tuple[int, ...]):
        static_in = torch.zeros(shape, device=device)
        stream = torch.cuda.Stream()
        stream.wait_stream(torch.cuda.current_stream())
        with torch.inference_mode(), torch.cuda.stream(stream):
            for _ in range(3):  # warm-up on a side stream, as CUDA graph capture requires
                forward(static_in)
        torch.cuda.current_stream().wait_stream(stream)
        graph = torch.cuda.CUDAGraph()
        with torch.inference_mode(), torch.cuda.graph(graph):
            static_out = forward(static_in)
        return graph, static_in, static_out

    def run(crops: np.ndarray) -> Outputs:
        if crops.shape not in captured:
            captured[crops.shape] = capture(crops.shape)
        graph, static_in, static_out = captured[crops.shape]
        static_in.copy_(torch.from_numpy(crops).to(device, non_blocking=True))
        graph.replay()
        return to_numpy(static_out)

    return run


def _crops_of(frames: EvalSet | np.ndarray) -> np.ndarray:
    """The crops (N, 1, S, S) of labelled frames, or the crops themselves."""
    return frames.crops if isinstance(frames, EvalSet) else frames


def _openvino(backend: str, model: nn.Module, fp32: Path, threads: int | None,
              calibration: Callable[[], EvalSet | np.ndarray],
              spec: DatasetSpec | None) -> Callable[[np.ndarray], Outputs]:
    import openvino as ov  # the optional extra a2j[openvino]

    ir = ov.convert_model(str(fp32))
    if backend in ("openvino", "openvino-bf16"):
        return OpenVINORunner(ir, precision="bf16" if backend == "openvino-bf16" else "f32", threads=threads)
    frames = calibration()  # rendered only for the int8 backends
    if backend == "openvino-int8-all":
        return OpenVINORunner(quantize_int8(ir, _crops_of(frames)), threads=threads)
    if not isinstance(frames, EvalSet) or spec is None:
        raise ValueError("openvino-int8-ac needs labelled calibration frames (an EvalSet) and the dataset spec")
    reference = _eager(model)(frames.crops)[0]
    quiet = lambda _: None  # noqa: E731 - NNCF logs its own progress
    return OpenVINORunner(quantize_int8(ir, frames, accuracy_control=True, reference=reference, spec=spec, log=quiet),
                          threads=threads)


def _checked_int8(backend: str, model: nn.Module, metadata: dict, workdir: Path, threads: int | None,
                  calibration: EvalSet | np.ndarray | int, spec: DatasetSpec | None,
                  log: Callable[[str], None]) -> Callable[[np.ndarray], Outputs]:
    """The file ``a2j export --precision int8`` writes (the mixed recipe, judged by the default rule on
    rendered frames), run as written; AccuracyRuleError when the recipe cannot keep the rule.
    ``calibration``: rendered frames (an EvalSet), or how many to render."""
    spec = spec or spec_from_metadata(metadata)
    if not isinstance(calibration, EvalSet):
        count = calibration if isinstance(calibration, int) else len(calibration)
        calibration = synthetic_eval_set(spec, count, seed=1, mode=preprocessing_of(metadata))
    fmt, suffix = ("openvino", ".xml") if backend.startswith("openvino") else ("onnx", ".onnx")
    frames = synthetic_eval_set(spec, RULE_FRAMES, seed=2, mode=preprocessing_of(metadata))
    out = export_checked(model, metadata, workdir / f"mixed-int8{suffix}", fmt=fmt, frames=frames,
                         calibration=calibration, threads=threads, log=log)[0]
    return file_runner(open_model_file(out), threads=threads)[0].outputs


def build_runner(backend: str, model: nn.Module, metadata: dict, *, workdir: Path | None = None,
                 threads: int | None = None, calibration: np.ndarray | EvalSet | int = 32,
                 spec: DatasetSpec | None = None, device: torch.device | str = "cpu",
                 log: Callable[[str], None] = print) -> Runner:
    """Build backend ``backend`` (a name of :mod:`a2j.runtime.registry`) for ``model``.

    ONNX files go to ``workdir`` (exported once per model; needed by the ONNX Runtime and OpenVINO
    backends). ``calibration``: crops (N, 1, S, S) calibrating the int8 ranges, labelled rendered
    frames (an ``EvalSet``: needed by ``openvino-int8-ac`` with ``spec``), or a number of rendered
    crops. ``device``: where "torch" runs (CPU or a CUDA device). The mixed-recipe int8 backends
    (``openvino-int8``, ``onnxruntime-int8``) run the checked export's file, reporting through ``log``.
    """
    info = backend_info(backend)
    size = int(metadata["input_size"])

    def calibration_set() -> np.ndarray | EvalSet:
        if isinstance(calibration, int):  # rendered frames of the model's dataset where a2j.data.synth has it
            dataset = metadata.get("dataset")
            return synthetic_crops(calibration, size, seed=1, dataset=dataset if dataset in DATASETS else "icvl")
        return calibration

    if backend == "torch":
        device = torch.device(device)
        return Runner(backend, _eager(model, threads=threads, device=device), device=device.type)
    if backend == "channels_last":
        return Runner(backend, _eager(model, channels_last=True, threads=threads))
    if backend == "torchscript":
        return Runner(backend, _torchscript(model, size))
    if info.extra in ("onnx", "openvino"):
        if workdir is None:
            raise ValueError(f"backend {backend} converts the model through ONNX: pass workdir=")
        fp32 = workdir / "model.onnx"
        if not fp32.exists():
            export_onnx(model, metadata, fp32)
        if backend in ("openvino-int8", "onnxruntime-int8"):
            return Runner(backend, _checked_int8(backend, model, metadata, workdir, threads, calibration, spec, log))
        if backend in OPENVINO_BACKENDS:
            return Runner(backend, _openvino(backend, model, fp32, threads, calibration_set, spec))
        if backend == "onnxruntime":
            return Runner(backend, _onnxruntime(fp32, threads))
        int8 = workdir / "model.int8.onnx"
        if not int8.exists():
            quantize_onnx(fp32, int8, _crops_of(calibration_set()))
        return Runner(backend, _onnxruntime(int8, threads))
    if not torch.cuda.is_available():
        raise RuntimeError(f"backend {backend} needs a CUDA device; none is available")
    dtype = {"cuda": None, "cuda-fp16": torch.float16, "cuda-bf16": torch.bfloat16,
             "cuda-graphs": torch.float16}[backend]
    return Runner(backend, _cuda(model, dtype, graphs=backend == "cuda-graphs"), device="cuda")


def file_runner(file: ModelFile, *, threads: int | None = None,
                device: torch.device | str = "cpu") -> tuple[Runner, dict[str, Any]]:
    """(runner, checked metadata) of an exported file, run by its native backend (``NATIVE[file.kind]``)
    as written; ValueError naming the file when it is not an a2j export or its weights are not finite."""
    backend = NATIVE[file.kind]
    device = torch.device(device)
    model, meta = read_exported(file, file.kind)
    if backend == "torchscript":
        module = model.to(device)

        def run(crops: np.ndarray) -> Outputs:
            with torch.inference_mode():
                outs = [t.float().cpu().numpy() for t in module(torch.from_numpy(crops).to(device))]
            return complete_outputs(outs)

        return Runner(backend, run, device=device.type, from_file=True), meta
    if backend == "onnxruntime":
        return Runner(backend, _onnxruntime(file.path, threads, device.type), from_file=True), meta
    ov_model, precision = model
    return Runner(backend, OpenVINORunner(ov_model, precision=precision, threads=threads), from_file=True), meta


def _candidates(model: torch.nn.Module, metadata: dict, threads: int | None, workdir: Path) -> dict[str, Runner]:
    """The probed runtimes (registry ``probed``) this installation has, each built by ``build_runner``."""
    out: dict[str, Runner] = {}
    for name in PROBED:
        try:
            if name == "openvino-bf16" and not cpu_has_bf16():  # emulated bf16 is slower than float32
                continue
            out[name] = build_runner(name, model, metadata, workdir=workdir, threads=threads)
        except ImportError:  # an optional extra (onnx / onnxruntime / openvino) not installed
            continue
    return out


def fastest_runner(model: torch.nn.Module, metadata: dict, *, rule: AccuracyRule | None = None,
                   threads: int | None = None, frames: int = 100, iters: int = 7,
                   log: Callable[[str], None] = print, spec: DatasetSpec | None = None) -> Runner:
    """The runner of the fastest backend within ``rule`` (its ``name`` says which),
    judged on ``frames`` rendered frames of the model's dataset (100, not the export's 400: the probe
    runs before every ``--backend auto`` session, and float runtimes move joints by micrometres).
    ``spec``: the one the caller made from ``metadata`` (default: made here)."""
    rule = rule or AccuracyRule()
    spec = spec or spec_from_metadata(metadata)
    data = synthetic_eval_set(spec, frames, seed=1, mode=preprocessing_of(metadata))
    with tempfile.TemporaryDirectory(prefix="a2j-fastest-") as tmp:
        runs = _candidates(model.eval(), metadata, threads, Path(tmp))
    reference = run_batched(runs["torch"], data.crops)
    times = interleaved_ms(  # after a warm-up: first-call allocations, kernel selection
        runs, np.ascontiguousarray(data.crops[:1]), warmup=1, iters=iters)
    report, allowed = [], {}
    for name, run in runs.items():
        ms = times[name]
        joints = run_batched(run, data.crops)
        refusal = rule.refusal(joint_change(joints, reference, data, spec))
        report.append(f"{name} {ms:.1f} ms/frame" + ("" if refusal is None else f" (refused: {refusal})"))
        if refusal is None:
            allowed[name] = ms
    best = min(allowed, key=allowed.get)
    log(f"--backend auto: probed at batch 1, judged on {frames} rendered {spec.name} frames (rule: "
        f"{rule.describe(data.joints_xyz is not None)}): " + "; ".join(report))
    log(f"--backend auto: picked {best} ({allowed[best]:.1f} ms/frame, the fastest within the rule)")
    return runs[best]


def backend_for(path: str | Path | ModelFile, backend: str = "native") -> str:
    """The backend that runs ``path``: for "native" (and "auto", whose probe needs a PyTorch model) the
    file's own, by its content — an ONNX model -> "onnxruntime", an OpenVINO IR -> "openvino", a
    TorchScript archive -> "torchscript", else "torch" (a2j .safetensors, Lightning .ckpt, authors'
    .pth); "auto" stays "auto" for a PyTorch checkpoint (the probe of :func:`fastest_runner`). Any other
    name of :mod:`a2j.runtime.registry` runs a PyTorch checkpoint converted to that runtime; an
    exported file runs only on its own backend (its precision is fixed)."""
    if backend not in CHOICES:
        raise ValueError(f"unknown backend {backend!r}; use {', '.join(CHOICES)}")
    file = open_model_file(path)
    native = NATIVE.get(file.kind)
    if native is None:  # a PyTorch checkpoint (or a file load_checkpoint will refuse, naming it)
        return "torch" if backend == "native" else backend
    if backend not in ("native", "auto", native):
        raise ValueError(f"{file.path}: an exported {file.kind} file runs on backend {native} (or native), not "
                         f"{backend}; pick the backend that fits the file, or give the PyTorch checkpoint")
    return native


def open_runner(file: ModelFile, backend: str = "native", *, dataset: str | None = None,
                data: DatasetSpec | None = None, device: torch.device | str = "cpu",
                threads: int | None = None) -> tuple[Runner, Metadata, DatasetSpec]:
    """(runner, checked metadata, spec) of ``file`` on ``backend`` (see :func:`backend_for`). The spec is
    made once here (``spec_from_metadata`` with ``data``, the frames' facts, and ``dataset`` for the
    authors' files) and handed to the runtimes that need it."""
    backend = backend_for(file, backend)
    device = torch.device(device)
    if file.kind in NATIVE:
        runner, meta = file_runner(file, threads=threads, device=device)
        return runner, meta, spec_from_metadata(meta, data=data, dataset=dataset, source=file.path)
    on_cpu = device.type == "cpu"
    model, meta = load_checkpoint(file, dataset=dataset, map_location=device if on_cpu else "cpu")
    spec = spec_from_metadata(meta, data=data, dataset=dataset, source=file.path)
    if backend == "auto" and not on_cpu:  # the probe compares CPU runtimes; on a GPU, torch runs there
        print(f"--backend auto: on {device}, torch (the probe compares CPU runtimes only)")
        backend = "torch"
    if backend == "auto":
        return fastest_runner(model, meta, threads=threads, spec=spec), meta, spec
    if backend == "torch":
        return build_runner("torch", model, meta, device=device), meta, spec
    with tempfile.TemporaryDirectory(prefix="a2j-backend-") as tmp:  # the ONNX graph a runtime reads
        return build_runner(backend, model, meta, workdir=Path(tmp), threads=threads, spec=spec), meta, spec
