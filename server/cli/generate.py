"""Command lines generated from the config dataclasses with tyro.

Every option of a generated command is a field of a config dataclass: its default is the field's
default and its help is the field's entry in the class docstring's "Attributes:" section, so a
setting is declared once, in its config. What the command line adds lives in a table of `Flag`s
kept here, in the CLI, and not in the configs: the flag a field goes by where it differs from the
field's name (`--gains` for `LoopCfg.gains_file`), flags inverted (`--fast` is `realtime` False),
narrower types for choices, fields given once per value, and fields left off the command line.
The configs therefore stay plain dataclasses that import nothing of tyro.

A parse error is one line, `extremcontrol serve: error: ...` (exit code 2), not tyro's framed
report: `parse` raises `UsageError` and the entry point prints it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import re
import sys
import typing
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Annotated, Any, TypeVar

__all__ = ["Flag", "UsageError", "attribute_docs", "parse"]

T = TypeVar("T")

# The packages whose dataclasses get their help from their "Attributes:" sections.
_PROJECT_PACKAGES = ("controller", "sim", "policies", "server", "console", "recordings")


class UsageError(ValueError):
    """A command line that does not parse; the message is one line."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class Flag:
    """How one config field appears on a command line.

    Attributes:
        name: The flag without its dashes, not prefixed by the field's parents ("gains" for
            `LoopCfg.gains_file`); None keeps the field's own name under its parents' prefix.
            For a nested config it is the prefix of its fields ("safety": --safety.hold-s).
        aliases: Further flags for the same field, with their dashes ("-o").
        help: Help text replacing the docstring's; a callable is called when help is shown.
        type: The type to parse instead of the field's (a `Literal` of the valid choices).
        metavar: The value's placeholder in the help.
        invert: A bool field given as its negation (`--fast` sets `realtime` to False).
        repeatable: A list field given once per value (`--connect A --connect B`); the field's
            default applies when the flag is not given at all.
        convert: Applied to the parsed value before the config is built; a ValueError it
            raises is a usage error.
        suppress: Not on the command line; the field keeps its default (or is set by another
            flag).
    """

    name: str | None = None
    aliases: tuple[str, ...] = ()
    help: str | Callable[[], str] | None = None
    type: Any = None
    metavar: str | None = None
    invert: bool = False
    repeatable: bool = False
    convert: Callable[[Any], Any] | None = None
    suppress: bool = False


#: Per config class, per field name, how the field appears.
FlagTable = Mapping[type, Mapping[str, Flag]]


def attribute_docs(cls: type) -> dict[str, str]:
    """Field name -> its text in the "Attributes:" section of `cls`'s docstring (and its bases').

    Accepts the section with or without a summary line above it and entries naming several
    fields ("omega_n, zeta: ..."); continuation lines are joined with spaces.
    """
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        docs.update(_parse_attributes(klass.__dict__.get("__doc__") or ""))
    return docs


_ENTRY = re.compile(r"^(\w+(?:\s*,\s*\w+)*)\s*(?:\([^)]*\))?\s*:\s*(.*)$")


def _parse_attributes(doc: str) -> dict[str, str]:
    lines = doc.expandtabs().splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip() == "Attributes:"), None)
    if start is None:
        return {}
    out: dict[str, str] = {}
    names: list[str] = []
    entry_indent: int | None = None
    for line in lines[start + 1:]:
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        text = line.strip()
        match = _ENTRY.match(text)
        if match and (entry_indent is None or indent <= entry_indent):
            entry_indent = indent
            names = [n.strip() for n in match.group(1).split(",")]
            for name in names:
                out[name] = match.group(2).strip()
        elif names and entry_indent is not None and indent > entry_indent:
            for name in names:
                out[name] = f"{out[name]} {text}".strip()
        else:
            break  # the next section, or the end of the list
    return out


def _with_markers(tp: Any, *markers: Any) -> Any:
    return Annotated[(tp, *markers)] if markers else tp


def _is_config(tp: Any) -> bool:
    """Whether a field of this type is a nested config (a dataclass, possibly Optional)."""
    return any(isinstance(t, type) and dataclasses.is_dataclass(t)
               for t in (tp, *typing.get_args(tp)))


