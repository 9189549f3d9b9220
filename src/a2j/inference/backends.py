"""Ways to run an A2J forward pass + decoding on a batch of crops: the one runner builder, used by
``a2j benchmark model``, ``a2j benchmark accuracy`` and ``--backend auto``'s probe.

Each builder returns a :class:`Runner`: ``runner.outputs(crops (B, 1, S, S) float32) ->
(joints (B, K, 3|2), anchor_weights (B, A, K))`` as NumPy arrays (``runner(crops)``: the joints
alone), with the work finished when it returns (CUDA synchronised), so wall-clock timing of the
call is the latency.

CPU: ``eager``, ``channels_last``, ``torchscript`` (traced, frozen, ``optimize_for_inference``),
``onnxruntime``, ``onnxruntime-int8``, and with OpenVINO installed ``openvino`` (float32),
``openvino-bf16`` (where the CPU has native bfloat16), ``openvino-int8`` (NNCF, every convolution)
and ``openvino-int8-ac`` (NNCF accuracy control: mean joint change within 0.3 mm on the calibration
frames, mixed precision). CUDA (when present): ``cuda``, ``cuda-fp16``,
``cuda-bf16`` (autocast) and ``cuda-graphs`` (fp16 autocast captured once per batch size).
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from a2j.data.specs import DATASETS, DatasetSpec
from a2j.inference.evalset import EvalSet, synthetic_crops
from a2j.inference.export import DeployedA2J, export_onnx, onnx_session
from a2j.inference.quantize import quantize_onnx

__all__ = ["Runner", "CPU_BACKENDS", "OPENVINO_BACKENDS", "CUDA_BACKENDS", "build_runner", "available_cpu_backends"]

CPU_BACKENDS = ("eager", "channels_last", "torchscript", "onnxruntime", "onnxruntime-int8")
OPENVINO_BACKENDS = ("openvino", "openvino-bf16", "openvino-int8", "openvino-int8-ac")


def available_cpu_backends() -> tuple[str, ...]:
    """The CPU backends this installation can run (OpenVINO ones when ``openvino`` and ``nncf`` import)."""
    from a2j.inference.openvino import cpu_has_bf16, nncf_module

    try:
        nncf_module()
        import openvino  # noqa: F401
    except ImportError:
        return CPU_BACKENDS

    return CPU_BACKENDS + tuple(b for b in OPENVINO_BACKENDS if b != "openvino-bf16" or cpu_has_bf16())
CUDA_BACKENDS = ("cuda", "cuda-fp16", "cuda-bf16", "cuda-graphs")


Outputs = tuple[np.ndarray, np.ndarray]  # joints (B, K, 3|2), anchor weights (B, A, K)


@dataclass
class Runner:
    name: str
    fn: Callable[[np.ndarray], Outputs]
    device: str = "cpu"

    def __call__(self, crops: np.ndarray) -> np.ndarray:
        """Joints (B, K, 3|2) of crops (B, 1, S, S)."""
        return self.fn(crops)[0]

    def outputs(self, crops: np.ndarray) -> Outputs:
        """(joints (B, K, 3|2), anchor weights (B, A, K)) of crops (B, 1, S, S)."""
        return self.fn(crops)


def _eager(model: nn.Module, channels_last: bool = False,
           threads: int | None = None) -> Callable[[np.ndarray], Outputs]:
    wrapper = DeployedA2J(copy.deepcopy(model)).eval()
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    wrapper = wrapper.to(memory_format=fmt)

    def run(crops: np.ndarray) -> Outputs:
        # with the thread count the other runtimes get, or a comparison would compare unlike things;
        # the caller's count is restored, and nothing is set when the two agree (the benchmark's case)
        before = torch.get_num_threads()
        switch = bool(threads) and threads != before
        if switch:
            torch.set_num_threads(threads)
        try:
            with torch.inference_mode():
                joints, weights = wrapper(torch.from_numpy(crops).contiguous(memory_format=fmt))
        finally:
            if switch:
                torch.set_num_threads(before)
        return joints.numpy(), weights.numpy()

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
            joints, weights = module(torch.from_numpy(crops))
        return joints.numpy(), weights.numpy()

    return run


def _onnxruntime(path: Path, threads: int | None) -> Callable[[np.ndarray], Outputs]:
    session = onnx_session(path, threads=threads)

    def run(crops: np.ndarray) -> Outputs:
        joints, weights = session.run(["joints", "anchor_weights"], {"crop": crops})
        return joints, weights

    return run


def _cuda(model: nn.Module, dtype: torch.dtype | None, graphs: bool) -> Callable[[np.ndarray], Outputs]:
    device = torch.device("cuda")
    wrapper = DeployedA2J(copy.deepcopy(model)).eval().to(device)

    def forward(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.autocast("cuda", dtype=dtype, enabled=dtype is not None):
            joints, weights = wrapper(x)
        return joints.float(), weights.float()

    def to_numpy(out: tuple[torch.Tensor, torch.Tensor]) -> Outputs:
        return out[0].cpu().numpy(), out[1].cpu().numpy()  # .cpu() synchronises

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
    import openvino as ov

    from a2j.inference.accuracy import camera_mm
    from a2j.inference.openvino import OpenVINORunner, quantize_int8

    ir = ov.convert_model(str(fp32))
    if backend in ("openvino", "openvino-bf16"):
        return OpenVINORunner(ir, precision="bf16" if backend == "openvino-bf16" else "f32", threads=threads)
    frames = calibration()  # rendered only for the int8 backends
    crops = _crops_of(frames)
    if backend == "openvino-int8":
        return OpenVINORunner(quantize_int8(ir, crops), threads=threads)
    if not isinstance(frames, EvalSet) or spec is None:
        raise ValueError("openvino-int8-ac needs labelled calibration frames (an EvalSet) and the dataset spec")
    reference = _eager(model)(crops)[0]

    def to_mm(joints: np.ndarray, rows: np.ndarray) -> np.ndarray:
        mm = camera_mm(joints, frames, spec, rows)
        return joints if mm is None else mm

    quiet = lambda _: None  # noqa: E731 - NNCF logs its own progress
    return OpenVINORunner(quantize_int8(ir, crops, accuracy_control=True, reference=reference, to_mm=to_mm,
                                        log=quiet), threads=threads)


def build_runner(backend: str, model: nn.Module, metadata: dict, *, workdir: Path,
                 threads: int | None = None, calibration: np.ndarray | EvalSet | int = 32,
                 spec: DatasetSpec | None = None) -> Runner:
    """Build backend ``backend`` for ``model``; ONNX files go to ``workdir`` (exported once per model).

    ``calibration``: crops (N, 1, S, S) calibrating the int8 ranges, labelled rendered frames (an
    ``EvalSet``: needed by ``openvino-int8-ac`` with ``spec``), or a number of rendered crops.
    """
    size = int(metadata["input_size"])

    def calibration_set() -> np.ndarray | EvalSet:
        if isinstance(calibration, int):  # rendered frames of the model's dataset where a2j.data.synth has it
            dataset = metadata.get("dataset")
            return synthetic_crops(calibration, size, seed=1, dataset=dataset if dataset in DATASETS else "icvl")
        return calibration

    if backend == "eager":
        return Runner(backend, _eager(model, threads=threads))
    if backend == "channels_last":
        return Runner(backend, _eager(model, channels_last=True, threads=threads))
    if backend == "torchscript":
        return Runner(backend, _torchscript(model, size))
    if backend in ("onnxruntime", "onnxruntime-int8", *OPENVINO_BACKENDS):
        fp32 = workdir / "model.onnx"
        if not fp32.exists():
            export_onnx(model, metadata, fp32)
        if backend in OPENVINO_BACKENDS:
            return Runner(backend, _openvino(backend, model, fp32, threads, calibration_set, spec))
        if backend == "onnxruntime":
            return Runner(backend, _onnxruntime(fp32, threads))
        int8 = workdir / "model.int8.onnx"
        if not int8.exists():
            quantize_onnx(fp32, int8, _crops_of(calibration_set()))
        return Runner(backend, _onnxruntime(int8, threads))
    if backend in CUDA_BACKENDS:
        if not torch.cuda.is_available():
            raise RuntimeError(f"backend {backend} needs a CUDA device; none is available")
        dtype = {"cuda": None, "cuda-fp16": torch.float16, "cuda-bf16": torch.bfloat16,
                 "cuda-graphs": torch.float16}[backend]
        return Runner(backend, _cuda(model, dtype, graphs=backend == "cuda-graphs"), device="cuda")
    known = CPU_BACKENDS + OPENVINO_BACKENDS + CUDA_BACKENDS
    raise ValueError(f"unknown backend {backend!r}; known: {', '.join(known)}")
