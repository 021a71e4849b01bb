"""console: the operator's web console (viser). It renders snapshots and sends commands; it never
touches the simulation or the loop's state.
"""

from console.app import ConsoleCfg, ConsoleServer
from console.control import ControlArbiter
from console.errors import ConsoleError, NotInControl
from console.history import RollingSeries
from console.scene import RobotScene, ViewState
from console.theory_readout import THEORY_OMEGA, DelayRow, delay_rows, tuning_markdown

__all__ = [
    "THEORY_OMEGA",
    "ConsoleCfg",
    "ConsoleError",
    "ConsoleServer",
    "ControlArbiter",
    "DelayRow",
    "NotInControl",
    "RobotScene",
    "RollingSeries",
    "ViewState",
    "delay_rows",
    "tuning_markdown",
]
