"""console: the operator's web console (viser). It renders snapshots and sends commands; it never
touches the simulation or the loop's state.

The names below load on first use (PEP 562), so that `console.config` (the settings the command
line lists) can be imported without loading viser and the 3D scene.
"""

from __future__ import annotations

import importlib

_WHERE = {
    "THEORY_OMEGA": "console.theory_readout",
    "ConsoleCfg": "console.config",
    "ConsoleError": "console.errors",
    "ConsoleServer": "console.app",
    "ControlArbiter": "console.control",
    "DelayRow": "console.theory_readout",
    "NotInControl": "console.errors",
    "RobotScene": "console.scene",
    "RollingSeries": "console.history",
    "ViewState": "console.scene",
    "delay_rows": "console.theory_readout",
    "tuning_markdown": "console.theory_readout",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'console' has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name]), name)
