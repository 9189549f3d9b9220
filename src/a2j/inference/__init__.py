"""Using a trained A2J: ``Predictor`` on your own frames, overlays, export, benchmark, live loop.

Modules: ``predictor`` (``Predictor``, ``Prediction``), ``frames`` (depth file readers),
``draw`` (overlays), ``outputs`` (result files), ``export`` (ONNX / TorchScript),
``quantize`` (int8 ONNX), ``accuracy`` (the accuracy rule), ``mixed`` (the mixed int8 recipe),
``lowprec`` (checked bf16 / int8 export), ``backends`` and ``benchmark`` (``a2j benchmark model``),
``evalset`` (synthetic inputs rendered by ``a2j.data.synth``), ``live`` (``a2j live``).
Submodules are imported on use, so ``import a2j.inference`` stays light.
"""

from __future__ import annotations

__all__ = ["Predictor", "Prediction"]


def __getattr__(name: str):
    if name in __all__:
        from a2j.inference import predictor

        return getattr(predictor, name)
    raise AttributeError(f"module 'a2j.inference' has no attribute {name!r}")
