"""The One Euro filter (Casiez, Roussel and Vogel, CHI 2012) on a pose: the standard smoother of
interactive hand tracking.

A low-pass filter whose cutoff rises with speed: a still hand is smoothed hard (little jitter), a
fast one lightly (little lag). Per joint, with ``Δt`` the time since the last pose and
``α(fc) = 1 / (1 + 1 / (2π fc Δt))``::

    v      = (x − x̂_prev) / Δt                       (the joint's velocity, unit/s)
    v̂      = α(d_cutoff) · v + (1 − α(d_cutoff)) · v̂_prev
    cutoff = min_cutoff + beta · ‖v̂‖                 (Hz)
    x̂      = α(cutoff) · x + (1 − α(cutoff)) · x̂_prev

The velocity is low-passed before its size is taken, so that a still joint's noise (whose
velocity averages out) does not read as speed; the speed is the joint's whole 3D speed, not one
per coordinate, so that a rotation of the camera does not change how a joint is smoothed.
``beta`` is in 1 / (depth unit): for millimetres, 0.01 raises the cutoff by 1 Hz per 100 mm/s.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["OneEuroFilter", "SMOOTH_MIN_CUTOFF", "SMOOTH_BETA"]

#: Defaults of ``--smooth-min-cutoff`` (Hz) and ``--smooth-beta`` (per mm/s; the Tracker converts it to
#: the model's depth unit), chosen on rendered hand sequences
#: (docs/benchmarks.md, "Tracking").
SMOOTH_MIN_CUTOFF = 1.0
SMOOTH_BETA = 0.05


def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
    tau = 1.0 / (2.0 * math.pi * cutoff)
    return 1.0 / (1.0 + tau / dt)


class OneEuroFilter:
    """Filter poses (K, C) in time. ``min_cutoff`` (Hz) > 0, ``beta`` >= 0, ``d_cutoff`` (Hz) > 0."""

    def __init__(self, min_cutoff: float = SMOOTH_MIN_CUTOFF, beta: float = SMOOTH_BETA,
                 d_cutoff: float = 1.0) -> None:
        if not (min_cutoff > 0 and d_cutoff > 0 and beta >= 0 and math.isfinite(min_cutoff + beta + d_cutoff)):
            raise ValueError(f"One Euro filter: min_cutoff and d_cutoff must be > 0 and beta >= 0, got "
                             f"min_cutoff={min_cutoff}, beta={beta}, d_cutoff={d_cutoff}")
        self.min_cutoff, self.beta, self.d_cutoff = float(min_cutoff), float(beta), float(d_cutoff)
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next pose passes unchanged (a new track)."""
        self._x: np.ndarray | None = None
        self._velocity: np.ndarray | None = None
        self._t: float | None = None

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        """The filtered pose (K, C) of pose ``x`` (K, C) at time ``t`` (seconds, increasing)."""
        x = np.asarray(x, dtype=np.float64)
        if self._x is None or self._t is None or t <= self._t or self._x.shape != x.shape:
            self._x, self._velocity, self._t = x.copy(), np.zeros(x.shape), float(t)
            return x.copy()
        dt = float(t) - self._t
        a_d = _alpha(self.d_cutoff, dt)
        self._velocity = a_d * (x - self._x) / dt + (1.0 - a_d) * self._velocity    # (K, C)
        speed = np.linalg.norm(self._velocity, axis=-1)                              # (K,)
        a = _alpha(self.min_cutoff + self.beta * speed, dt)[..., None]               # (K, 1)
        self._x = a * x + (1.0 - a) * self._x
        self._t = float(t)
        return self._x.copy()
