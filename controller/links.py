"""The six tracked links and their order, shared by every array of link poses."""

from __future__ import annotations

__all__ = [
    "LEFT_FOOT",
    "LEFT_HAND",
    "LINK_NAMES",
    "NUM_LINKS",
    "PELVIS",
    "RIGHT_FOOT",
    "RIGHT_HAND",
    "TORSO",
]

#: Link order of every (..., 6, 3) position and (..., 6, 4) quaternion array in the project.
LINK_NAMES: tuple[str, ...] = (
    "pelvis",
    "torso",
    "left_hand",
    "right_hand",
    "left_foot",
    "right_foot",
)
NUM_LINKS = len(LINK_NAMES)

PELVIS = 0
TORSO = 1
LEFT_HAND = 2
RIGHT_HAND = 3
LEFT_FOOT = 4
RIGHT_FOOT = 5
