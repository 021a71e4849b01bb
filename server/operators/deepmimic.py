"""DeepMimic motion clips as six tracked links: a second source of real human motion capture.

DeepMimic (Peng, Abbeel, Levine, van de Panne: "DeepMimic", SIGGRAPH 2018) ships its reference
motions, optical motion capture retargeted onto its 3D humanoid, in the PyPI wheel `pybullet`
(zlib licence; `pybullet_data/data/motions/humanoid3d_*.txt`, with the humanoid in
`pybullet_data/humanoid/humanoid.urdf`). A motion file is JSON: `Loop` ("wrap": the clip is one
cycle that repeats, each repeat carried on from where the last ended; "none": played once) and
`Frames`, one
row of 44 numbers per key frame:

    dt [s], root position (3) [m], root rotation (w, x, y, z), chest, neck, right hip (w, x, y, z
    each), right knee [rad], right ankle, right shoulder (w, x, y, z each), right elbow [rad],
    left hip, left knee, left ankle, left shoulder, left elbow (the same)

in the humanoid's Y-up frame (x forward, y up, z to the right). Rotations of spherical joints are
relative to the parent link; knees and elbows turn about their joint's z axis. The URDF is drawn
four times too large and loaded with `globalScaling=0.25`, which `URDF_SCALE` applies.

`six_link_clip` runs the forward kinematics and returns what `server.bench.floor_bench.
ClipOperator` plays: the six links of our order (pelvis = root, torso = chest, hands = wrists
with the forearm's orientation, feet = ankles) in our Z-up world, and a calibration pose built
on the clip's own humanoid: standing straight where the first frame stands, facing its way, both
arms turned straight forward at shoulder height (positions and orientations from the same
kinematics, so a hand's orientation at calibration is the arm-forward one).
`server.operators.six_link_clip.write_six_link_clip` stores it as a `.npz` file.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from controller.quaternion import quat_from_axis_angle, quat_mul, quat_normalize, quat_to_matrix
from server.operators.six_link_clip import SixLinkClip

__all__ = ["SIX_LINKS", "URDF_SCALE", "DeepMimicSkeleton", "six_link_clip"]

URDF_SCALE = 0.25
#: The DeepMimic links standing for our six, in LINK_NAMES order.
SIX_LINKS: tuple[str, ...] = ("root", "chest", "left_wrist", "right_wrist", "left_ankle",
                              "right_ankle")
#: Joints with data in a frame, in the frame's order, and how many numbers each takes.
FRAME_JOINTS: tuple[tuple[str, int], ...] = (
    ("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4),
    ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1),
    ("left_ankle", 4), ("left_shoulder", 4), ("left_elbow", 1))
FRAME_SIZE = 1 + 3 + 4 + sum(n for _, n in FRAME_JOINTS)
#: Y-up (x forward, y up, z right) to our Z-up (x forward, y left, z up): +90° about x.
_Y_TO_Z = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2)


@dataclass(frozen=True)
class _Joint:
    name: str
    parent: str
    kind: str  # "spherical", "revolute" or "fixed"
    offset: np.ndarray  # (3,) [m], in the parent link's frame, scaled
    axis: np.ndarray  # (3,) unit, revolute only


@dataclass(frozen=True)
class DeepMimicSkeleton:
    """The humanoid's kinematic tree, from its URDF.

    Attributes:
        joints: Every joint below the root, parents before children; a joint's child link
            has the joint's name (as in the DeepMimic URDF).
    """

    joints: tuple[_Joint, ...]

    @classmethod
    def from_urdf(cls, text: str, scale: float = URDF_SCALE) -> DeepMimicSkeleton:
        """Parse the URDF (`text`); lengths are multiplied by `scale`.

        Raises:
            ValueError: Text that does not parse, a joint without its parent, child, origin or
                axis, with a turned origin (rpy), or whose child link is not named after it,
                or a tree without the links `SIX_LINKS` names.
        """
        try:
            root = ET.fromstring(text.replace("\x00", ""))  # pybullet's file ends in a NUL
        except ET.ParseError as error:
            raise ValueError(f"the humanoid's URDF does not parse: {error}") from None
        joints = {}
        for element in root.iter("joint"):
            name, kind = element.get("name"), element.get("type")
            try:
                parent = element.find("parent").get("link")
                child = element.find("child").get("link")
                origin = element.find("origin")
                xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None
                                          else "0 0 0").split()]
                rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None
                                          else "0 0 0").split()]
                axis_element = element.find("axis")
                axis = np.array([float(v) for v in axis_element.get("xyz").split()]
                                if axis_element is not None else [0.0, 0.0, 1.0])
            except (AttributeError, ValueError) as error:
                raise ValueError(f"joint {name!r} of the URDF lacks or garbles its parent, "
                                 f"child, origin or axis: {error}") from None
            if child != name:
                raise ValueError(f"joint {name!r} moves link {child!r}: expected a link of its "
                                 "name (the DeepMimic humanoid's layout)")
            if len(xyz) != 3 or len(axis) != 3 or np.any(np.abs(rpy) > 1e-9):
                raise ValueError(f"joint {name!r}: an origin turned by rpy {rpy} or not three "
                                 "numbers (the DeepMimic humanoid's joint frames are not turned)")
            joints[name] = _Joint(name, parent, kind, scale * np.array(xyz),
                                  axis / np.linalg.norm(axis))
        ordered: list[_Joint] = []
        placed = {"root"}
        joints.pop("root", None)  # base -> root: the root's pose comes from the frame
        while joints:
            ready = [j for j in joints.values() if j.parent in placed]
            if not ready:
                raise ValueError(f"links {sorted(joints)} do not hang from 'root'")
            for joint in ready:
                ordered.append(joint)
                placed.add(joint.name)
                del joints[joint.name]
        missing = [link for link in SIX_LINKS if link not in placed]
        if missing:
            raise ValueError(f"the URDF lacks the links {missing}")
        return cls(tuple(ordered))

    def link_poses(self, frame: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Every link's pose in the Y-up world for one frame row (`FRAME_SIZE` numbers).

        Returns:
            Link name -> (position (3,) [m], orientation (4,) w, x, y, z).
        """
        values = {"root": None}
        k = 8
        for name, size in FRAME_JOINTS:
            values[name] = frame[k:k + size]
            k += size
        poses = {"root": (np.asarray(frame[1:4], float), quat_normalize(frame[4:8]))}
        for joint in self.joints:
            p, q = poses[joint.parent]
            position = p + quat_to_matrix(q) @ joint.offset
            if joint.kind == "spherical":
                local = quat_normalize(values[joint.name])
            elif joint.kind == "revolute":
                local = quat_from_axis_angle(joint.axis, float(values[joint.name][0]))
            else:
                local = np.array([1.0, 0.0, 0.0, 0.0])
            poses[joint.name] = (position, quat_normalize(quat_mul(q, local)))
        return poses


