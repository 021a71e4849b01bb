"""The task scene in words: the Scene tab's read-out, the header's part, the throw speed field.

Pure functions of `snapshot.status["scene"]` ({"scene", "success", "count", "best", "attempts",
"text", "objects", "throw_speed_mps"}, sim/scenes.py's SceneStatus) and of what was typed, so
they are tested alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from sim.scenes import SCENES, THROW_SPEED_RANGE, check_throw_speed

# Each scene's tally (SceneStatus.count) in words: what was counted since the last reset.
TALLY: dict[str, str] = {"box": "lifted {n}×", "paddle": "{n} bounces in a row",
                         "catch": "touched {n} throws", "kick": "kicked {n}×"}
THROW_HINT = (f"the catch scene's throw speed, horizontal, {THROW_SPEED_RANGE[0]:g}–"
              f"{THROW_SPEED_RANGE[1]:g} m/s; taken by Use this scene and by Reset")


def scene_summary(name: str) -> str:
    """The scene's one line ("a table with a box to lift with both hands"), "" if unknown."""
    scene = SCENES.get(name)
    return scene.summary if scene is not None else ""


def tally_text(name: str, count: object) -> str:
    """"lifted 2×", "3 bounces in a row"; "" for a scene without a task."""
    form = TALLY.get(name)
    if form is None or not isinstance(count, int):
        return ""
    return form.format(n=count)


def _speed_text(scene: Mapping) -> str:
    speed = scene.get("throw_speed_mps")
    return f"{speed:g} m/s" if isinstance(speed, int | float) and math.isfinite(speed) else "–"


def scene_markdown(scene: Mapping | None) -> str:
    """The Scene tab's read-out: the task, success, tally, best, attempts, the scene's own line."""
    if not scene or not scene.get("scene"):
        return "The loop reports no task scene."
    name = str(scene["scene"])
    summary = scene_summary(name)
    if name == "none":
        return f"Scene **none**: {summary or 'no objects'}, no task."
    best = scene.get("best")
    rows = [
        f"Scene **{name}**: {summary}" if summary else f"Scene **{name}**", "",
        "| | |", "|---|---|",
        f"| task | {'✔ success' if scene.get('success') else '○ not yet'} |",
        f"| so far | {tally_text(name, scene.get('count', 0)) or '–'} |",
        f"| best | {tally_text(name, best) if isinstance(best, int) else '–'} |",
        f"| attempts | {scene.get('attempts', 0)} (resets{', throws' if name == 'catch' else ''})"
        " |",
    ]
    text = str(scene.get("text") or "").replace("|", "/")
    if text:
        rows.append(f"| now | {text} |")
    if name == "catch":
        rows.append(f"| throw speed | {_speed_text(scene)} |")
    objects = ", ".join(str(o) for o in scene.get("objects") or ())
    if objects:
        rows.append(f"| objects | {objects} |")
    return "\n".join(rows)


def scene_header_text(scene: Mapping | None) -> str:
    """The header's part: "scene **box** ✔ success · lifted 1×"; "" without a task scene."""
    if not scene or scene.get("scene") in (None, "", "none"):
        return ""
    name = str(scene["scene"])
    parts = [f"scene **{name}**" + (" ✔ success" if scene.get("success") else "")]
    tally = tally_text(name, scene.get("count"))
    if tally and scene.get("count"):
        parts.append(tally)
    return " · ".join(parts)


def switching_to(status: Mapping) -> str | None:
    """The scene a pending switch builds (`status["commands"]["preparing"]` holds "scene
    NAME"), None when none is pending."""
    for item in (status.get("commands") or {}).get("preparing", ()):
        if isinstance(item, str) and item.startswith("scene "):
            return item[len("scene "):]
    return None


def throw_speed_or_refusal(value: object) -> tuple[float | None, str]:
    """The typed throw speed [m/s] and "", or None and why it is refused, in words."""
    try:
        speed = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        speed = math.nan
    if not math.isfinite(speed):
        low, high = THROW_SPEED_RANGE
        return None, f"the throw speed is not a number: type a speed of {low:g}–{high:g} m/s"
    try:
        return check_throw_speed(speed), ""
    except ValueError as exc:
        return None, str(exc)