def _registry(table: FlagTable, flat: Collection[type]):
    """A tyro ConstructorRegistry applying `table` (and the docstring help) to the configs;
    the fields of the configs in `flat` drop their parents' prefix."""
    import tyro
    from tyro.constructors import ConstructorRegistry, StructConstructorSpec

    registry = ConstructorRegistry()
    resolving: set[type] = set()

    @registry.struct_rule
    def configs(info):
        cls = info.type
        if (not isinstance(cls, type) or not dataclasses.is_dataclass(cls) or cls in resolving
                or cls.__module__.split(".")[0] not in _PROJECT_PACKAGES):
            return None
        # tyro's own dataclass rule builds the spec (defaults from the fields or the parent's
        # default instance); this rule only rewrites how each field is presented.
        resolving.add(cls)
        try:
            spec = ConstructorRegistry.get_struct_spec(info)
        finally:
            resolving.discard(cls)
        if not isinstance(spec, StructConstructorSpec):
            return spec
        flags = table.get(cls, {})
        unknown = set(flags) - {f.name for f in spec.fields}
        if unknown:
            raise TypeError(f"flag table names fields {sorted(unknown)} that "
                            f"{cls.__name__} does not have")
        docs = attribute_docs(cls)
        fields, post = [], {}
        for f in spec.fields:
            flag = flags.get(f.name, Flag())
            help_text = flag.help if flag.help is not None else docs.get(f.name, f.helptext)
            tp, default = (flag.type if flag.type is not None else f.type), f.default
            if flag.suppress:
                fields.append(dataclasses.replace(f, type=_with_markers(tp, tyro.conf.Suppress)))
                continue
            arg = {}
            if flag.name is not None:
                arg.update(name=flag.name, prefix_name=False)
            elif cls in flat and not _is_config(tp):
                arg.update(name=f.name, prefix_name=False)
            if flag.aliases:
                arg["aliases"] = flag.aliases
            if flag.metavar is not None:
                arg["metavar"] = flag.metavar
            markers: list[Any] = [tyro.conf.arg(**arg)] if arg else []
            if flag.invert:
                default = not default
            if flag.repeatable:
                markers.append(tyro.conf.UseAppendAction)
                help_text = _repeatable_help(help_text, default)
                post[f.name] = _restore_default(default)
                tp, default = tuple[str, ...], ()
            if flag.invert:
                post[f.name] = _chain(post.get(f.name), lambda v: not v)
            if flag.convert is not None:
                post[f.name] = _chain(post.get(f.name), flag.convert)
            fields.append(dataclasses.replace(f, type=_with_markers(tp, *markers),
                                              default=default, helptext=help_text))
        instantiate = spec.instantiate
        if post:
            def instantiate(_make=spec.instantiate, **kwargs):
                for name, fn in post.items():
                    if name in kwargs:
                        kwargs[name] = fn(kwargs[name])
                return _make(**kwargs)
        return StructConstructorSpec(instantiate=instantiate, fields=tuple(fields))

    return registry


def _chain(first: Callable | None, then: Callable) -> Callable:
    return then if first is None else (lambda value: then(first(value)))


def _restore_default(default: Any) -> Callable:
    def restore(values: tuple) -> Any:
        if values:
            return list(values)
        return list(default) if isinstance(default, (list, tuple)) else default

    return restore


def _repeatable_help(help_text, default):
    shown = ", ".join(map(str, default)) if isinstance(default, (list, tuple)) else default
    suffix = f"Default: {shown or 'none'}."

    def text() -> str:
        base = help_text() if callable(help_text) else (help_text or "")
        return f"{base} {suffix}".strip()

    return text


def parse(cls: type[T], argv: Sequence[str], *, prog: str, description: str | None = None,
          table: FlagTable | None = None, flat: Collection[type] = ()) -> T:
    """Parse `argv` into `cls` (a dataclass), presenting its fields as `table` says.

    The fields of the configs in `flat` (not their nested configs) are flags of their own name,
    without their parents' prefix (`--eta`, not `--server.loop.eta`); a nested config named in
    the table (`Flag(name="safety")`) prefixes its fields with that name.

    `--help` prints the help and exits 0.

    Raises:
        UsageError: The arguments do not parse or a value is invalid (one-line message).
    """
    import tyro

    registry = _registry(table or {}, frozenset(flat))
    captured = io.StringIO()
    try:
        # The registry as a context (not `registry=`) works with every tyro since 0.9.
        with contextlib.redirect_stderr(captured), registry:
            result = tyro.cli(cls, args=list(argv), prog=prog, description=description)
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise UsageError(_one_line(captured.getvalue())) from None
        sys.stderr.write(captured.getvalue())
        raise
    # Anything else tyro wrote (warnings) is passed on.
    sys.stderr.write(captured.getvalue())
    return result


_RULE = set("-─━═")


def _one_line(report: str) -> str:
    """The message of tyro's framed error report, on one line.

    The report is a title, a rule, the message, then rules and hints; the title sits in the top
    border with UTF-8 boxes and on a line of its own without (stdout not UTF-8).
    """
    blocks: list[list[str]] = []
    current: list[str] | None = None
    for raw in report.splitlines():
        text = raw.strip()
        if text.startswith("╭"):  # the top border, holding the title
            blocks.append([text.strip("╭╮─ ")])
            current = None
            continue
        text = text.strip("│┃|╰╯ ")
        if not text:
            continue
        if set(text) <= _RULE:
            current = None
            continue
        if current is None:
            current = []
            blocks.append(current)
        current.append(text)
    message = " ".join(blocks[1] if len(blocks) > 1 else (blocks[0] if blocks else []))
    return re.sub(r"\s+", " ", message).strip() or "invalid arguments"


def given(args, **kwargs: str) -> dict[str, Any]:
    """The keyword arguments that were given on an argparse command line: {kwarg: value} for
    each `kwarg=attribute` of `args` that is not None.

    The hand-written (argparse) commands leave their options' defaults at None and pass only
    what was given, so the default is the one of the function or config they call, declared
    once there.
    """
    return {k: getattr(args, a) for k, a in kwargs.items() if getattr(args, a) is not None}
