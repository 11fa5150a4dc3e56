"""A terminal progress bar for long command-line work, on stderr (the core has no tqdm)."""

from __future__ import annotations

import sys
import time
from typing import Iterable, Iterator, TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], total: int | None = None, label: str = "", stream=None,
             width: int = 30) -> Iterator[T]:
    """Yield ``items`` while drawing ``label [#####.....] k/total  elapsed`` on ``stream`` (stderr).

    On a terminal the bar redraws in place; elsewhere (a log, CI) it prints a line at most every 2 s and at the end.
    """
    stream = stream or sys.stderr
    total = len(items) if total is None and hasattr(items, "__len__") else total
    tty = getattr(stream, "isatty", lambda: False)()
    start = last = time.monotonic()

    def draw(k: int, final: bool = False) -> None:
        frac = k / total if total else 0.0
        bar = "#" * int(width * frac) + "." * (width - int(width * frac)) if total else ""
        text = f"{label} [{bar}] {k}/{total if total else '?'}  {time.monotonic() - start:.0f}s"
        stream.write(("\r" + text + ("\n" if final else "")) if tty else text + "\n")
        stream.flush()

    k = 0
    for item in items:
        yield item
        k += 1
        now = time.monotonic()
        if tty or now - last >= 2.0:
            draw(k)
            last = now
    draw(k, final=True)
