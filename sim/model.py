"""The G1 MuJoCo model: loaded from mujoco-menagerie as an MjSpec and completed for simulation.

The menagerie's `g1_mjlab.xml` has no actuators, floor or keyframe. `build_g1_spec` adds torque
actuators with Unitree's effort limits, the motors' armature, a floor, the floating-base mode and
keyframes for the standing and calibration poses.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from sim import g1
from sim.errors import ModelNotFoundError, SimError
from sim.head_camera import add_head_camera
from sim.scenes import SCENES, add_scene

BaseMode = Literal["free", "fixed", "harness"]
BASE_MODES: tuple[str, ...] = ("free", "fixed", "harness")

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}

FREE_JOINT = "floating_base_joint"
HARNESS_BODY = "harness_target"
HARNESS_WELD = "harness"


@dataclass(kw_only=True)
class G1ModelCfg:
    """How to build the G1 model.

    Attributes:
        timestep: Physics step in [s]; the PD law runs every step.
        base_mode: "free" (the robot holds itself up), "fixed" (pelvis welded to the world at its
            standing height) or "harness" (pelvis pulled towards a mocap target by a weld
            constraint, a critically damped spring-damper).
        floor: Add a ground plane at z = 0.
        armature: Apply the motors' reflected inertia to the joints.
        harness_timeconst: Time constant of the harness spring in [s] (MuJoCo solref[0]).
        harness_dampratio: Damping ratio of the harness spring (MuJoCo solref[1]).
        integrator: "implicitfast" or "euler".
        offscreen_size: Offscreen framebuffer (width, height) in pixels, for rendering.
        scene: The task scene added to the model (sim/scenes.py): "none", "box", "paddle",
            "catch" or "kick".
    """

    timestep: float = 0.001
    base_mode: BaseMode = "free"
    floor: bool = True
    armature: bool = True
    harness_timeconst: float = 0.02
    harness_dampratio: float = 1.0
    integrator: Literal["euler", "implicitfast"] = "implicitfast"
    offscreen_size: tuple[int, int] = (640, 480)
    scene: str = "none"

    def __post_init__(self) -> None:
        if self.scene not in SCENES:
            raise SimError(f"unknown scene {self.scene!r}: choose one of {', '.join(SCENES)}")
        if self.base_mode not in BASE_MODES:
            raise ValueError(f"base_mode must be one of {BASE_MODES}, got {self.base_mode!r}")
        if not (1e-4 <= self.timestep <= 0.01):
            raise ValueError(f"timestep must be in [0.0001, 0.01] s, got {self.timestep}")
        if self.integrator not in _INTEGRATORS:
            raise ValueError(f"integrator must be one of {tuple(_INTEGRATORS)}")


def load_g1_spec() -> mujoco.MjSpec:
    """The menagerie's G1 (`unitree_g1` / `g1_mjlab`) as an editable MjSpec.

    Raises:
        ModelNotFoundError: with a one-line message saying what to set.
    """
    import mujoco_menagerie

    try:
        return mujoco_menagerie.get(g1.ROBOT_NAME).spec(g1.MODEL_ENTRY)
    except (mujoco_menagerie.MenagerieError, OSError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ModelNotFoundError(
            f"cannot load the G1 model ({g1.ROBOT_NAME}/{g1.MODEL_ENTRY}): {reason}. Set "
            "MENAGERIE_ROOT to a folder that holds unitree_g1/ (here: ../shared/menagerie) or "
            "allow mujoco-menagerie to download it."
        ) from None


def actuated_joint_names(spec: mujoco.MjSpec) -> list[str]:
    """The 29 hinge joints in model order (the project's joint order)."""
    return [j.name for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_HINGE]


def _add_floor(spec: mujoco.MjSpec) -> None:
    spec.add_texture(
        name="floor_checker", type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=300, height=300,
        rgb1=[0.22, 0.25, 0.28], rgb2=[0.30, 0.33, 0.36],
    )
    floor_material = spec.add_material(name="floor", texrepeat=[5, 5], reflectance=0.05)
    floor_material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_checker"
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="floor",
        condim=3, friction=[1.0, 0.005, 0.0001],
    )
    spec.worldbody.add_light(name="sun", pos=[0, 0, 3], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8],
                             castshadow=False)


def _add_actuators(spec: mujoco.MjSpec, joint_names: list[str], armature: bool) -> None:
    for name in joint_names:
        motor = g1.motor_for_joint(name)
        joint = spec.joint(name)
        joint.armature = motor.armature if armature else 0.0
        spec.add_actuator(
            name=name.removesuffix("_joint"), target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT, gear=[1, 0, 0, 0, 0, 0],
            ctrllimited=True, ctrlrange=[-motor.effort_limit, motor.effort_limit],
        )


