"""Which tracked device plays which SteamVR role: the roles file and the assignment (pure).

The polled bridges (`openvr`, `pico`) publish SteamVR-style bodies under the six roles the
server's default SteamVR map takes (docs/wire-format.md, *Which body feeds which link*). A device
is known by a key: its serial number (OpenVR devices, PICO motion trackers) or, for the PICO
headset and controllers, which have none in the SDK, a fixed name. A roles file maps keys to
roles::

    {"LHR-1A2B3C4D": "waist", "LHR-5E6F7A8B": "left_foot", "LHR-9C0D1E2F": "right_foot"}

A role the file names is played by that device only (untracked while it is absent); a role it
does not name goes to the device the SDK itself calls so (the headset, the left and right
controller); every other device is left out.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping

from server.operators.bridges.common import BridgeError

__all__ = ["MAX_ROLES_FILE_BYTES", "ROLES", "assign_roles", "describe_roles", "load_roles",
           "parse_roles"]

#: The six roles, in the order the bridges send them (the SteamVR streamer's order).
ROLES: tuple[str, ...] = ("hmd", "left_controller", "right_controller", "waist", "left_foot",
                          "right_foot")
MAX_ROLES_FILE_BYTES = 65536
_MAX_KEY = 128


def parse_roles(data: object, what: str) -> dict[str, str]:
    """Device key -> role from a parsed roles file.

    Raises:
        BridgeError: not an object, a key that is not a string of 1..128 characters, a role not
            in ROLES, or two devices for one role; the message names `what` (the file).
    """
    if not isinstance(data, dict):
        raise BridgeError(f"roles file {what}: must be a JSON object of serial -> role, for "
                          'example {"LHR-1A2B3C4D": "waist"}')
    played: dict[str, str] = {}
    for key, role in data.items():
        if not 0 < len(key) <= _MAX_KEY:
            raise BridgeError(f"roles file {what}: a serial must be 1..{_MAX_KEY} characters")
        if role not in ROLES:
            raise BridgeError(f"roles file {what}: {key!r} -> {role!r}; a role must be one of "
                              f"{', '.join(ROLES)}")
        if role in played:
            raise BridgeError(f"roles file {what}: {played[role]!r} and {key!r} both play "
                              f"{role}; give each role one device")
        played[role] = key
    return dict(data)


def load_roles(path: str | os.PathLike) -> dict[str, str]:
    """Device key -> role from a roles file.

    Raises:
        BridgeError: the file is missing, larger than 64 KiB, not JSON, or not a roles file.
    """
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_ROLES_FILE_BYTES + 1)
    except OSError as exc:
        raise BridgeError(f"roles file {os.fspath(path)}: cannot read it "
                          f"({exc.strerror or exc})") from None
    if len(raw) > MAX_ROLES_FILE_BYTES:
        raise BridgeError(f"roles file {os.fspath(path)}: larger than "
                          f"{MAX_ROLES_FILE_BYTES} bytes")
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise BridgeError(f"roles file {os.fspath(path)}: not JSON ({exc})") from None
    return parse_roles(data, os.fspath(path))


def assign_roles(devices: Iterable[tuple[str, str | None]], roles: Mapping[str, str]
                 ) -> tuple[dict[str, str | None], list[str]]:
    """Which device plays each role this frame.

    Args:
        devices: (key, the SDK's own role or None) of the devices present now.
        roles: The roles file (key -> role); may be empty.

    Returns:
        (played, left_out): role -> key for every role in ROLES (None when no device plays it;
        a role the file names keeps its key even while that device is absent); the keys of
        present devices that play no role, sorted.
    """
    present = dict(devices)
    by_file = {role: key for key, role in roles.items()}
    played: dict[str, str | None] = {}
    for role in ROLES:
        if role in by_file:
            played[role] = by_file[role]
            continue
        # A device the file names plays only its file role; ties go to the smallest key so
        # the choice does not depend on the SDK's enumeration order.
        own = sorted(k for k, r in present.items() if r == role and k not in roles)
        played[role] = own[0] if own else None
    taken = set(played.values())
    return played, sorted(k for k in present if k not in taken)


def describe_roles(played: Mapping[str, str | None], present: Iterable[str],
                   left_out: Iterable[str]) -> str:
    """One line for the bridge's first status line: who plays which role, who none.

    For example "hmd LHR-1, left_controller LHR-2, right_controller none, waist LHR-3 (not
    connected), ...; playing no role: LHR-9 (add it to the roles file)".
    """
    here = set(present)
    parts = []
    for role, key in played.items():
        if key is None:
            parts.append(f"{role} none")
        else:
            parts.append(f"{role} {key}" + ("" if key in here else " (not connected)"))
    text = ", ".join(parts)
    rest = sorted(left_out)
    if rest:
        text += f"; playing no role: {', '.join(rest)} (name them in a roles file)"
    return text
