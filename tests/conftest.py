"""Shared test set-up: the G1 model files, and fixtures that are costly to build."""

from __future__ import annotations

import os
import pathlib

import pytest

_SHARED_MENAGERIE = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and (_SHARED_MENAGERIE / "unitree_g1").is_dir():
    # The Makefile sets this too; running pytest by hand should work the same.
    os.environ["MENAGERIE_ROOT"] = str(_SHARED_MENAGERIE)
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def robot_calibration():
    """The G1's calibration-pose link poses, from the model's kinematics."""
    from sim.calibration_pose import robot_calibration_pose

    return robot_calibration_pose()