def _heading_y(quat: np.ndarray) -> float:
    """The heading of a Y-up rotation: its x axis's turn about +y [rad]."""
    r = quat_to_matrix(quat_normalize(quat))
    return float(np.arctan2(-r[2, 0], r[0, 0]))


def _unrolled_frames(frames: np.ndarray, loop: str, min_s: float) -> np.ndarray:
    """The key frames, a wrap loop repeated until it lasts `min_s`, each cycle carried on from
    where the last one ended: turned about the vertical by the root's change of heading over a
    cycle and moved on by its horizontal displacement (in the turned frame), so that no link
    jumps at a cycle's end. The height and the joints' own rotations are the cycle's."""
    if loop != "wrap":
        return frames
    cycle = frames[:-1]  # the last key frame is the first of the next cycle
    first, last = frames[0], frames[-1]
    turn = float(np.angle(np.exp(1j * (_heading_y(last[4:8]) - _heading_y(first[4:8])))))
    start = first[1:4] * [1.0, 0.0, 1.0]
    step = (last[1:4] - first[1:4]) * [1.0, 0.0, 1.0]  # the displacement over one cycle
    count = max(1, int(np.ceil(min_s / float(np.sum(frames[:-1, 0])))))

    def carried(rows: np.ndarray, heading: float, origin: np.ndarray) -> np.ndarray:
        yaw = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), heading)
        out = rows.copy()
        out[:, 1:4] = (rows[:, 1:4] - start) @ quat_to_matrix(yaw).T + origin
        out[:, 4:8] = quat_mul(yaw, rows[:, 4:8])
        return out

    out, heading, origin = [], 0.0, start.copy()
    for _ in range(count):
        out.append(carried(cycle, heading, origin))
        last_heading, last_origin = heading, origin
        origin = origin + quat_to_matrix(quat_from_axis_angle(np.array([0.0, 1.0, 0.0]),
                                                              heading)) @ step
        heading += turn
    return np.concatenate([*out, carried(frames[-1:], last_heading, last_origin)])


