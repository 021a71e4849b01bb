"""Calibrations as data: saved per operator as JSON, loaded instead of re-taken."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from controller.calibration import MappingCalibration
from controller.errors import CalibrationError
from server.errors import CommandRejected

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class CalibrationStore:
    """A folder of `<name>.json` calibrations.

    Args:
        folder: Where they live (created on first save).
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)

    def check_name(self, name: str) -> None:
        """Raise CommandRejected unless `name` can name a calibration file."""
        if not _NAME.match(name or ""):
            raise CommandRejected(f"calibration name {name!r} is not valid: use 1-64 letters, "
                                  "digits, '_', '-' or '.', starting with a letter or digit")

    def _path(self, name: str) -> Path:
        self.check_name(name)
        return self.folder / f"{name}.json"

    def names(self) -> list[str]:
        if not self.folder.is_dir():
            return []
        return sorted(p.stem for p in self.folder.glob("*.json"))

    def save(self, name: str, calibration: MappingCalibration) -> Path:
        """Write atomically; returns the file."""
        path = self._path(name)
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(calibration.to_dict(), indent=1))
        os.replace(tmp, path)
        return path

    def load(self, name: str) -> MappingCalibration:
        path = self._path(name)
        if not path.is_file():
            known = ", ".join(self.names()) or "none saved yet"
            raise CommandRejected(f"no calibration named {name!r} (known: {known})")
        return load_calibration_file(path)


def load_calibration_file(path: str | os.PathLike) -> MappingCalibration:
    """A calibration from a JSON file; a clear error if it is not one."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise CommandRejected(f"cannot read calibration {path}: {exc}") from None
    try:
        return MappingCalibration.from_dict(data)
    except CalibrationError as exc:
        raise CommandRejected(f"{path} is not a valid calibration: {exc}") from None
