"""A clip of the six tracked links on disk: the `.npz` format `ClipOperator` plays.

Any capture converts to it (`server.operators.deepmimic` does for DeepMimic's motions): the six
links in LINK_NAMES order (pelvis, torso, left_hand, right_hand, left_foot, right_foot), in our
world frame (metres, Z up), orientations as unit quaternions (w, x, y, z) of each link's frame
in the world (any frame fixed to the link will do, as a tracker's mounting does: the calibration
takes the constant offset per link away; a DeepMimic link's frame is its Y-up one, turned up
whole, so an upright pelvis reads as a quarter turn about x), evenly spaced frames,
and one calibration sample (the pose of DESIGN.md: upright, both arms straight forward at
shoulder height) that the stream holds before the clip. Keys of the file:

    positions (T, 6, 3) float [m], quats (T, 6, 4) float (w, x, y, z), T >= 2
    calibration_positions (6, 3) [m], calibration_quats (6, 4)
    fps () float [frames/s], source () str (where the clip came from, one line)

Put it in data/clips/ as `<name>.npz` and `<name>` works wherever a clip name does
(`--clips`, `--held-out-clips`, docs/scripts/student_vs_loco_ik.py).
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["SixLinkClip", "read_six_link_clip", "write_six_link_clip"]


@dataclass(frozen=True)
class SixLinkClip:
    """A clip of our six links, as `ClipOperator` plays it.

    Attributes:
        positions: (T, 6, 3) [m], world frame, Z up, in LINK_NAMES order.
        quats: (T, 6, 4) (w, x, y, z), world frame.
        calibration_positions: (6, 3) [m]: the calibration pose of DESIGN.md (upright, both
            arms straight forward at shoulder height) where the first frame stands, facing
            its way.
        calibration_quats: (6, 4) (w, x, y, z): its orientations.
        fps: Frames per second.
        source: Where the clip came from (one line).
    """

    positions: np.ndarray
    quats: np.ndarray
    calibration_positions: np.ndarray
    calibration_quats: np.ndarray
    fps: float
    source: str


def write_six_link_clip(clip: SixLinkClip, path: Path) -> None:
    """Store `clip` as `.npz` (the keys are `SixLinkClip`'s fields), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial.npz")
    np.savez(partial, positions=clip.positions, quats=clip.quats,
             calibration_positions=clip.calibration_positions,
             calibration_quats=clip.calibration_quats, fps=clip.fps,
             source=clip.source)
    partial.replace(path)


def read_six_link_clip(path: Path) -> SixLinkClip:
    """A clip `write_six_link_clip` stored.

    Raises:
        ValueError: A file that does not load as `.npz`, without the fields, with the wrong
            shapes, NaN or infinite values, or quaternions that are not unit.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            clip = SixLinkClip(data["positions"].astype(float), data["quats"].astype(float),
                               data["calibration_positions"].astype(float),
                               data["calibration_quats"].astype(float),
                               float(data["fps"]), str(data["source"]))
    except KeyError as error:
        raise ValueError(f"{path} is not a six-link clip: no {error}") from None
    except (OSError, EOFError, ValueError, TypeError, AttributeError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path} is not a six-link clip: {type(error).__name__}: {error}"
                         ) from None
    frames = len(clip.positions) if clip.positions.ndim else 0
    if (frames < 2 or clip.positions.shape != (frames, 6, 3)
            or clip.quats.shape != (frames, 6, 4)
            or clip.calibration_positions.shape != (6, 3)
            or clip.calibration_quats.shape != (6, 4) or not clip.fps > 0.0):
        raise ValueError(f"{path}: a six-link clip needs positions (T, 6, 3), quats (T, 6, 4) "
                         "with T >= 2, calibration_positions (6, 3), calibration_quats (6, 4) "
                         "and fps > 0")
    arrays = (clip.positions, clip.quats, clip.calibration_positions, clip.calibration_quats)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise ValueError(f"{path}: a six-link clip holds NaN or infinite values")
    norms = np.linalg.norm(np.concatenate([clip.quats.reshape(-1, 4),
                                           clip.calibration_quats]), axis=1)
    if np.max(np.abs(norms - 1.0)) > 1e-3:
        raise ValueError(f"{path}: its quaternions are not unit (w, x, y, z) quaternions "
                         f"(norms {norms.min():.3f}-{norms.max():.3f})")
    return clip
