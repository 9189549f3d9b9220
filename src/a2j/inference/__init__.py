"""A runner applied to frames: ``Predictor`` on your own frames, the tracker, overlays, result files,
the viewer, the live loop and prediction over a split.

Modules: ``predictor`` (``Predictor``, ``Prediction``), ``tracker`` (``Tracker``), ``smoothing`` (One Euro),
``plausible`` (is it a hand or body), ``draw`` (overlays), ``outputs`` (result files), ``viewer``
(Rerun), ``live`` (``a2j live``), ``live_benchmark`` (``a2j benchmark live``), ``split``
(``a2j test``). Making a model runnable (backends, export, precision, benchmarks) is
:mod:`a2j.runtime`'s job; reading a user's depth files is :mod:`a2j.data.frames`'.
Submodules are imported on use, so ``import a2j.inference`` stays light.
"""

from __future__ import annotations

__all__ = ["Predictor", "Prediction", "Tracker"]


def __getattr__(name: str):
    if name in ("Predictor", "Prediction"):
        from a2j.inference import predictor

        return getattr(predictor, name)
    if name == "Tracker":
        from a2j.inference.tracker import Tracker

        return Tracker
    raise AttributeError(f"module 'a2j.inference' has no attribute {name!r}")