def lowest_foot_point(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The lowest z of the feet's collision geoms in [m], from the kinematics in `data`."""
    feet = {model.body(g1.TRACKED_BODIES[4]).id, model.body(g1.TRACKED_BODIES[5]).id}
    lowest = np.inf
    for geom in range(model.ngeom):
        if model.geom_bodyid[geom] not in feet or not model.geom_contype[geom]:
            continue
        size = model.geom_size[geom]
        center_z = data.geom_xpos[geom][2]
        axis_z = data.geom_xmat[geom].reshape(3, 3)[2, 2]
        if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            lowest = min(lowest, center_z - size[0] - size[1] * abs(axis_z))
        elif model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_SPHERE:
            lowest = min(lowest, center_z - size[0])
        else:  # A box around the geom is conservative for any other shape.
            rot = data.geom_xmat[geom].reshape(3, 3)
            lowest = min(lowest, center_z - np.abs(rot[2]) @ model.geom_aabb[geom][3:])
    return float(lowest)


def standing_pelvis_height(spec: mujoco.MjSpec, pose: dict[str, float]) -> float:
    """Pelvis height in [m] at which the feet touch z = 0 in `pose` (pelvis upright)."""
    model = spec.compile()
    data = mujoco.MjData(model)
    free_adr = model.joint(FREE_JOINT).qposadr[0]
    for name, value in pose.items():
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_kinematics(model, data)
    return float(data.qpos[free_adr + 2] - lowest_foot_point(model, data))


def _pose_qpos(model: mujoco.MjModel, joint_names: list[str], pose: dict[str, float],
               pelvis_height: float, base_mode: str) -> np.ndarray:
    qpos = model.qpos0.copy()
    if base_mode != "fixed":
        adr = model.joint(FREE_JOINT).qposadr[0]
        qpos[adr:adr + 7] = [0, 0, pelvis_height, 1, 0, 0, 0]
    for name in joint_names:
        qpos[model.joint(name).qposadr[0]] = pose.get(name, 0.0)
    return qpos


def build_g1_spec(cfg: G1ModelCfg | None = None) -> mujoco.MjSpec:
    """The G1 ready to simulate: actuators, armature, floor, base mode, head camera, the task
    scene's objects, keyframes (the objects at their rest poses).

    Keyframes: "stand" (g1.STANDING_POSE) and "calibration" (g1.CALIBRATION_POSE), both with the
    feet on the floor and the pelvis at the origin's vertical.
    """
    cfg = cfg or G1ModelCfg()
    spec = load_g1_spec()
    spec.modelname = f"g1_{cfg.base_mode}" + ("" if cfg.scene == "none" else f"_{cfg.scene}")
    spec.option.timestep = cfg.timestep
    spec.option.integrator = _INTEGRATORS[cfg.integrator]
    spec.visual.global_.offwidth, spec.visual.global_.offheight = cfg.offscreen_size
    joint_names = actuated_joint_names(spec)
    stand_height = standing_pelvis_height(spec, g1.STANDING_POSE)
    calibration_height = standing_pelvis_height(spec, g1.CALIBRATION_POSE)

    if cfg.floor:
        _add_floor(spec)
    add_head_camera(spec)
    _add_actuators(spec, joint_names, cfg.armature)
    add_scene(spec, cfg.scene)  # after the robot: its joints keep their qpos addresses

    if cfg.base_mode == "fixed":
        spec.delete(spec.joint(FREE_JOINT))
        spec.body("pelvis").pos = [0, 0, stand_height]
    elif cfg.base_mode == "harness":
        target = spec.worldbody.add_body(name=HARNESS_BODY, mocap=True, pos=[0, 0, stand_height])
        target.add_site(name="harness_target_site", size=[0.02, 0, 0], rgba=[1, 0.6, 0, 0.5],
                        group=4)
        spec.add_equality(
            name=HARNESS_WELD, type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1="pelvis", name2=HARNESS_BODY,
            solref=[cfg.harness_timeconst, cfg.harness_dampratio],
            # anchor, relative position, relative quaternion (identity), torque scale
            data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0],
        )

    # Keyframes need the final qpos size, so compile once without them.
    model = spec.compile()
    for name, pose, height in (("stand", g1.STANDING_POSE, stand_height),
                               ("calibration", g1.CALIBRATION_POSE, calibration_height)):
        key = spec.add_key(name=name, qpos=_pose_qpos(model, joint_names, pose, height,
                                                      cfg.base_mode))
        key.ctrl = np.zeros(model.nu)
        if cfg.base_mode == "harness":
            key.mpos = [0, 0, height]
            key.mquat = [1, 0, 0, 0]
    return spec


def build_g1_model(cfg: G1ModelCfg | None = None) -> mujoco.MjModel:
    """Compiled `build_g1_spec(cfg)`: a model of the caller's own, which it may change."""
    return build_g1_spec(cfg).compile()


_SHARED: dict[tuple, mujoco.MjModel] = {}
_SHARED_LOCK = threading.Lock()


def shared_g1_model(cfg: G1ModelCfg | None = None) -> mujoco.MjModel:
    """The compiled model of `cfg`, compiled once per process and shared: read it, never write it
    (every G1Sim of the same configuration steps its own MjData on it, as MuJoCo intends).

    Why shared rather than compiled or copied per simulation: compiling reads the menagerie's
    files and copying moves its ~70 MB of mesh data, and both hold Python's GIL for 0.3-1 s. A
    server that builds a new simulation on a worker thread (a policy switch) would stall its loop
    thread that long; fetching a shared model takes microseconds, and the server compiles its
    models before its loop runs. Use `build_g1_model` for a model to change.
    """
    cfg = cfg or G1ModelCfg()
    key = dataclasses.astuple(cfg)
    with _SHARED_LOCK:
        model = _SHARED.get(key)
        if model is None:
            model = _SHARED[key] = build_g1_model(cfg)
        return model
