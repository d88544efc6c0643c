"""How Python warnings reach the user: one line for each kind, naming the command, never a
source line (a leaf: it imports nothing of the project).

A warning from the numerics (numpy's ``RuntimeWarning: overflow encountered ...``) or from a
library drawing the figures (matplotlib's ``Glyph ... missing from font(s)``, once for every
character of a name the font lacks) would otherwise print its file, line number and source
line, as often as it occurs.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any, TextIO

_GLYPH = re.compile(r"Glyph (\d+) \(.*\) missing from font\(s\) (.+?)\.?$")


def _character(code: str) -> str:
    try:
        return repr(chr(int(code)))
    except (ValueError, OverflowError):
        return code


class OneLineWarnings:
    """A ``warnings.showwarning`` that prints ``PROGRAM: warning: ...`` on stderr, once for
    each kind of warning (category and module; every missing glyph is one kind)."""

    def __init__(self, program: str) -> None:
        self.program = program
        self.seen: set[tuple[str, str]] = set()

    def __call__(
        self,
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        lines = str(message).strip().splitlines()
        text = lines[0] if lines else category.__name__
        glyph = _GLYPH.match(text)
        if glyph:
            key = ("glyph", "")
            shown = (
                f"the figures' font ({glyph.group(2)}) lacks characters of the names "
                f"drawn (e.g. {_character(glyph.group(1))}): they show as boxes"
            )
        else:
            where = Path(filename).stem
            key = (category.__name__, where)
            shown = f"{category.__name__} in {where}: {text}"
        if key in self.seen:
            return
        self.seen.add(key)
        stream: Any = file if file is not None else sys.stderr
        try:
            print(f"{self.program}: warning: {shown}", file=stream)
        except (OSError, ValueError):  # a closed stream: nothing to tell
            pass
