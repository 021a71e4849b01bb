"""The `extremcontrol` command line: one entry point, one subcommand per job."""

from server.cli.main import main

__all__ = ["main"]
