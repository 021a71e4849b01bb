"""Exceptions raised by `sim`."""


class SimError(Exception):
    """Base class of every error raised by `sim`."""


class ModelNotFoundError(SimError):
    """The G1 model files could not be found or downloaded."""


class UnknownJointError(SimError):
    """A joint name that the G1 model does not have."""

    def __init__(self, name: str, valid: list[str]):
        super().__init__(f"unknown joint {name!r}; the G1 joints are: {', '.join(valid)}")
        self.name = name
