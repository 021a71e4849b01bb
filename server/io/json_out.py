"""JSON results out: to stdout, or to a file replaced atomically (an interrupted run never
leaves a half-written file)."""

from __future__ import annotations

import json
import os
import sys
from typing import Any


def write_json(result: Any, path: str, default=float) -> None:
    """Write `result` as indented JSON to `path`, or to stdout when `path` is '-'.

    Args:
        result: A JSON-ready object.
        path: Destination file, or '-'.
        default: Converter for values json does not know (numpy scalars become floats).
    """
    text = json.dumps(result, indent=2, default=default) + "\n"
    if path == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)
