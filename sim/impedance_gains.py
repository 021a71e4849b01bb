"""The impedance gains file: calibrated M_eff, kp, kd per joint, and the model they belong to.

JSON, one object per joint, plus ω_n, ζ, the model's identity (robot, menagerie entry and
version, a hash of the model's physical parameters, pose, timestep) and how the calibration ran.
The project ships files for ω_n = 5, 10 and 15 (ζ = 1) in `sim/gains/`; the server loads the
ω_n = 10 one by default (`load_gains()`).
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from controller.gains import gains_from_impedance
from sim import g1
from sim.errors import SimError

GAINS_FORMAT = "extremcontrol-impedance-gains"
GAINS_VERSION = 1

# Compiled-model arrays that decide a joint's effective inertia and its motor limits.
_HASHED_FIELDS = ("body_parentid", "body_mass", "body_inertia", "body_ipos", "body_iquat",
                  "body_pos", "body_quat", "jnt_type", "jnt_axis", "jnt_pos", "dof_armature",
                  "dof_damping", "dof_frictionloss", "actuator_ctrlrange")


class GainsFileError(SimError):
    """A gains file that is missing, malformed, or made for another model."""


def regenerate_command(omega_n: float = 10.0, zeta: float = 1.0) -> str:
    """The command that rewrites the shipped gains file for (ω_n, ζ)."""
    name = default_gains_path(omega_n, zeta).name
    return (f"extremcontrol calibrate-impedance --omega-n {omega_n:g} --zeta {zeta:g} "
            f"--out sim/gains/{name}")


def gains_for(omega_n: float, zeta: float, m_eff) -> tuple[np.ndarray, np.ndarray]:
    """``kp = M ω_n^2``, ``kd = 2 ζ M ω_n`` (`controller.gains.gains_from_impedance`)."""
    return gains_from_impedance(m_eff, omega_n, zeta)


def default_gains_path(omega_n: float = 10.0, zeta: float = 1.0) -> Path:
    """Where the project's gains file for (ω_n, ζ) lives (it may not exist for other values)."""
    name = f"g1_omega{omega_n:g}_zeta{zeta:g}.json"
    return Path(str(resources.files("sim") / "gains" / name))


def model_hash(model: mujoco.MjModel, joint_names: list[str] | tuple[str, ...]) -> str:
    """A short hash of the model's inertial and joint parameters (not of its XML text).

    Values are rounded to 1e-9 so that the hash survives re-serialisation, and it does not see
    meshes or visuals, only what changes the dynamics of the joints.
    """
    digest = hashlib.sha256(",".join(joint_names).encode())
    for name in _HASHED_FIELDS:
        digest.update(np.round(np.asarray(getattr(model, name), dtype=float), 9).tobytes())
    return digest.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def _g1_hash_and_joints() -> tuple[str, tuple[str, ...]]:
    from sim.model import G1ModelCfg, actuated_joint_names, build_g1_spec

    spec = build_g1_spec(G1ModelCfg(base_mode="fixed", floor=False))
    names = tuple(actuated_joint_names(spec))
    return model_hash(spec.compile(), names), names


def g1_model_identity(pose: str = "stand", timestep: float = 0.001) -> dict[str, object]:
    """The identity of the fixed-base G1 that `sim.impedance` calibrates (model built once)."""
    import mujoco_menagerie

    return {"robot": g1.ROBOT_NAME, "entry": g1.MODEL_ENTRY,
            "menagerie_version": getattr(mujoco_menagerie, "__version__", "unknown"),
            "model_hash": _g1_hash_and_joints()[0], "base_mode": "fixed",
            "pose": pose, "timestep": timestep, "mujoco_version": mujoco.__version__}


@dataclass(frozen=True)
class JointImpedance:
    """One joint's calibration: M_eff [kg m^2], kp [N m/rad], kd [N m s/rad]."""

    m_eff: float
    kp: float
    kd: float


