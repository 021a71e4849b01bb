"""Task scenes: objects added to the G1's model through MjSpec, with a reset and a success signal.

A scene is a name (`--scene NAME`) whose `build` adds bodies and geoms to the G1's spec before it
is compiled (`sim.model.build_g1_spec`), and whose `SceneRuntime` puts the objects where a task
starts (`reset`), reads their state for the tick record (`object_state`) and says whether the
task succeeded (`update`, once per policy tick). Every movable object is a body with a free joint
added after the robot's, so the robot's joint order and qpos addresses are those of the empty
scene; a static object (the table) is a world geom.

- `none`: the robot alone.
- `box`: a 0.75 m table with a 0.30 kg box; success: the box raised ≥ `LIFT_M` above its rest.
- `paddle`: a rimmed paddle on the right hand and a 40 mm, 2.7 g ball; success:
  `PADDLE_STREAK` bounces in a row that each reach `BOUNCE_APEX_M` above the paddle.
- `catch`: a 65 mm, 58 g ball thrown at the robot's chest at `--throw-speed`; success: a hand
  touched it in flight (caught or returned).
- `kick`: a 0.22 m, 0.43 kg ball on the floor before the right foot; success: it moved
  ≥ `KICK_M` from where it lay.

Units: metres, seconds, kilograms; object state rows are (position (3) world [m], quaternion
(4) w x y z, linear velocity (3) world [m/s], angular velocity (3) body frame [rad/s]), MuJoCo's
free-joint qpos and qvel.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from sim.errors import SimError

OBJECT_STATE_SIZE = 13
"""Values per object in `SceneRuntime.object_state`: position, quaternion, linear, angular."""
GRAVITY = 9.81

TABLE_TOP_M = 0.75
"""Height of the `box` scene's table top [m]."""
BOX_HALF_M = (0.07, 0.11, 0.07)
"""Half sizes of the `box` scene's box (x forward, y across the robot's hands, z) [m]."""
BOX_REST = (0.42, 0.0, TABLE_TOP_M + BOX_HALF_M[2])
LIFT_M = 0.10
"""The box counts as lifted this far above its rest height [m] (it is counted again once it
has come back below half of it)."""

BALL_RADIUS_M = 0.02
PADDLE_RADIUS_M = 0.11
PADDLE_DROP_M = 0.20
"""At a reset the `paddle` ball starts this far above the paddle's centre, at rest [m]: its first
bounce off a still paddle reaches e² × 0.20 = 0.16 m, below `BOUNCE_APEX_M`, so only a hit
counts."""
BOUNCE_APEX_M = 0.20
"""A bounce counts when the ball leaves the paddle for an apex this far above it [m]."""
PADDLE_STREAK = 3
"""Bounces in a row for the `paddle` scene's success."""
PADDLE_RESTITUTION = 0.9
RIM_HEIGHT_M = 0.03
"""Height of the paddle's rim above its face [m]."""
RIM_SEGMENTS = 16

CATCH_RADIUS_M = 0.0325
CATCH_FROM = (2.5, 0.0, 1.20)
"""Where the `catch` ball is thrown from (world, in front of the robot) [m]."""
CATCH_AIM = (0.30, 0.0, 0.90)
"""Where it is aimed at: in front of the robot's chest, below the hands of the calibration pose,
so that a robot that does not move its hands lets it hit its chest [m]."""
THROW_SPEED_MPS = 4.0
"""Default horizontal speed of a throw [m/s]; `SceneRuntime.reset(throw_speed_mps=...)`."""
THROW_SPEED_RANGE = (1.0, 12.0)
HOLD_S = 1.0
"""The `paddle` ball hangs above the paddle, and the `catch` ball waits at the thrower, until the
operator has been teleoperating (engaged) for this long since the reset [s]: a ball dropped on
the standing robot's lowered paddle, or thrown before anyone drives the robot, is no attempt."""
RETHROW_AFTER_S = 2.0
"""A `catch` ball that has landed or flown past is thrown again this long after [s]."""
HIT_DV_MPS = 0.3
"""A change of the ball's velocity between two ticks beyond gravity's, near a robot part, is a
hit [m/s]."""
HIT_REACH_M = 0.12
"""How close to a hand link's origin the ball's surface must have come, on its path since the
last tick, for a hit [m]."""

