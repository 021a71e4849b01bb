"""Which rigid body or tracked device feeds which of the six tracked links.

A body map sends each body key (an OptiTrack rigid body's name, or its id written as a decimal
string; a SteamVR device role) to a link of `controller.links.LINK_NAMES`, to ``"headset"`` (the
torso estimate of the paper's Sec. V, "VR System": torso position = headset position, torso
orientation = controller.mapping.torso_quat_from_headset, the headset's orientation ignored), or to
``"ignore"``. A body whose key the map does not know is rejected as ``unknown_body`` unless the
map sets `ignore_unknown`; two bodies for one link are ``duplicate_body``; a link nobody feeds is
``missing_body`` (the torso is fed by a torso body if present, else by the headset).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from controller.links import LINK_NAMES, NUM_LINKS, PELVIS, TORSO
from server.io._fastrot import torso_from_headset
from server.io.wire import WireError, WireFrame

__all__ = [
    "BODY_MAP_CAUSES",
    "BodyMap",
    "DEFAULT_OPTITRACK_MAP",
    "DEFAULT_STEAMVR_MAP",
    "HEADSET",
    "IGNORE",
    "default_body_map",
    "load_body_map",
]

HEADSET = "headset"
IGNORE = "ignore"
_TARGETS: dict[str, int] = {name: i for i, name in enumerate(LINK_NAMES)} | {HEADSET: NUM_LINKS}
BODY_MAP_CAUSES: tuple[str, ...] = ("unknown_body", "duplicate_body", "missing_body")


@dataclass(frozen=True, kw_only=True)
class BodyMap:
    """Attributes:
    links: Body key -> link name in LINK_NAMES, "headset" or "ignore". A body is looked up by
        its name first, then by its id as a decimal string ("7").
    ignore_unknown: Bodies the map does not name are skipped instead of rejecting the frame.
    """

    links: Mapping[str, str] = field(default_factory=dict)
    ignore_unknown: bool = False

    def __post_init__(self) -> None:
        links = dict(self.links)
        for key, target in links.items():
            if not isinstance(key, str) or not key:
                raise ValueError(f"body map keys must be non-empty strings, got {key!r}")
            if target not in _TARGETS and target != IGNORE:
                raise ValueError(f"body map: {key!r} -> {target!r}; a target must be one of "
                                 f"{', '.join(LINK_NAMES)}, {HEADSET} or {IGNORE}")
        object.__setattr__(self, "links", MappingProxyType(links))
        # The key -> slot lookup used per frame; "ignore" is slot -1.
        object.__setattr__(self, "_slots", {k: _TARGETS.get(t, -1) for k, t in links.items()})

    def assign(self, frame: WireFrame) -> tuple[np.ndarray, np.ndarray]:
        """The six links' poses from a decoded frame.

        Returns:
            positions (6, 3) [m] and quats (6, 4) (w, x, y, z) in LINK_NAMES order, our frame.

        Raises:
            WireError: unknown_body, duplicate_body or missing_body.
        """
        slots: dict[str, int] = self._slots  # type: ignore[attr-defined]
        feeds = [-1] * (NUM_LINKS + 1)
        for i, (name, ident) in enumerate(zip(frame.names, frame.ids, strict=True)):
            slot = slots.get(name) if name is not None else None
            if slot is None and ident is not None:
                slot = slots.get(str(ident))
            if slot is None:
                if self.ignore_unknown:
                    continue
                label = repr(name) if name is not None else f"id {ident}"
                raise WireError("unknown_body", f"body {label} is not in the body map",
                                frame.source)
            if slot < 0:
                continue
            if feeds[slot] >= 0:
                what = LINK_NAMES[slot] if slot < NUM_LINKS else HEADSET
                raise WireError("duplicate_body", f"two bodies feed {what}", frame.source)
            feeds[slot] = i
        from_headset = feeds[TORSO] < 0 <= feeds[NUM_LINKS]
        if from_headset:
            feeds[TORSO] = feeds[NUM_LINKS]
        missing = [LINK_NAMES[k] for k in range(NUM_LINKS) if feeds[k] < 0]
        if missing:
            what = "torso (or headset)" if missing == ["torso"] else ", ".join(missing)
            raise WireError("missing_body", f"no body feeds {what}", frame.source)
        index = feeds[:NUM_LINKS]
        positions = frame.positions[index]
        quats = frame.quats[index]
        if from_headset:
            try:
                quats[TORSO] = torso_from_headset(positions[PELVIS], quats[PELVIS],
                                                  positions[TORSO])
            except ValueError:
                raise WireError("malformed", "the headset coincides with the pelvis",
                                frame.source) from None
        return positions, quats

    def to_dict(self) -> dict:
        return {"links": dict(self.links), "ignore_unknown": self.ignore_unknown}

    @classmethod
    def from_dict(cls, data: Mapping) -> BodyMap:
        """From {"links": {...}, "ignore_unknown": false} (the JSON file format)."""
        if not isinstance(data, Mapping) or not isinstance(data.get("links"), Mapping):
            raise ValueError('a body map is an object {"links": {"<body>": "<link>", ...}, '
                             '"ignore_unknown": false}')
        ignore = data.get("ignore_unknown", False)
        if not isinstance(ignore, bool):
            raise ValueError("body map: 'ignore_unknown' must be true or false")
        return cls(links=data["links"], ignore_unknown=ignore)


def load_body_map(path) -> BodyMap:
    """Read a body map from a JSON file (see BodyMap.from_dict)."""
    with open(path, encoding="utf-8") as f:
        try:
            data = json.load(f)
        except json.JSONDecodeError as exc:
            raise ValueError(f"body map {path}: not JSON ({exc})") from None
    return BodyMap.from_dict(data)


# Motive's Baseline skeleton bones; those that are not tracked links are ignored explicitly,
# so a full skeleton stream works while a misspelt body is still rejected.
_MOTIVE_SKELETON = {"Hip": "pelvis", "Chest": "torso", "LHand": "left_hand",
                    "RHand": "right_hand", "LFoot": "left_foot", "RFoot": "right_foot",
                    "Head": HEADSET} | {bone: IGNORE for bone in (
                        "Ab", "Neck", "LShoulder", "LUArm", "LFArm", "RShoulder", "RUArm",
                        "RFArm", "LThigh", "LShin", "LToe", "RThigh", "RShin", "RToe")}

DEFAULT_OPTITRACK_MAP = BodyMap(links={name: name for name in LINK_NAMES} | {"head": HEADSET}
                                | _MOTIVE_SKELETON)
DEFAULT_STEAMVR_MAP = BodyMap(links={"waist": "pelvis", "hmd": HEADSET,
                                     "left_controller": "left_hand",
                                     "right_controller": "right_hand",
                                     "left_foot": "left_foot", "right_foot": "right_foot"})


def default_body_map(style: str) -> BodyMap:
    """The default map of a wire style ("optitrack" or "steamvr")."""
    return DEFAULT_STEAMVR_MAP if style == "steamvr" else DEFAULT_OPTITRACK_MAP
