"""Names that become file or folder names (users, takes): validated as data, and paths built from them kept inside
their folder.

A valid name is 1..``MAX_NAME_LEN`` characters with no path separator or other character a file system reserves
(``/ \\ : * ? " < > |``), no control, format (bidi overrides such as U+202E), surrogate, private-use or unassigned
character, no line or paragraph separator, not ``.`` or ``..``, and no leading or trailing white space or dot.
"""

from __future__ import annotations

import unicodedata
from pathlib import Path

MAX_NAME_LEN = 100
RESERVED_CHARS = frozenset('/\\:*?"<>|')
_BAD_CATEGORIES = frozenset(("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"))


class InvalidName(ValueError):
    """A name that cannot be a file name; the message says which character or rule."""


def name_problem(name: object) -> str | None:
    """Why ``name`` is not a valid name, or None if it is."""
    if not isinstance(name, str):
        return f"a name is text, not {type(name).__name__}"
    if not name:
        return "the name is empty"
    if len(name) > MAX_NAME_LEN:
        return f"the name has {len(name)} characters (at most {MAX_NAME_LEN})"
    if name in (".", ".."):
        return f"{name!r} names a folder, not a file"
    for i, c in enumerate(name):
        if c in RESERVED_CHARS:
            return f"character {i + 1} {c!r} is a path separator or reserved"
        if unicodedata.category(c) in _BAD_CATEGORIES:
            return f"character {i + 1} (U+{ord(c):04X}) is a control or formatting character"
    if name != name.strip() or name.endswith("."):
        return "the name starts or ends with white space, or ends with a dot"
    return None


def check_name(name: object, what: str = "name") -> str:
    """``name`` if valid; else ValueError naming ``what``, the name and the rule it breaks."""
    problem = name_problem(name)
    if problem is not None:
        raise InvalidName(f"{what} {name!r}: {problem}")
    return name  # type: ignore[return-value]


def path_in(folder: str | Path, name: str, suffix: str = "", what: str = "name") -> Path:
    """``folder / (name + suffix)`` for a valid ``name``, checked to stay inside ``folder`` (symlinks resolved)."""
    check_name(name, what)
    folder = Path(folder)
    path = folder / f"{name}{suffix}"
    base = folder.resolve()
    if path.resolve().parent != base:
        raise InvalidName(f"{what} {name!r}: {path} would lie outside {folder}")
    return path
