"""Small rigid-geometry helpers for the synthetic models: rotations and the capsule set.

Every shape of the synthetic hand and body is a capsule (segment ``a``–``b`` swept by a
sphere of radius ``r``); a sphere is a capsule with ``a == b``. Arrays carry P primitives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Capsules", "rot_x", "rot_y", "rot_z", "random_rotation", "deg"]


def deg(angle: float) -> float:
    """Degrees to radians (the models' limits are written in degrees)."""
    return float(np.deg2rad(angle))


def rot_x(angle: float) -> np.ndarray:
    """(3, 3) rotation about x by ``angle`` radians; turns +y towards +z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """(3, 3) rotation about y; turns +z towards +x."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """(3, 3) rotation about z; turns +x towards +y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) rotation drawn uniformly from SO(3) (Shoemake's unit quaternion)."""
    u1, u2, u3 = rng.random(3)
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    w, x = a * np.sin(2 * np.pi * u2), a * np.cos(2 * np.pi * u2)
    y, z = b * np.sin(2 * np.pi * u3), b * np.cos(2 * np.pi * u3)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass
class Capsules:
    """P capsules: end points ``a``, ``b`` (P, 3), radii ``radius`` (P,), integer ``label`` (P,)."""

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    label: np.ndarray

    @classmethod
    def empty(cls) -> Capsules:
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int16))

    @classmethod
    def build(cls, items: list[tuple[np.ndarray, np.ndarray, float, int]]) -> Capsules:
        """From a list of ``(a (3,), b (3,), radius, label)``."""
        if not items:
            return cls.empty()
        a = np.array([it[0] for it in items], dtype=np.float64)
        b = np.array([it[1] for it in items], dtype=np.float64)
        r = np.array([it[2] for it in items], dtype=np.float64)
        lab = np.array([it[3] for it in items], dtype=np.int16)
        return cls(a, b, r, lab)

    def __len__(self) -> int:
        return len(self.radius)

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> Capsules:
        """Apply ``p -> R p + t`` to both end points (rigid: radii unchanged)."""
        return Capsules(self.a @ rotation.T + translation, self.b @ rotation.T + translation,
                        self.radius.copy(), self.label.copy())

    def scaled_axes(self, factors: np.ndarray) -> Capsules:
        """Multiply coordinates per axis (used to flip y between camera conventions)."""
        return Capsules(self.a * factors, self.b * factors, self.radius.copy(), self.label.copy())

    def concat(self, other: Capsules) -> Capsules:
        return Capsules(np.concatenate([self.a, other.a]), np.concatenate([self.b, other.b]),
                        np.concatenate([self.radius, other.radius]), np.concatenate([self.label, other.label]))
