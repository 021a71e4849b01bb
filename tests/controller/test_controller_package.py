"""The package's face: every exported name imports, and no forbidden dependency is pulled in."""

import subprocess
import sys

import controller


def test_every_name_in_all_is_importable():
    for name in controller.__all__:
        assert hasattr(controller, name), name
    exec(f"from controller import {', '.join(controller.__all__)}", {})


def test_all_has_no_duplicates():
    assert len(set(controller.__all__)) == len(controller.__all__)


def test_link_constants_match_names():
    names = controller.LINK_NAMES
    assert names == ("pelvis", "torso", "left_hand", "right_hand", "left_foot", "right_foot")
    for index, name in enumerate(names):
        assert getattr(controller, name.upper()) == index


def test_errors_share_one_base():
    for name in ("CalibrationError", "DelayEstimationError", "ParameterError", "ShapeError"):
        assert issubclass(getattr(controller, name), controller.ControllerError)


def test_pure_math_imports_no_io_stack():
    # A fresh interpreter, so that other test modules' imports do not count.
    code = (
        "import sys, controller; "
        "print(','.join(m for m in ('mujoco', 'zenoh', 'viser', 'fastapi', 'torch', 'scipy') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