KICK_RADIUS_M = 0.11
KICK_REST = (0.32, -0.13, KICK_RADIUS_M)
KICK_M = 0.5
"""The `kick` ball counts as kicked once this far (horizontally) from where it lay [m]."""

def _bouncy_solref(restitution: float, contact_s: float = 0.008) -> list[float]:
    """MuJoCo's direct (negative) solref for a contact with this coefficient of restitution:
    a spring-damper of the given half-period [s], ζ from e = exp(-πζ / √(1-ζ²))."""
    log_e = np.log(restitution)
    zeta = -log_e / np.sqrt(np.pi**2 + log_e**2)
    omega = np.pi / contact_s
    return [-omega**2, -2.0 * zeta * omega]


@dataclass(frozen=True)
class SceneStatus:
    """What a scene's task looks like after a tick.

    Attributes:
        scene: The scene's name.
        success: The task succeeded since the last reset.
        count: The scene's tally: lifts (`box`), bounces in the current streak (`paddle`),
            touched throws (`catch`), kicks (`kick`).
        best: The best of `count` since the last reset (`paddle`: the longest streak).
        attempts: Resets, and throws for `catch`, since the scene was built.
        text: One line for people.
    """

    scene: str
    success: bool = False
    count: int = 0
    best: int = 0
    attempts: int = 0
    text: str = ""

    def as_dict(self) -> dict:
        return {"scene": self.scene, "success": self.success, "count": self.count,
                "best": self.best, "attempts": self.attempts, "text": self.text}


@dataclass(frozen=True)
class TaskScene:
    """A scene: what it adds to the model and what its task is.

    Attributes:
        name: `--scene NAME`.
        summary: One line for `--help` and the console.
        objects: Body names of its movable objects, in the order of `object_state`'s rows.
        build: Adds the scene to an MjSpec (the G1 without actuators yet).
    """

    name: str
    summary: str
    objects: tuple[str, ...] = ()
    build: Callable[[mujoco.MjSpec], None] = field(default=lambda spec: None, repr=False)


def _free_body(spec: mujoco.MjSpec, name: str, pos, **geom) -> mujoco.MjsBody:
    body = spec.worldbody.add_body(name=name, pos=list(pos))
    body.add_freejoint(name=f"{name}_free")
    body.add_geom(name=name, **geom)
    return body


def _build_box(spec: mujoco.MjSpec) -> None:
    half_top = (0.22, 0.40, 0.02)
    spec.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, rgba=[0.55, 0.42, 0.30, 1],
        size=list(half_top), pos=[0.55, 0.0, TABLE_TOP_M - half_top[2]],
        friction=[1.0, 0.005, 0.0001])
    for i, (x, y) in enumerate([(0.36, 0.36), (0.36, -0.36), (0.74, 0.36), (0.74, -0.36)]):
        spec.worldbody.add_geom(
            name=f"table_leg{i}", type=mujoco.mjtGeom.mjGEOM_BOX, rgba=[0.45, 0.34, 0.25, 1],
            size=[0.02, 0.02, (TABLE_TOP_M - 0.04) / 2], pos=[x, y, (TABLE_TOP_M - 0.04) / 2],
            contype=0, conaffinity=0)
    _free_body(spec, "box", BOX_REST, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(BOX_HALF_M),
               mass=0.30, rgba=[0.90, 0.45, 0.10, 1], friction=[1.2, 0.005, 0.0001],
               condim=4)