@dataclass(frozen=True)
class ImpedanceGains:
    """A gains file in memory.

    Attributes:
        joints: Joint name -> its impedance, in the model's joint order.
        omega_n: Natural frequency the gains were made for [rad/s].
        zeta: Damping ratio.
        model: Identity of the model (see `g1_model_identity`).
        procedure: How the calibration ran (environments, sweeps, convergence, seed, ...).
    """

    joints: dict[str, JointImpedance]
    omega_n: float
    zeta: float
    model: dict[str, object] = field(default_factory=dict)
    procedure: dict[str, object] = field(default_factory=dict)

    @property
    def joint_names(self) -> list[str]:
        return list(self.joints)

    def _column(self, attribute: str, joint_names) -> np.ndarray:
        names = self.joint_names if joint_names is None else list(joint_names)
        missing = [n for n in names if n not in self.joints]
        if missing:
            raise GainsFileError(f"the gains have no entry for {', '.join(missing)}")
        return np.array([getattr(self.joints[n], attribute) for n in names])

    def m_eff(self, joint_names=None) -> np.ndarray:
        """Effective inertias [kg m^2] in the order of `joint_names` (default: the file's)."""
        return self._column("m_eff", joint_names)

    def kp(self, joint_names=None) -> np.ndarray:
        """Stiffness [N m/rad] in the order of `joint_names`."""
        return self._column("kp", joint_names)

    def kd(self, joint_names=None) -> np.ndarray:
        """Damping [N m s/rad] in the order of `joint_names`."""
        return self._column("kd", joint_names)

    def to_dict(self) -> dict[str, object]:
        """The JSON content (a fresh structure: changing it leaves this object alone)."""
        return {"format": GAINS_FORMAT, "version": GAINS_VERSION, "omega_n": self.omega_n,
                "zeta": self.zeta, "model": copy.deepcopy(self.model),
                "procedure": copy.deepcopy(self.procedure),
                "joints": {n: {"m_eff": j.m_eff, "kp": j.kp, "kd": j.kd}
                           for n, j in self.joints.items()}}

    @classmethod
    def from_dict(cls, data: dict, source: str = "gains") -> ImpedanceGains:
        if not isinstance(data, dict) or data.get("format") != GAINS_FORMAT:
            raise GainsFileError(f"{source} is not an impedance gains file")
        if data.get("version") != GAINS_VERSION:
            raise GainsFileError(f"{source} has version {data.get('version')}; this build reads "
                                 f"version {GAINS_VERSION}")
        try:
            joints = {str(n): JointImpedance(float(j["m_eff"]), float(j["kp"]), float(j["kd"]))
                      for n, j in data["joints"].items()}
            gains = cls(joints=joints, omega_n=float(data["omega_n"]), zeta=float(data["zeta"]),
                        model=dict(data.get("model", {})),
                        procedure=dict(data.get("procedure", {})))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise GainsFileError(f"{source} is malformed: {exc!r}") from None
        values = np.array([[j.m_eff, j.kp, j.kd] for j in joints.values()])
        if not joints or not np.all(np.isfinite(values)) or np.any(values <= 0):
            raise GainsFileError(f"{source} has missing, non-finite or non-positive gains")
        return gains


def save_gains(gains: ImpedanceGains, path: str | os.PathLike) -> None:
    """Write `gains` as JSON; the file is replaced atomically (no half-written file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(gains.to_dict(), indent=2) + "\n")
    os.replace(tmp, path)


def load_gains(path: str | os.PathLike | None = None, *, joint_names=None,
               model_identity: dict[str, object] | None = None,
               check_model: bool = True) -> ImpedanceGains:
    """Read a gains file and check that it fits the model.

    Args:
        path: The file; the shipped ω_n = 10, ζ = 1 file if None.
        joint_names: Joints that must be present (default: the G1's 29 when checking the model).
        model_identity: What to compare the file's model with; the current G1
            (`g1_model_identity`, which builds the model) if None.
        check_model: Compare robot, menagerie entry and model hash with `model_identity`.

    Raises:
        GainsFileError: Missing or malformed file, another model, or missing joints; the
            message says how to regenerate it.
        FileNotFoundError: If `path` does not exist.
    """
    path = Path(path) if path is not None else default_gains_path()
    if not path.is_file():
        raise FileNotFoundError(f"no gains file at {path}")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise GainsFileError(f"cannot read gains file {path}: {exc}") from None
    gains = ImpedanceGains.from_dict(data, source=str(path))
    fix = f"regenerate it with `{regenerate_command(gains.omega_n, gains.zeta)}`"
    if check_model:
        if model_identity is None:
            model_identity = g1_model_identity()
        for key in ("robot", "entry", "model_hash"):
            if gains.model.get(key) != model_identity.get(key):
                raise GainsFileError(
                    f"{path} was calibrated for another model ({key} {gains.model.get(key)!r}, "
                    f"this model has {model_identity.get(key)!r}); {fix}")
        if joint_names is None and gains.model.get("robot") == g1.ROBOT_NAME:
            joint_names = _g1_hash_and_joints()[1]
    if joint_names is not None:
        missing = [n for n in joint_names if n not in gains.joints]
        if missing:
            raise GainsFileError(f"{path} has no gains for {', '.join(missing)}; {fix}")
    return gains
