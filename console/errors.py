"""Exceptions raised by `console`."""


class ConsoleError(Exception):
    """Base class of every error raised on purpose by `console`."""


class NotInControl(ConsoleError):
    """A command from a browser that does not hold control; nothing was sent to the loop."""