def _build_paddle(spec: mujoco.MjSpec) -> None:
    hand = spec.body("right_wrist_yaw_link")
    # The paddle's face is level when the hand is held as in the calibration pose (arm forward):
    # there the hand's local axis (0, -0.28, 0.96) points up (measured on the model, see
    # `paddle_normal_in_hand`), so the paddle's normal is that axis.
    normal = np.asarray(PADDLE_NORMAL_IN_HAND)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, normal)
    centre = np.array([0.13, 0.0, 0.0]) + 0.045 * normal
    hand.add_geom(name="paddle", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                  size=[PADDLE_RADIUS_M, 0.005, 0], pos=centre.tolist(), quat=quat.tolist(),
                  mass=0.08, rgba=[0.75, 0.10, 0.10, 1], priority=1, condim=3,
                  solref=_bouncy_solref(PADDLE_RESTITUTION), solimp=[0.99, 0.99, 0.001, 0.5, 2])
    # A low rim: a tilt of 0.01 rad (what the arm's tracking leaves) gives the ball ~0.05 m/s
    # sideways per bounce, so without it even a perfect rhythm loses the ball within a few
    # bounces; with it a ball off centre is turned back, as a player's wrist would.
    axes = np.linalg.svd(normal[None, :])[2][1:]  # two unit vectors in the paddle's plane
    rim = [centre + RIM_HEIGHT_M * normal + PADDLE_RADIUS_M * (np.cos(a) * axes[0]
                                                              + np.sin(a) * axes[1])
           for a in np.linspace(0, 2 * np.pi, RIM_SEGMENTS + 1)]
    for i in range(RIM_SEGMENTS):
        hand.add_geom(name=f"paddle_rim{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=[*rim[i], *rim[i + 1]], size=[0.005, 0, 0], mass=0.002,
                      rgba=[0.55, 0.08, 0.08, 1], priority=1, condim=3,
                      solref=[0.02, 1.0])  # soft: it stops a ball, it does not fling it
    hand.add_geom(name="paddle_handle", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                  fromto=[0.08, 0, 0, *(centre - 0.6 * PADDLE_RADIUS_M * np.array([1, 0, 0]))],
                  size=[0.012, 0, 0], mass=0.02, rgba=[0.4, 0.25, 0.15, 1], contype=0,
                  conaffinity=0)
    _free_body(spec, "ball", (0.4, -0.15, 1.4), type=mujoco.mjtGeom.mjGEOM_SPHERE,
               size=[BALL_RADIUS_M, 0, 0], mass=0.0027, rgba=[1.0, 0.95, 0.85, 1], condim=3,
               solimp=[0.99, 0.99, 0.001, 0.5, 2], friction=[0.3, 0.005, 0.0001])


def _build_catch(spec: mujoco.MjSpec) -> None:
    _free_body(spec, "ball", (CATCH_FROM[0], CATCH_FROM[1], CATCH_RADIUS_M),
               type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[CATCH_RADIUS_M, 0, 0], mass=0.058,
               rgba=[0.80, 0.95, 0.20, 1], condim=6, friction=[1.0, 0.01, 0.001],
               solref=[0.01, 0.3])


def _build_kick(spec: mujoco.MjSpec) -> None:
    _free_body(spec, "ball", KICK_REST, type=mujoco.mjtGeom.mjGEOM_SPHERE,
               size=[KICK_RADIUS_M, 0, 0], mass=0.43, rgba=[0.95, 0.95, 0.95, 1], condim=6,
               friction=[0.8, 0.01, 0.001], solref=[0.02, 0.4])


PADDLE_NORMAL_IN_HAND = (0.0, -0.2818, 0.9595)
"""The right hand link's axis that points up in the calibration pose (unit)."""

