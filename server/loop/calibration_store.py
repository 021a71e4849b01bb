"""Calibrations as data: saved per operator as JSON, loaded instead of re-taken.

Everything here touches the disk, so the loop calls it from a worker thread
(server/loop/command_handling.py), never from its own.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
import tempfile
from pathlib import Path

from controller.calibration import MappingCalibration
from controller.errors import CalibrationError
from server.errors import CommandRejected

# Used with fullmatch: `match` with `$` lets a trailing newline through ("ok\n").
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
MAX_CALIBRATION_BYTES = 1 << 20  # a calibration is about 1 kB of JSON


class CalibrationStore:
    """A folder of `<name>.json` calibrations.

    Args:
        folder: Where they live (created on first save).
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)

    def check_name(self, name: str) -> None:
        """Raise CommandRejected unless `name` can name a calibration file."""
        if not isinstance(name, str) or not _NAME.fullmatch(name):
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
        return self.commit_save(self.prepare_save(name, calibration))

    def prepare_save(self, name: str, calibration: MappingCalibration) -> tuple[Path, Path]:
        """The first half of `save`: write a new temporary file next to `name`'s; returns
        (temporary, final) for `commit_save` or `abandon_save`. Nothing named changes yet."""
        path = self._path(name)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            # A fresh file (O_EXCL), never an existing path that might be a FIFO or a link.
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=self.folder)
            with os.fdopen(fd, "w") as f:
                f.write(json.dumps(calibration.to_dict(), indent=1))
        except OSError as exc:
            raise CommandRejected(f"cannot save calibration {name!r} in {self.folder}: "
                                  f"{exc}") from None
        return Path(tmp), path

    def commit_save(self, prepared: tuple[Path, Path]) -> Path:
        """Rename a prepared file into place (atomic); returns the file."""
        tmp, path = prepared
        try:
            if path.is_dir() and not path.is_symlink():
                raise IsADirectoryError(f"{path} is a directory")
            os.replace(tmp, path)
        except OSError as exc:
            self.abandon_save(prepared)
            raise CommandRejected(f"cannot save calibration {path.stem!r}: {exc}") from None
        return path

    def abandon_save(self, prepared: tuple[Path, Path]) -> None:
        """Remove a prepared file that will not be committed."""
        with contextlib.suppress(OSError):
            os.unlink(prepared[0])

    def load(self, name: str) -> MappingCalibration:
        path = self._path(name)
        if not os.path.lexists(path):
            known = ", ".join(self.names()) or "none saved yet"
            raise CommandRejected(f"no calibration named {name!r} (known: {known})")
        return load_calibration_file(path)


def read_regular_file(path: str | os.PathLike, limit_bytes: int) -> bytes:
    """The bytes of `path`, which must be a regular file of at most `limit_bytes`.

    Raises:
        ValueError: "... is not a regular file" for a FIFO, a directory or a device (refused
            before opening, and again on the open file, which is opened with O_NONBLOCK so that
            a FIFO swapped in meanwhile cannot block the call), or a file over the limit.
        OSError: If it cannot be read.
    """
    if not stat.S_ISREG(os.stat(path).st_mode):
        raise ValueError(f"{path} is not a regular file")
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{path} is not a regular file")
        if info.st_size > limit_bytes:
            raise ValueError(f"{path} has {info.st_size} bytes, more than the "
                             f"{limit_bytes} a calibration may have")
        os.set_blocking(fd, True)
        data = f.read(limit_bytes + 1)
    if len(data) > limit_bytes:
        raise ValueError(f"{path} is longer than the {limit_bytes} bytes a calibration may have")
    return data


def load_calibration_file(path: str | os.PathLike) -> MappingCalibration:
    """A calibration from a JSON file (a regular file); a clear error if it is not one."""
    try:
        data = json.loads(read_regular_file(path, MAX_CALIBRATION_BYTES))
    except (OSError, ValueError, RecursionError) as exc:
        raise CommandRejected(f"cannot read calibration {path}: {exc}") from None
    try:
        return MappingCalibration.from_dict(data)
    except CalibrationError as exc:
        raise CommandRejected(f"{path} is not a valid calibration: {exc}") from None
