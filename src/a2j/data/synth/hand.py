"""Articulated right hand built from capsules: forearm, wrist, palm and five fingers with
anatomically limited joint angles.

Hand frame (mm): origin at the wrist centre, x towards the thumb (radial side), y from the
wrist towards the middle finger, z out of the palm (palmar side); a right-handed frame for
a right hand. Fingers flex towards +z.

Model points (``POINT_NAMES``): the wrist, the palm centre, both sides of the wrist, the
elbow end of the forearm and four points per finger along its centre line: index 0 the
base joint (MCP for fingers, CMC for the thumb), 1 and 2 the next joints (PIP, DIP; thumb
MCP, IP), 3 the tip. Joint labels are taken on these centre lines, i.e. inside the surface,
as in real annotations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from a2j.data.synth.geometry import Capsules, deg, rot_x, rot_y, rot_z

__all__ = ["FINGERS", "POINT_NAMES", "POINT_RADII", "HandPose", "HAND_LIMITS", "sample_hand_pose", "build_hand",
           "LABEL_HAND", "LABEL_FOREARM", "point_index"]

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
POINT_NAMES: tuple[str, ...] = (
    ("wrist", "palm", "wrist radial", "wrist ulnar", "elbow")
    + tuple(f"{f} {k}" for f in FINGERS for k in range(4))
)
_P = {name: i for i, name in enumerate(POINT_NAMES)}

LABEL_HAND = 1
LABEL_FOREARM = 2

# Joint-angle limits in degrees (flexion positive towards the palm).
HAND_LIMITS: dict[str, tuple[float, float]] = {
    "mcp_flex": (-20.0, 90.0),
    "mcp_abd": (-15.0, 15.0),       # middle finger: half of it
    "pip_flex": (0.0, 110.0),
    "dip_flex": (-5.0, 80.0),
    "thumb_cmc_abd": (-10.0, 45.0),  # in the palm plane, away from the index
    "thumb_opp": (0.0, 70.0),        # opposition: swings the thumb in front of the palm
    "thumb_mcp_flex": (-5.0, 60.0),
    "thumb_ip_flex": (-15.0, 85.0),
    "wrist_flex": (-60.0, 60.0),
    "wrist_dev": (-25.0, 20.0),     # radial (+) / ulnar (-) deviation
}

# Rest geometry at scale 1 (mm): MCP positions, heading of each finger in the palm plane,
# segment lengths (proximal, middle, distal) and radii along the finger.
_MCP = {"index": (26.0, 86.0), "middle": (7.0, 90.0), "ring": (-12.0, 85.0), "pinky": (-29.0, 75.0)}
_HEADING = {"index": 6.0, "middle": 0.0, "ring": -5.0, "pinky": -11.0}
_LENGTHS = {"thumb": (42.0, 31.0, 22.0), "index": (40.0, 24.0, 18.0), "middle": (45.0, 28.0, 19.0),
            "ring": (42.0, 27.0, 18.0), "pinky": (33.0, 19.0, 16.0)}
_RADII = {"thumb": (12.0, 10.2, 9.0), "index": (9.0, 8.3, 7.6), "middle": (9.3, 8.6, 7.8),
          "ring": (8.7, 8.0, 7.3), "pinky": (7.8, 7.2, 6.6)}
_THUMB_CMC = np.array([19.0, 20.0, 5.0])

# Radius of the hand at each model point (mm, scale 1): how deep the point lies under the
# surface, used to decide whether a joint is visible.
POINT_RADII: np.ndarray = np.array(
    [16.0, 13.0, 16.0, 16.0, 26.0]
    + [r for f in FINGERS for r in (_RADII[f][0], _RADII[f][0], _RADII[f][1], _RADII[f][2])]
)
_FOREARM_LENGTH = 240.0


@dataclass(frozen=True)
class HandPose:
    """Joint angles in degrees.

    ``fingers`` (4, 4): rows index, middle, ring, pinky; columns MCP abduction, MCP, PIP, DIP
    flexion. ``thumb`` (4,): CMC abduction, opposition, MCP flexion, IP flexion.
    ``wrist`` (2,): flexion, deviation."""

    fingers: np.ndarray
    thumb: np.ndarray
    wrist: np.ndarray


def _clip(value: float, key: str) -> float:
    lo, hi = HAND_LIMITS[key]
    return float(np.clip(value, lo, hi))


def sample_hand_pose(rng: np.random.Generator, extended: tuple[bool, ...] | None = None) -> HandPose:
    """A random pose inside ``HAND_LIMITS``.

    Each finger draws a *curl* in [0, 1] (often near open or near closed, as in gestures),
    from which its joints follow with noise; DIP is coupled to PIP as in real fingers.
    ``extended`` (5 bools, thumb first) forces fingers open (True) or curled (False)."""
    curls = rng.choice(3, size=5, p=[0.35, 0.3, 0.35])
    c = np.where(curls == 0, rng.uniform(0.0, 0.15, 5), np.where(curls == 1, rng.uniform(0.75, 1.0, 5),
                                                                 rng.uniform(0.0, 1.0, 5)))
    if extended is not None:
        c = np.where(np.asarray(extended), rng.uniform(0.0, 0.1, 5), rng.uniform(0.8, 1.0, 5))
    fingers = np.zeros((4, 4))
    for i in range(4):
        ci = c[i + 1]
        mcp = _clip(-10.0 + 95.0 * ci + rng.normal(0, 8), "mcp_flex")
        pip = _clip(105.0 * ci + rng.normal(0, 10), "pip_flex")
        dip = _clip(0.67 * pip + rng.normal(0, 8), "dip_flex")
        lo, hi = HAND_LIMITS["mcp_abd"]
        spread = rng.uniform(lo, hi) * (0.5 if i == 1 else 1.0)
        spread *= 1.0 - 0.7 * max(mcp, 0.0) / 90.0  # flexed fingers cannot spread
        fingers[i] = (spread, mcp, pip, dip)
    ct = c[0]
    thumb = np.array([
        _clip(rng.uniform(*HAND_LIMITS["thumb_cmc_abd"]) * (1.0 - 0.6 * ct), "thumb_cmc_abd"),
        _clip(70.0 * ct + rng.normal(0, 12), "thumb_opp"),
        _clip(55.0 * ct + rng.normal(0, 10), "thumb_mcp_flex"),
        _clip(75.0 * ct + rng.normal(0, 12), "thumb_ip_flex"),
    ])
    wrist = np.array([_clip(rng.normal(0, 25), "wrist_flex"), rng.uniform(*HAND_LIMITS["wrist_dev"])])
    return HandPose(fingers=fingers, thumb=thumb, wrist=wrist)


def _chain(base: np.ndarray, frame: np.ndarray, flex: tuple[float, float, float],
           lengths: tuple[float, ...]) -> list[np.ndarray]:
    """Four points of a finger: ``base``, then one per segment, each bone along the local +y of
    a frame flexed about its local x axis (curling towards local +z)."""
    points = [base]
    r = frame
    for angle, length in zip(flex, lengths, strict=True):
        r = r @ rot_x(deg(angle))
        points.append(points[-1] + length * r[:, 1])
    return points


def build_hand(pose: HandPose, scale: float = 1.0) -> tuple[np.ndarray, Capsules]:
    """Pose the hand: model points (P, 3) in the hand frame (``POINT_NAMES`` order, mm) and its capsules."""
    pts = np.zeros((len(POINT_NAMES), 3))
    caps: list[tuple[np.ndarray, np.ndarray, float, int]] = []

    # Fingers: MCP abduction about the palm normal, then flexion about each bone's lateral axis.
    for i, f in enumerate(FINGERS[1:]):
        abd, mcp, pip, dip = pose.fingers[i]
        base = np.array([*_MCP[f], 0.0])
        frame = rot_z(deg(_HEADING[f] + abd))
        chain = _chain(base, frame, (mcp, pip, dip), _LENGTHS[f])
        for k, p in enumerate(chain):
            pts[_P[f"{f} {k}"]] = p
        for k in range(3):
            caps.append((chain[k], chain[k + 1], _RADII[f][k], LABEL_HAND))

    # Thumb: rest direction out of the palm towards the radial side; abduction turns it in the
    # palm plane, opposition swings it in front of the palm (about the hand's y axis).
    cmc_abd, opp, t_mcp, t_ip = pose.thumb
    y_t = np.array([0.78, 0.55, 0.30])
    y_t /= np.linalg.norm(y_t)
    z_t = np.array([-0.6, 0.0, 1.0])
    z_t -= (z_t @ y_t) * y_t
    z_t /= np.linalg.norm(z_t)
    rest = np.stack([np.cross(y_t, z_t), y_t, z_t], axis=1)
    frame = rot_y(-deg(opp)) @ rot_z(deg(cmc_abd)) @ rest
    chain = _chain(_THUMB_CMC.copy(), frame, (0.0, t_mcp, t_ip), _LENGTHS["thumb"])
    for k, p in enumerate(chain):
        pts[_P[f"thumb {k}"]] = p
    for k in range(3):
        caps.append((chain[k], chain[k + 1], _RADII["thumb"][k], LABEL_HAND))
    caps.append((_THUMB_CMC, 0.5 * (chain[1] + np.array([8.0, 40.0, 2.0])), 13.0, LABEL_HAND))  # thenar

    # Palm: four longitudinal capsules to the MCPs, a knuckle ridge and a base bar.
    for f, base_x in zip(FINGERS[1:], (17.0, 6.0, -8.0, -19.0), strict=True):
        caps.append((np.array([base_x, 16.0, 0.0]), pts[_P[f"{f} 0"]], 12.5 if f != "pinky" else 11.0, LABEL_HAND))
    caps.append((pts[_P["index 0"]], pts[_P["pinky 0"]], 10.5, LABEL_HAND))
    caps.append((np.array([17.0, 14.0, 0.0]), np.array([-19.0, 16.0, 0.0]), 14.0, LABEL_HAND))

    # Wrist and forearm: the hand turns about the wrist, so the forearm leaves it along the
    # hand frame's -y rotated back by the wrist angles.
    pts[_P["wrist"]] = 0.0
    pts[_P["palm"]] = np.array([2.0, 45.0, 0.0])
    pts[_P["wrist radial"]] = np.array([17.0, 0.0, 0.0])
    pts[_P["wrist ulnar"]] = np.array([-17.0, 0.0, 0.0])
    caps.append((pts[_P["wrist radial"]], pts[_P["wrist ulnar"]], 16.0, LABEL_HAND))
    flex, dev = pose.wrist
    arm_dir = (rot_z(deg(dev)) @ rot_x(deg(flex))).T @ np.array([0.0, -1.0, 0.0])
    elbow = arm_dir * _FOREARM_LENGTH
    pts[_P["elbow"]] = elbow
    caps.append((arm_dir * 25.0, arm_dir * 120.0, 21.0, LABEL_FOREARM))
    caps.append((arm_dir * 120.0, elbow, 26.0, LABEL_FOREARM))

    capsules = Capsules.build(caps)
    capsules.a *= scale
    capsules.b *= scale
    capsules.radius *= scale
    return pts * scale, capsules


def point_index(name: str) -> int:
    """Index of a model point in ``POINT_NAMES``."""
    return _P[name]
