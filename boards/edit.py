"""Edits of a board file's text that keep everything else: every other line, every
comment, the spacing. What `polypod calibrate range` writes its joint limits with.
Standard library only.
"""
from __future__ import annotations

import re

from polypod.boards.config import BoardError

_HEADER = re.compile(r"^\s*\[\s*([^\]]+?)\s*\]\s*(#.*)?$")
_KEY = re.compile(r"^(\s*(min_deg|max_deg)\s*=\s*)([^#\s][^#]*?)(\s*(#.*)?)$")


def _number(v: float) -> str:
    return f"{v:.1f}"


def set_joint_limits(text: str, path: str, limits_deg: dict[str, tuple[float, float]]) -> tuple[str, dict]:
    """`text` with `min_deg` and `max_deg` of each `[joints.NAME]` in `limits_deg` (NAME ->
    (min, max), degrees, written to 0.1 deg) replaced, and {NAME: (old min, old max)} as
    the file wrote them. Only the value is replaced: a comment after it stays, shifted
    so it starts where it did when the new value is no longer. A joint written other
    than as a `[joints.NAME]` table with one key a line is a BoardError naming it."""
    # lines end at "\n" alone (TOML's), not wherever str.splitlines would (U+2028 in a comment)
    lines = re.findall(r"[^\n]*\n|[^\n]+$", text)
    section, old, done = None, {}, set()
    for k, line in enumerate(lines):
        header = _HEADER.match(line)
        if header:
            section = header.group(1)
            continue
        name = section[len("joints."):] if section and section.startswith("joints.") else None
        key = _KEY.match(line.rstrip("\r\n"))
        if name not in limits_deg or not key:
            continue
        lead, which, value, tail = key.group(1), key.group(2), key.group(3), key.group(4)
        new = _number(limits_deg[name][0 if which == "min_deg" else 1])
        if tail.strip():
            new = new.ljust(len(value))           # the comment keeps its column where it can
        eol = line[len(line.rstrip("\r\n")):]
        lines[k] = lead + new + tail + eol
        old.setdefault(name, {})[which] = value
        done.add((name, which))
    missing = [f"joints.{n}.{w}" for n in limits_deg for w in ("min_deg", "max_deg") if (n, w) not in done]
    if missing:
        raise BoardError(f"{path}: {missing[0]}: not found as a `{missing[0].rsplit('.', 1)[1]} = ...` line of a "
                         f"[{missing[0].rsplit('.', 1)[0]}] table; write the joint that way, one key a line")
    return "".join(lines), {n: (old[n]["min_deg"], old[n]["max_deg"]) for n in limits_deg}