SCENES: dict[str, TaskScene] = {s.name: s for s in (
    TaskScene("none", "the G1 alone on the floor"),
    TaskScene("box", "a table with a box to lift with both hands", ("box",), _build_box),
    TaskScene("paddle", "a paddle on the right hand and a ball to keep bouncing", ("ball",),
              _build_paddle),
    TaskScene("catch", "a ball thrown at the robot, to catch or return", ("ball",),
              _build_catch),
    TaskScene("kick", "a ball on the floor in front of the right foot, to kick", ("ball",),
              _build_kick),
)}


def scene_spec(name: str) -> TaskScene:
    """The scene called `name`; SimError names the known ones otherwise."""
    try:
        return SCENES[name]
    except (KeyError, TypeError):
        raise SimError(f"unknown scene {name!r}: choose one of {', '.join(SCENES)}") from None


def add_scene(spec: mujoco.MjSpec, name: str) -> None:
    """Add scene `name`'s objects to the G1's spec (before its keyframes are made)."""
    scene_spec(name).build(spec)


def check_throw_speed(speed_mps: float) -> float:
    """`speed_mps` if it is a usable horizontal throw speed [m/s], else ValueError in words."""
    low, high = THROW_SPEED_RANGE
    if not (np.isfinite(speed_mps) and low <= speed_mps <= high):
        raise ValueError(f"throw speed {speed_mps} m/s is outside the allowed {low:g}-{high:g} m/s")
    return float(speed_mps)


def throw_velocity(start, aim, speed_mps: float) -> np.ndarray:
    """(3,) launch velocity [m/s] of a ballistic throw from `start` that passes through `aim`
    with horizontal speed `speed_mps` (no drag): flight time T = d / v, vz from z(T) = aim."""
    start, aim = np.asarray(start, float), np.asarray(aim, float)
    horizontal = aim[:2] - start[:2]
    distance = float(np.linalg.norm(horizontal))
    flight_s = distance / speed_mps
    vz = (aim[2] - start[2] + 0.5 * GRAVITY * flight_s**2) / flight_s
    return np.array([*(horizontal / distance * speed_mps), vz])


