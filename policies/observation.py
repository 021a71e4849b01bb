"""The paper's observation (Sec. IV-A and the appendix) as a named, versioned layout.

`ObservationLayout` says which terms, in which order, with which sizes; `observation_terms`
computes every term from one tick's inputs; `ObservationLayout.pack` concatenates the layout's
terms into the float32 vector a network reads. docs/observation.md documents version 1 term by
term (frames, units, what is deployable); a checkpoint names its layout and version and is
refused if they do not fit (`policies.checkpoint`).

Frames, settled where the paper leaves them open: link poses are in the *target* pelvis frame
(the robot has no global pose); future pelvis translations and all velocities are in the heading
(yaw-only) frame of the target pelvis, as the paper's code does; rotations are the 6-D
representation (`controller.quat_to_rot6d`, the first two columns of the rotation matrix).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.links import LEFT_FOOT, NUM_LINKS, PELVIS, RIGHT_FOOT
from controller.quaternion import (
    quat_apply,
    quat_conjugate,
    quat_from_yaw,
    quat_mul,
    quat_to_rot6d,
    quat_to_rotvec,
    yaw_of,
)
from policies.base import RobotState
from policies.contact import contact_probability, measured_force_share
from policies.errors import ObservationError

__all__ = [
    "LAYOUT_VERSION",
    "ObsTerm",
    "ObservationInputs",
    "ObservationLayout",
    "observation_terms",
    "student_layout",
    "student_gait_layout",
    "student_velocity_layout",
    "teacher_layout",
]

LAYOUT_VERSION = 1
NUM_JOINTS = 29
_LOCAL_LINKS = [i for i in range(NUM_LINKS) if i != PELVIS]  # in its own frame the pelvis is I
_FEET = [LEFT_FOOT, RIGHT_FOOT]


@dataclass(frozen=True)
class ObsTerm:
    """One named term: `size` floats, in `group` ("ref", "diff", "proprio", "priv")."""

    name: str
    size: int
    group: str
    deployable: bool


def _terms(horizon: int, n: int) -> dict[str, ObsTerm]:
    h = horizon
    rows = [
        ("ref_pelvis_translation", 3 * h, "ref", True),
        ("ref_pelvis_rotation", 6 * h, "ref", True),
        ("ref_link_poses", 9 * len(_LOCAL_LINKS) * h, "ref", True),
        ("ref_foot_contact_probability", 2 * h, "ref", True),
        # A backward difference of the frames t-1 and t when H = 1: a live run has both.
        ("ref_link_velocities", 6 * NUM_LINKS * h, "ref", h == 1),
        ("ref_joint_config", 2 * n, "ref", False),
        ("diff_link_poses", 9 * len(_LOCAL_LINKS), "diff", True),
        ("last_action", n, "proprio", True),
        ("joint_pos", n, "proprio", True),
        ("joint_vel", n, "proprio", True),
        ("pelvis_rotation", 6, "proprio", True),
        ("pelvis_angular_velocity", 3, "proprio", True),
        ("pelvis_linear_velocity", 3, "proprio", False),
        ("residual_joint_config", 2 * n, "priv", False),
        ("residual_link_poses", 9 * NUM_LINKS, "priv", False),
        ("foot_contact_force", 4, "priv", False),
        # The loco-ik expert's own locomotion interface, computed from the targets alone
        # (policies.gait_observer): only the gait student has them.
        ("gait_command", 3, "gait", True),
        ("gait_clock", 4, "gait", True),
    ]
    return {name: ObsTerm(name, size, group, dep) for name, size, group, dep in rows}


@dataclass(frozen=True)
class ObservationLayout:
    """An ordered selection of terms with a name and a version.

    Attributes:
        name: "extremcontrol-student" (deployable terms, H = 1) or "extremcontrol-teacher-hH".
        version: Layout version (this build knows LAYOUT_VERSION).
        horizon: Future frames H in the reference terms.
        term_names: The terms, in vector order.
        num_joints: Joints in the joint-space terms.
    """

    name: str
    version: int
    horizon: int
    term_names: tuple[str, ...]
    num_joints: int = NUM_JOINTS

    def __post_init__(self) -> None:
        if self.version != LAYOUT_VERSION:
            raise ObservationError(f"observation layout version {self.version} is unknown to "
                                   f"this build (it knows version {LAYOUT_VERSION})")
        known = _terms(self.horizon, self.num_joints)
        unknown = [t for t in self.term_names if t not in known]
        if unknown:
            raise ObservationError(f"unknown observation terms {unknown}; known: {list(known)}")

    @property
    def terms(self) -> tuple[ObsTerm, ...]:
        known = _terms(self.horizon, self.num_joints)
        return tuple(known[t] for t in self.term_names)

    @property
    def size(self) -> int:
        return sum(t.size for t in self.terms)

    @property
    def deployable(self) -> bool:
        """Whether every term exists outside simulation (a student or teleop policy)."""
        return all(t.deployable for t in self.terms)

    def slices(self) -> dict[str, slice]:
        """Where each term sits in the vector."""
        out, start = {}, 0
        for term in self.terms:
            out[term.name] = slice(start, start + term.size)
            start += term.size
        return out

    def pack(self, terms: dict[str, np.ndarray]) -> np.ndarray:
        """The (size,) float32 vector of `terms` (as from `observation_terms`), in order."""
        parts = []
        for term in self.terms:
            value = np.asarray(terms[term.name], dtype=np.float32).ravel()
            if value.size != term.size:
                raise ObservationError(f"term {term.name} has {value.size} floats, the layout "
                                       f"{self.name} v{self.version} expects {term.size}")
            parts.append(value)
        return np.concatenate(parts)

    def describe(self) -> dict:
        """Name, version, horizon, size and terms, for checkpoint metadata."""
        return {"name": self.name, "version": self.version, "horizon": self.horizon,
                "size": self.size, "terms": [[t.name, t.size] for t in self.terms]}


def student_layout() -> ObservationLayout:
    """[o_ref(1), o_diff, o_proprio] of the deployable student / teleop policies (197)."""
    names = [t.name for t in _terms(1, NUM_JOINTS).values()
             if t.deployable and t.name != "ref_link_velocities" and t.group != "gait"]
    return ObservationLayout(name="extremcontrol-student", version=LAYOUT_VERSION, horizon=1,
                             term_names=tuple(names))


def student_velocity_layout() -> ObservationLayout:
    """`student_layout` plus the targets' link velocities of the last frame (233): what a
    policy needs to lead a moving target. With one frame the reference says where the hands
    are, not where they go; the velocities are the backward difference of the frames t-1 and
    t (a history of two frames, as the paper's student has a history of targets)."""
    names = [t.name for t in _terms(1, NUM_JOINTS).values()
             if t.deployable and t.group != "gait"]
    return ObservationLayout(name="extremcontrol-student-vel", version=LAYOUT_VERSION,
                             horizon=1, term_names=tuple(names))


def student_gait_layout() -> ObservationLayout:
    """`student_velocity_layout` plus the loco-ik expert's gait interface (240): its locomotion
    command (vx, vy in the robot's heading frame [m/s], yaw rate [rad/s]) and its two-foot gait
    clock (cos, sin of the left and right phase), both computed from the targets as the expert
    computes them. The expert steps by its own clock, which nothing else in the observation
    shows: without it, a student's labels depend on a phase it cannot see."""
    names = [t.name for t in _terms(1, NUM_JOINTS).values() if t.deployable]
    return ObservationLayout(name="extremcontrol-student-gait", version=LAYOUT_VERSION,
                             horizon=1, term_names=tuple(names))


def teacher_layout(horizon: int = 32) -> ObservationLayout:
    """[o_ref(H), o_diff, o_proprio, o_priv] of the privileged teacher (the paper: H = 32)."""
    names = [t.name for t in _terms(horizon, NUM_JOINTS).values() if t.group != "gait"]
    return ObservationLayout(name=f"extremcontrol-teacher-h{horizon}", version=LAYOUT_VERSION,
                             horizon=horizon, term_names=tuple(names))


@dataclass(frozen=True)
class ObservationInputs:
    """One tick's inputs.

    Attributes:
        target_positions: (H + 1, 6, 3) mapped link targets of frames t-1, t, ..., t+H-1 [m].
        target_quats: (H + 1, 6, 4) their orientations (w, x, y, z).
        frame_period_s: Time between two target frames [s] (velocities are differences).
        state: The robot now.
        last_action: (n,) the policy's previous output.
        retargeted_q, retargeted_qd: (n,) joint-space retarget of frame t [rad], [rad/s]
            (privileged terms only).
        target_force_share: (2,) contact-force share of frame t (offline sequences only; see
            `policies.contact.contact_force_share`).
        mass_kg: Robot mass, for the measured force share [kg].
        gait: (7,) the expert's locomotion command (3) and gait clock (cos L, cos R, sin L,
            sin R) of this tick (`policies.gait_observer.GaitObserver`; gait terms only).
    """

    target_positions: np.ndarray
    target_quats: np.ndarray
    frame_period_s: float
    state: RobotState
    last_action: np.ndarray
    retargeted_q: np.ndarray | None = None
    retargeted_qd: np.ndarray | None = None
    target_force_share: np.ndarray | None = None
    mass_kg: float | None = None
    gait: np.ndarray | None = None


def _in_frame(frame_p, frame_q, positions, quats):
    """Poses expressed in a frame: positions (..., 3), quats (..., 4)."""
    inv = quat_conjugate(frame_q)
    return quat_apply(inv, positions - frame_p), quat_mul(inv, quats)


def _pose9(positions, quats) -> np.ndarray:
    return np.concatenate([positions, quat_to_rot6d(quats)], axis=-1)


def _heading(quat) -> np.ndarray:
    return quat_from_yaw(yaw_of(quat))


def _require(value, name: str, term: str):
    if value is None:
        raise ObservationError(f"term {term} needs ObservationInputs.{name}")
    return value


def observation_terms(inputs: ObservationInputs, layout: ObservationLayout) -> dict:
    """Every term `layout` lists, by name (float64 arrays; `layout.pack` makes the vector)."""
    p = np.asarray(inputs.target_positions, dtype=float)
    q = np.asarray(inputs.target_quats, dtype=float)
    h = layout.horizon
    if p.shape != (h + 1, NUM_LINKS, 3) or q.shape != (h + 1, NUM_LINKS, 4):
        raise ObservationError(f"layout {layout.name} needs targets of frames t-1..t+{h - 1}: "
                               f"positions ({h + 1}, 6, 3) and quats ({h + 1}, 6, 4), got "
                               f"{p.shape} and {q.shape}")
    dt = inputs.frame_period_s
    s = inputs.state
    prev_p, prev_q = p[0, PELVIS], q[0, PELVIS]
    fut_p, fut_q = p[1:], q[1:]
    heading_prev = _heading(prev_q)
    terms: dict[str, np.ndarray] = {}
    wanted = set(layout.term_names)

    terms["ref_pelvis_translation"] = quat_apply(quat_conjugate(heading_prev),
                                                 fut_p[:, PELVIS] - prev_p)
    # r_{t+k}^T r_{t-1}, as printed.
    terms["ref_pelvis_rotation"] = quat_to_rot6d(quat_mul(quat_conjugate(fut_q[:, PELVIS]),
                                                          prev_q))
    local_p, local_q = _in_frame(fut_p[:, PELVIS:PELVIS + 1], fut_q[:, PELVIS:PELVIS + 1],
                                 fut_p, fut_q)
    terms["ref_link_poses"] = _pose9(local_p[:, _LOCAL_LINKS], local_q[:, _LOCAL_LINKS])
    lin = (p[1:] - p[:-1]) / dt  # (H, 6, 3), world
    foot_speed = np.linalg.norm(lin[:, _FEET, :2], axis=-1)
    terms["ref_foot_contact_probability"] = contact_probability(fut_p[:, _FEET, 2], foot_speed)
    # The privileged terms are built only for a layout that has them: a live student's tick
    # should not pay for what its network never reads.
    if "ref_link_velocities" in wanted:
        ang = quat_to_rotvec(quat_mul(q[1:], quat_conjugate(q[:-1]))) / dt  # world-frame rates
        to_heading = quat_conjugate(_heading(fut_q[0, PELVIS]))
        terms["ref_link_velocities"] = np.concatenate(
            [quat_apply(to_heading, lin), quat_apply(to_heading, ang)], axis=-1)

    # o_diff = (U')^-1 T': U' the robot's links in its own pelvis frame, T' the targets in theirs.
    robot_p, robot_q = np.asarray(s.link_positions, float), np.asarray(s.link_quats, float)
    u_p, u_q = _in_frame(robot_p[PELVIS], robot_q[PELVIS], robot_p, robot_q)
    t_p, t_q = local_p[0], local_q[0]
    d_p, d_q = _in_frame(u_p, u_q, t_p, t_q)
    terms["diff_link_poses"] = _pose9(d_p[_LOCAL_LINKS], d_q[_LOCAL_LINKS])

    terms["last_action"] = np.asarray(inputs.last_action, float)
    terms["joint_pos"] = np.asarray(s.q, float)
    terms["joint_vel"] = np.asarray(s.qd, float)
    pelvis_q = np.asarray(s.pelvis_quat, float)
    terms["pelvis_rotation"] = quat_to_rot6d(quat_mul(quat_conjugate(_heading(pelvis_q)),
                                                      pelvis_q))
    terms["pelvis_angular_velocity"] = np.asarray(s.pelvis_angular_velocity, float)
    if "pelvis_linear_velocity" in wanted:
        terms["pelvis_linear_velocity"] = quat_apply(
            quat_conjugate(pelvis_q), np.asarray(s.pelvis_linear_velocity, float))
    if "residual_link_poses" in wanted:
        g_p, g_q = _in_frame(robot_p, robot_q, p[1], q[1])  # (U)^-1 T in the world, per link
        terms["residual_link_poses"] = _pose9(g_p, g_q)
    if wanted & {"ref_joint_config", "residual_joint_config"}:
        rq = np.asarray(_require(inputs.retargeted_q, "retargeted_q", "ref_joint_config"), float)
        rqd = np.asarray(_require(inputs.retargeted_qd, "retargeted_qd", "ref_joint_config"),
                         float)
        terms["ref_joint_config"] = np.concatenate([rq, rqd])
        terms["residual_joint_config"] = np.concatenate([rq - s.q, rqd - s.qd])
    if "foot_contact_force" in wanted:
        share = _require(inputs.target_force_share, "target_force_share", "foot_contact_force")
        mass = _require(inputs.mass_kg, "mass_kg", "foot_contact_force")
        terms["foot_contact_force"] = np.concatenate(
            [np.asarray(share, float), measured_force_share(s.foot_forces, mass)])
    if wanted & {"gait_command", "gait_clock"}:
        gait = np.asarray(_require(inputs.gait, "gait", "gait_command"), float)
        terms["gait_command"], terms["gait_clock"] = gait[:3], gait[3:]
    return {name: terms[name] for name in layout.term_names}
