"""Exceptions raised by `server`."""


class ServerError(Exception):
    """Base class of every error raised on purpose by `server`."""


class CommandRejected(ServerError):
    """A command from the console or the API that was refused; nothing changed.

    The message says why and what would be accepted.
    """
