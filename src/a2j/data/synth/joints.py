"""How each dataset's joints sit on the synthetic models.

A joint set is a (K, P) weight matrix over the model's P points (``hand.POINT_NAMES`` or
``body.POINT_NAMES``): a joint is either a model point or a point along a bone between two
of them, so ``joints = W @ points``. Rows follow the dataset's joint order in
:mod:`a2j.data.specs`; the names of the datasets' joints stay there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from a2j.data.specs import get_spec
from a2j.data.synth import body, hand

__all__ = ["JointSet", "JOINT_SETS", "CUSTOM_HAND_NAMES", "CUSTOM_HAND_SKELETON", "joint_set"]

# A joint definition: a model point name, or (a, b, t) for (1 - t) * a + t * b.
Definition = str | tuple[str, str, float]


@dataclass(frozen=True)
class JointSet:
    """K joints on a model ("hand" or "body") as weights (K, P) over its points."""

    name: str
    model: str
    weights: np.ndarray

    @property
    def num_joints(self) -> int:
        return self.weights.shape[0]

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Joints (K, 3) from model points (P, 3)."""
        return self.weights @ points


def _build(name: str, model: str, defs: list[Definition]) -> JointSet:
    names = hand.POINT_NAMES if model == "hand" else body.POINT_NAMES
    index = {n: i for i, n in enumerate(names)}
    w = np.zeros((len(defs), len(names)))
    for k, d in enumerate(defs):
        if isinstance(d, str):
            w[k, index[d]] = 1.0
        else:
            a, b, t = d
            w[k, index[a]] += 1.0 - t
            w[k, index[b]] += t
    return JointSet(name, model, w)


# NYU's 36 joints (names and the protocol's 14 in ``specs``): per finger (pinky, ring, middle,
# index, thumb) six points from the tip down (KNU3_A tip, KNU3_B, KNU2_A, KNU2_B, KNU1_A, KNU1_B),
# then PALM_1..6 (outer wrist, inner wrist, palm, outer palm, palm middle, wrist middle). Points
# between the model's joints are interpolated along the bones.
_NYU_FINGERS = ("pinky", "ring", "middle", "index", "thumb")
_NYU36: list[Definition] = []
for _f in _NYU_FINGERS:
    _NYU36 += [f"{_f} 3", f"{_f} 2", (f"{_f} 1", f"{_f} 2", 0.5), f"{_f} 1", (f"{_f} 0", f"{_f} 1", 0.5), f"{_f} 0"]
_NYU36 += ["wrist ulnar", "wrist radial", "palm", ("wrist ulnar", "pinky 0", 0.5), ("wrist", "middle 0", 0.5),
           "wrist"]

_FINGER_ORDER = ("thumb", "index", "middle", "ring", "pinky")
# ICVL: palm, then root (MCP; thumb MCP), mid (PIP; thumb IP) and tip per finger.
_ICVL: list[Definition] = ["palm"] + [
    f"{f} {k}" for f in _FINGER_ORDER for k in ((1, 2, 3) if f == "thumb" else (0, 1, 3))
]
# MSRA: wrist, then MCP, PIP, DIP, TIP of index, middle, ring, little, thumb (thumb from its CMC).
_MSRA: list[Definition] = ["wrist"] + [f"{f} {k}" for f in ("index", "middle", "ring", "pinky", "thumb")
                                       for k in range(4)]
# BigHand / HANDS2017: wrist, the five MCPs (thumb: CMC), then PIP, DIP, TIP per finger thumb→pinky.
_HANDS17: list[Definition] = (["wrist"] + [f"{f} 0" for f in _FINGER_ORDER]
                              + [f"{f} {k}" for f in _FINGER_ORDER for k in (1, 2, 3)])
# a2j's own layout for synthetic custom hands: wrist, then 4 points per finger thumb→pinky.
CUSTOM_HAND_NAMES: tuple[str, ...] = ("wrist",) + tuple(
    f"{f} {p}" for f in _FINGER_ORDER
    for p in (("cmc", "mcp", "ip", "tip") if f == "thumb" else ("mcp", "pip", "dip", "tip"))
)
CUSTOM_HAND_SKELETON: tuple[tuple[int, int], ...] = tuple(
    e for f in range(5) for e in ((0, 1 + 4 * f), *((k, k + 1) for k in range(1 + 4 * f, 4 + 4 * f)))
)
_CUSTOM_HAND: list[Definition] = ["wrist"] + [f"{f} {k}" for f in _FINGER_ORDER for k in range(4)]

# ITOP: head, neck, shoulders, elbows, hands, torso, hips, knees, feet (R before L).
_ITOP: list[Definition] = ["head", "neck", "R shoulder", "L shoulder", "R elbow", "L elbow", "R hand", "L hand",
                           "spine", "R hip", "L hip", "R knee", "L knee", "R ankle", "L ankle"]
# K2HPD's 19 joints, in the order of ``specs`` (inferred there from the authors' label files):
# head, neck, mid spine, R arm (shoulder, elbow, wrist), L arm, R leg (hip, knee, ankle), L leg,
# upper spine, pelvis, R hand, L hand.
_K2HPD: list[Definition] = ["head", "neck", "spine", "R shoulder", "R elbow", "R wrist", "L shoulder", "L elbow",
                            "L wrist", "R hip", "R knee", "R ankle", "L hip", "L knee", "L ankle",
                            "spine shoulder", "pelvis", "R hand", "L hand"]

_nyu36 = _build("nyu36", "hand", _NYU36)
JOINT_SETS: dict[str, JointSet] = {
    "nyu36": _nyu36,
    "nyu": JointSet("nyu", "hand", _nyu36.weights[list(get_spec("nyu").joint_subset)]),
    "icvl": _build("icvl", "hand", _ICVL),
    "msra": _build("msra", "hand", _MSRA),
    "hands2017": _build("hands2017", "hand", _HANDS17),
    "itop": _build("itop", "body", _ITOP),
    "k2hpd": _build("k2hpd", "body", _K2HPD),
    "custom-hand": _build("custom-hand", "hand", _CUSTOM_HAND),
    "custom-body": _build("custom-body", "body", _ITOP),
}


def joint_set(name: str) -> JointSet:
    """The joint set called ``name`` (a key of ``JOINT_SETS``)."""
    try:
        return JOINT_SETS[name]
    except KeyError:
        raise ValueError(f"no synthetic joint set {name!r}; known: {', '.join(JOINT_SETS)}") from None
