"""The one registry of runtimes that run A2J (forward pass + decoding): names and facts, no heavy imports.

``a2j predict``, ``test``, ``live`` (``--backend``), ``a2j benchmark model`` / ``accuracy``
(``--backends``) and ``--backend auto``'s probe all read it; :func:`a2j.runtime.runners.build_runner`
builds each. It imports nothing but the standard library, so that the command line builds its
choices without torch.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Backend", "BACKENDS", "NATIVE", "CHOICES", "CPU_BACKENDS", "OPENVINO_BACKENDS", "CUDA_BACKENDS",
           "PROBED", "INT8_SCHEMES", "RULE_FRAMES", "backend_info"]


@dataclass(frozen=True)
class Backend:
    """One runtime. ``runs_file``: the exported file kind it runs as written (the "native" backend of
    that kind); ``extra``: the optional package group it needs; ``probed``: a ``--backend auto``
    candidate (float runtimes only: int8 calibration takes tens of seconds)."""

    name: str
    what: str
    device: str = "cpu"
    extra: str | None = None
    runs_file: str | None = None
    probed: bool = False


BACKENDS: dict[str, Backend] = {b.name: b for b in (
    Backend("torch", "PyTorch eager, float32", runs_file=None, probed=True),
    Backend("channels_last", "PyTorch eager, channels-last (NHWC) memory layout"),
    Backend("torchscript", "TorchScript: traced, frozen, optimize_for_inference (an exported .pt runs as is)",
            runs_file="torchscript"),
    Backend("onnxruntime", "ONNX Runtime, float32", extra="onnx", runs_file="onnx", probed=True),
    Backend("onnxruntime-int8", "ONNX Runtime, static int8 (QDQ), the mixed recipe: the export's checked file",
            extra="onnx"),
    Backend("onnxruntime-int8-all", "ONNX Runtime, static int8 (QDQ), every convolution", extra="onnx"),
    Backend("openvino", "OpenVINO, float32", extra="openvino", runs_file="openvino", probed=True),
    Backend("openvino-bf16", "OpenVINO, bfloat16 (where the CPU has it natively)", extra="openvino", probed=True),
    Backend("openvino-int8", "OpenVINO, NNCF int8, the mixed recipe: the export's checked file", extra="openvino"),
    Backend("openvino-int8-all", "OpenVINO, NNCF int8, every convolution", extra="openvino"),
    Backend("openvino-int8-ac", "OpenVINO, NNCF accuracy control: mixed int8/float within 0.3 mm mean joint change",
            extra="openvino"),
    Backend("cuda", "PyTorch on CUDA, float32", device="cuda"),
    Backend("cuda-fp16", "PyTorch on CUDA, float16 autocast", device="cuda"),
    Backend("cuda-bf16", "PyTorch on CUDA, bfloat16 autocast", device="cuda"),
    Backend("cuda-graphs", "PyTorch on CUDA, float16 autocast captured once per batch size as a CUDA graph",
            device="cuda"),
)}

# Exported file kind (a2j.checkpoint.kinds) -> the backend that runs it; PyTorch checkpoints run on "torch".
NATIVE: dict[str, str] = {b.runs_file: b.name for b in BACKENDS.values() if b.runs_file}
# --backend: "native" (the file's own runtime), "auto" (the fastest within the accuracy rule), or a name.
CHOICES = ("native", "auto", *BACKENDS)
CPU_BACKENDS = tuple(n for n, b in BACKENDS.items() if b.device == "cpu" and b.extra != "openvino")
OPENVINO_BACKENDS = tuple(n for n, b in BACKENDS.items() if b.extra == "openvino")
CUDA_BACKENDS = tuple(n for n, b in BACKENDS.items() if b.device == "cuda")
PROBED = tuple(n for n, b in BACKENDS.items() if b.probed)


#: ``--int8`` schemes of a checked export (a2j.runtime.lowprec): the measured mixed recipe, every
#: convolution int8, NNCF accuracy control (OpenVINO only).
INT8_SCHEMES = ("mixed", "every-conv", "accuracy-control")
#: Frames the accuracy rule is judged on by default (fewer: the p95 is too noisy to hold a 1 mm line).
RULE_FRAMES = 400


def backend_info(name: str) -> Backend:
    """The registry entry of ``name``; ValueError listing the known names."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; known: {', '.join(BACKENDS)}")
    return BACKENDS[name]