def six_link_clip(motion_text: str, urdf_text: str, min_s: float = 15.0,
                  source: str = "") -> SixLinkClip:
    """A DeepMimic motion file (`motion_text`) on its humanoid (`urdf_text`) as six links.

    Args:
        min_s: A wrap loop repeats until it lasts at least this long [s]; a clip that does not
            loop plays once.

    Raises:
        ValueError: A motion file that does not parse, whose frames are not `FRAME_SIZE`
            numbers, or whose key frames are not evenly spaced.
    """
    try:
        motion = json.loads(motion_text)
        frames = np.asarray(motion["Frames"], float)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"not a DeepMimic motion file: {error}") from None
    if frames.ndim != 2 or frames.shape[1] != FRAME_SIZE or len(frames) < 2:
        raise ValueError(f"a DeepMimic frame has {FRAME_SIZE} numbers and a clip at least two "
                         f"frames; got an array of shape {frames.shape}")
    dt = frames[:-1, 0]
    if not np.allclose(dt, dt[0], rtol=1e-3) or dt[0] <= 0.0:
        raise ValueError("the key frames are not evenly spaced")
    frames = _unrolled_frames(frames, str(motion.get("Loop", "none")), min_s)
    skeleton = DeepMimicSkeleton.from_urdf(urdf_text)
    rotation = quat_to_matrix(_Y_TO_Z)
    positions = np.zeros((len(frames), 6, 3))
    quats = np.zeros((len(frames), 6, 4))
    for k, frame in enumerate(frames):
        poses = skeleton.link_poses(frame)
        for i, link in enumerate(SIX_LINKS):
            p, q = poses[link]
            positions[k, i] = rotation @ p
            quats[k, i] = quat_mul(_Y_TO_Z, q)
    pose, pose_quats = _calibration_sample(skeleton, frames[0],
                                           float(positions[:, 4:, 2].min()))
    return SixLinkClip(positions, quats, pose, pose_quats, 1.0 / float(dt[0]), source)


def _calibration_sample(skeleton: DeepMimicSkeleton, first: np.ndarray,
                        ankle_height: float) -> tuple[np.ndarray, np.ndarray]:
    """The calibration pose of DESIGN.md on the clip's humanoid, Z up: standing straight (every
    joint at zero) where the first frame stands and facing its way, both arms turned straight
    forward at shoulder height, the lower ankle `ankle_height` [m] above the floor.

    Returns:
        Six positions (6, 3) [m] and orientations (6, 4) w, x, y, z.
    """
    frame = np.zeros(FRAME_SIZE)
    frame[0] = first[0]
    root = quat_to_matrix(quat_normalize(first[4:8]))
    heading = np.arctan2(-root[2, 0], root[0, 0])  # the root's x axis about y (Y up)
    frame[4:8] = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), heading)
    k = 8
    for name, size in FRAME_JOINTS:
        if size == 4:
            frame[k] = 1.0
        if name.endswith("_shoulder"):  # arms hang along -y; +90° about z points them forward
            frame[k:k + 4] = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi / 2)
        k += size
    poses = skeleton.link_poses(frame)
    lowest = min(poses["left_ankle"][0][1], poses["right_ankle"][0][1])
    frame[1:4] = [first[1], ankle_height - lowest, first[3]]
    poses = skeleton.link_poses(frame)
    rotation = quat_to_matrix(_Y_TO_Z)
    positions = np.stack([rotation @ poses[link][0] for link in SIX_LINKS])
    quats = np.stack([quat_mul(_Y_TO_Z, poses[link][1]) for link in SIX_LINKS])
    return positions, quats
