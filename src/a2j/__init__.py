"""a2j: Anchor-to-Joint regression (A2J, ICCV 2019) for 3D hand and body pose from depth."""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__", "Predictor"]


def __getattr__(name: str):
    # Lazy so that `import a2j` and `a2j --help` stay light.
    if name == "Predictor":
        from a2j.inference.predictor import Predictor

        return Predictor
    raise AttributeError(f"module 'a2j' has no attribute {name!r}")