class SceneRuntime:
    """The objects of one scene in one simulation: reset, state, success.

    Args:
        scene: The scene's name.
        model: The compiled model it was added to.
    """

    def __init__(self, scene: str, model: mujoco.MjModel):
        self.spec = scene_spec(scene)
        self.name = self.spec.name
        self.objects = self.spec.objects
        self._qpos = [int(model.jnt_qposadr[model.body(b).jntadr[0]]) for b in self.objects]
        self._qvel = [int(model.jnt_dofadr[model.body(b).jntadr[0]]) for b in self.objects]
        self._rest = [model.qpos0[a:a + 7].copy() for a in self._qpos]
        hands = ("left_wrist_yaw_link", "right_wrist_yaw_link")
        feet = ("left_ankle_roll_link", "right_ankle_roll_link")
        self._hands = [model.body(b).id for b in hands]
        self._feet = [model.body(b).id for b in feet]
        self._paddle = model.geom("paddle").id if scene == "paddle" else None
        self.throw_speed_mps = THROW_SPEED_MPS
        self.attempts = 0
        self._clear()

    def clear_tally(self) -> None:
        """Start the task's tally (success, count, best) afresh, the objects as they are (a
        recording's episode starts with it: its success is its own)."""
        self._count = self._best = 0
        self._success = False

    def _clear(self) -> None:
        self.clear_tally()
        self._prev_v: np.ndarray | None = None
        self._prev_t: float | None = None
        self._prev_p: np.ndarray | None = None
        self._armed = True  # box: may count a lift; catch: not yet touched this throw
        self._done_since: float | None = None
        self._released_since: float | None = None
        self._waiting = self.name in ("paddle", "catch")  # held until the operator drives
        self._wrote = False

    # ------------------------------------------------------------------ state
    def object_state(self, data: mujoco.MjData) -> np.ndarray:
        """(objects, 13): position, quaternion (w x y z), linear velocity (world) [m/s],
        angular velocity (body frame) [rad/s] of every movable object, `objects` order."""
        out = np.empty((len(self.objects), OBJECT_STATE_SIZE))
        for i, (a, v) in enumerate(zip(self._qpos, self._qvel, strict=True)):
            out[i, :7] = data.qpos[a:a + 7]
            out[i, 7:] = data.qvel[v:v + 6]
        return out

    def set_object_state(self, data: mujoco.MjData, state: np.ndarray) -> None:
        """Write (objects, 13) rows back (the video export poses recorded objects with it)."""
        state = np.asarray(state, float).reshape(len(self.objects), OBJECT_STATE_SIZE)
        for i, (a, v) in enumerate(zip(self._qpos, self._qvel, strict=True)):
            data.qpos[a:a + 7] = state[i, :7]
            data.qvel[v:v + 6] = state[i, 7:]

    # ------------------------------------------------------------------ reset
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData,
              throw_speed_mps: float | None = None) -> None:
        """Put the objects where the task starts (the robot is left as it is); refreshes the
        kinematics. `catch` throws a ball at `throw_speed_mps` (or the last speed)."""
        if throw_speed_mps is not None:
            self.throw_speed_mps = check_throw_speed(throw_speed_mps)
        self._clear()
        self.attempts += 1
        for a, v, rest in zip(self._qpos, self._qvel, self._rest, strict=True):
            data.qpos[a:a + 7] = rest
            data.qvel[v:v + 6] = 0.0
        if self.name == "paddle":
            mujoco.mj_kinematics(model, data)
            self._hang(data)
        mujoco.mj_forward(model, data)

    def _hang(self, data: mujoco.MjData) -> None:
        """The paddle ball at rest `PADDLE_DROP_M` above the paddle's centre."""
        a, v = self._qpos[0], self._qvel[0]
        data.qpos[a:a + 3] = data.geom_xpos[self._paddle] + [0, 0, PADDLE_DROP_M]
        data.qpos[a + 3:a + 7] = [1, 0, 0, 0]
        data.qvel[v:v + 6] = 0.0

    def _throw(self, data: mujoco.MjData) -> None:
        a, v = self._qpos[0], self._qvel[0]
        data.qpos[a:a + 7] = [*CATCH_FROM, 1, 0, 0, 0]
        data.qvel[v:v + 3] = throw_velocity(CATCH_FROM, CATCH_AIM, self.throw_speed_mps)
        data.qvel[v + 3:v + 6] = 0.0
        self._armed, self._done_since = True, None
        self._prev_v = self._prev_p = None

    # ------------------------------------------------------------------ success
    def update(self, model: mujoco.MjModel, data: mujoco.MjData, driven: bool = True
               ) -> tuple[SceneStatus, bool]:
        """The task's state now, and whether the objects' state was written (then the caller
        refreshes the kinematics); call once per policy tick (hits are found from the change
        of the ball's velocity since the last call).

        Args:
            driven: The operator drives the robot now (engaged). The `paddle` ball hangs above
                the paddle and the `catch` ball waits until that has lasted `HOLD_S`; `catch`
                throws again by itself `RETHROW_AFTER_S` after a ball has landed or passed.
        """
        t = float(data.time)
        if self.name == "none":
            return SceneStatus("none", attempts=self.attempts), False
        if self._waiting:
            if not driven:
                self._released_since = None
            elif self._released_since is None:
                self._released_since = t
            if self._released_since is None or t - self._released_since < HOLD_S:
                if self.name == "paddle":
                    self._hang(data)
                return SceneStatus(self.name, attempts=self.attempts,
                                   text="waiting for the operator"), self.name == "paddle"
            self._waiting = False
            if self.name == "catch":
                self._throw(data)
                return SceneStatus(self.name, attempts=self.attempts, text="thrown"), True
        state = self.object_state(data)[0]
        position, velocity = state[:3], state[7:10]
        dt = None if self._prev_t is None else t - self._prev_t
        # What gravity alone would have changed since the last tick.
        hit = False
        if self._prev_v is not None and dt is not None and dt > 0:
            unexplained = velocity - self._prev_v - np.array([0, 0, -GRAVITY * dt])
            hit = float(np.linalg.norm(unexplained)) > HIT_DV_MPS
        previous_v = self._prev_v
        if self.name == "box":
            text = self._update_box(position)
        elif self.name == "paddle":
            text = self._update_paddle(data, position, velocity, previous_v)
        elif self.name == "catch":
            text = self._update_catch(model, data, t, position, velocity, hit)
        else:
            text = self._update_kick(position)
        self._prev_v, self._prev_t, self._prev_p = velocity.copy(), t, position.copy()
        self._best = max(self._best, self._count)
        wrote = self._wrote
        self._wrote = False
        return (SceneStatus(self.name, self._success, self._count, self._best, self.attempts,
                            text), wrote)

    def _update_box(self, position: np.ndarray) -> str:
        lift = float(position[2] - BOX_REST[2])
        if self._armed and lift >= LIFT_M:
            self._count += 1
            self._success = True
            self._armed = False
        elif lift < LIFT_M / 2:
            self._armed = True
        return f"box {100 * lift:+.0f} cm, lifted {self._count}×"

    def _update_paddle(self, data, position, velocity, previous_v) -> str:
        paddle = data.geom_xpos[self._paddle]
        above = float(position[2] - paddle[2])
        across = float(np.linalg.norm(position[:2] - paddle[:2]))
        if above < -0.15 or position[2] < BALL_RADIUS_M + 0.005:
            self._count = 0  # dropped: the streak ends
        elif (previous_v is not None and previous_v[2] <= 0.0 < velocity[2]
              and across < PADDLE_RADIUS_M + BALL_RADIUS_M and above < 0.12):
            apex = above + velocity[2] ** 2 / (2 * GRAVITY)
            self._count = self._count + 1 if apex >= BOUNCE_APEX_M else 0
        if self._count >= PADDLE_STREAK:
            self._success = True
        return f"{self._count} bounces in a row (best {max(self._best, self._count)})"

    def _near(self, data, bodies, position, radius) -> bool:
        """Whether the ball's path since the last tick came within reach of one of `bodies`
        (a ball at 4 m/s travels 8 cm in a tick: its position now may be past the hand)."""
        start = position if self._prev_p is None else self._prev_p
        path = position - start
        for b in bodies:
            s = 0.0 if not path.any() else float(np.clip(
                (data.xpos[b] - start) @ path / (path @ path), 0.0, 1.0))
            if np.linalg.norm(data.xpos[b] - (start + s * path)) - radius < HIT_REACH_M:
                return True
        return False

    def _update_catch(self, model, data, t, position, velocity, hit) -> str:
        if hit and self._armed and position[2] > CATCH_RADIUS_M + 0.02 \
                and self._near(data, self._hands, position, CATCH_RADIUS_M):
            self._armed = False
            self._count += 1
            self._success = True
        landed = position[2] < CATCH_RADIUS_M + 0.01 and abs(velocity[2]) < 0.5
        gone = position[0] < -1.0 or np.linalg.norm(position[:2]) > 4.0
        if landed or gone:
            if self._done_since is None:
                self._done_since = t
            elif t - self._done_since >= RETHROW_AFTER_S:
                self._throw(data)
                self._wrote = True
                self.attempts += 1
        else:
            self._done_since = None
        return (f"{self._count} of {self.attempts} throws touched "
                f"({self.throw_speed_mps:g} m/s)")

    def _update_kick(self, position: np.ndarray) -> str:
        moved = float(np.linalg.norm(position[:2] - np.asarray(KICK_REST[:2])))
        if moved >= KICK_M and not self._success:
            self._count += 1
            self._success = True
        return f"ball moved {moved:.2f} m" + (" (kicked)" if self._success else "")
