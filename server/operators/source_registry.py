"""Operator sources by name: the one table of the streams the server can run in process.

A source is what `--source`, `POST /api/source` and the console's source panel choose. Three kinds
of name reach the loop:

- a registered in-process source, `NAME` or `NAME:ARGUMENT` (`synthetic`, `replay:FILE`): the
  server builds its stream itself (in lock-step runs the loop pumps it; in real time it is
  published over zenoh like any streamer);
- any other name: a source id published over zenoh by a streamer or device bridge on another
  process or machine (docs/wire-format.md).

Adding an in-process source is one module with a builder and one `register_source` call below;
the API, the command-line help and the console list what is registered. A builder has the
signature ``build(argument: str | None, operator) -> stream``, where `operator` carries the
synthetic operator's settings (attributes `body`, `motion`, `style`, `rate_hz`: `OperatorCfg`)
and the stream has `source` and `payloads_until(t_s)` (server/operators/streams.py).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from server.errors import ServerError

__all__ = [
    "ZENOH_SOURCE_USAGE",
    "SourceSpec",
    "make_stream",
    "register_source",
    "registered_sources",
    "source_spec",
    "source_usages",
]

#: How the help texts name a source that arrives over zenoh.
ZENOH_SOURCE_USAGE = "<zenoh source id>"


@dataclass(frozen=True, kw_only=True)
class SourceSpec:
    """Attributes:
    name: The registered name (`synthetic`; `replay` for `replay:FILE`).
    summary: One line for help texts and the console.
    builder: "module:function" of ``build(argument, operator) -> stream``.
    argument: Placeholder of the argument (`FILE`), None for a source without one.
    """

    name: str
    summary: str
    builder: str
    argument: str | None = None

    @property
    def usage(self) -> str:
        return f"{self.name}:{self.argument}" if self.argument else self.name


_REGISTRY: dict[str, SourceSpec] = {}


def register_source(spec: SourceSpec) -> SourceSpec:
    """Add `spec`; a second source under the same name is an error."""
    if spec.name in _REGISTRY:
        raise ValueError(f"a source named {spec.name!r} is already registered")
    if ":" in spec.name or not spec.name:
        raise ValueError(f"source name {spec.name!r} must be non-empty and hold no ':'")
    _REGISTRY[spec.name] = spec
    return spec


def registered_sources() -> tuple[SourceSpec, ...]:
    """Every registered in-process source, in registration order."""
    return tuple(_REGISTRY.values())


def source_usages() -> list[str]:
    """The names as a user writes them: ["synthetic", "replay:FILE", "<zenoh source id>"]."""
    return [spec.usage for spec in _REGISTRY.values()] + [ZENOH_SOURCE_USAGE]


def source_spec(name: str) -> tuple[SourceSpec, str | None] | None:
    """The spec and argument of an in-process source, or None for a zenoh source id.

    Raises:
        ServerError: A registered name with a missing or unexpected argument.
    """
    key, sep, argument = str(name).partition(":")
    spec = _REGISTRY.get(key)
    if spec is None:
        return None
    if spec.argument is None and sep:
        raise ServerError(f"source {key!r} takes no argument")
    if spec.argument is not None and not argument.strip():
        raise ServerError(f"{spec.usage} needs a {spec.argument}")
    return spec, (argument if spec.argument is not None else None)


def make_stream(name: str, operator):
    """The in-process stream of source `name`, or None when it arrives over zenoh."""
    found = source_spec(name)
    if found is None:
        return None
    spec, argument = found
    module, _, function = spec.builder.partition(":")
    return getattr(importlib.import_module(module), function)(argument, operator)


# --------------------------------------------------------------------------- built-in sources
register_source(SourceSpec(
    name="synthetic", summary="the synthetic operator (procedural motions, its motion switchable)",
    builder="server.operators.streams:build_synthetic_stream"))
register_source(SourceSpec(
    name="replay", summary="a replay file of wire messages, played at its recorded rate",
    builder="server.operators.streams:build_replay_stream", argument="FILE"))
