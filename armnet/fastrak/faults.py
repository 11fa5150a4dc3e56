"""Faults the emulator can inject, and the ``--faults`` spec that names them.

Spec: comma-separated ``kind@seconds[:arg]``, times from the emulator's start, e.g.
``garbage@1.5:64,truncate@2,dropout@3:2,cable@4:0.5,x@5:1,y@6:1,busy@7:2``.

==========  ===============================================================  ==========================
kind        what happens                                                     arg (default)
==========  ===============================================================  ==========================
garbage     a burst of random bytes between records                          byte count (64)
truncate    the next data record is cut short (a host read overrun)           -
dropout     a receiver stops responding; it stays active in ``l`` until       station (highest active)
            ``^Y`` re-reads the connected receivers
cable       the pty is closed (cable pulled) and replugged after a while      seconds unplugged (1.0)
x           status byte ``x``: receiver out of the motion box (``V``)         seconds (1.0)
y           status byte ``y``: outside the angular envelope (``Q``)           seconds (1.0)
busy        the unit re-initialises by itself (as after ``^Y``): silent,      seconds (the busy time)
            ignores input, then comes back with its saved configuration
==========  ===============================================================  ==========================
"""

from __future__ import annotations

from dataclasses import dataclass

FAULT_KINDS = ("garbage", "truncate", "dropout", "cable", "x", "y", "busy")


@dataclass(frozen=True)
class Fault:
    kind: str
    at_s: float
    arg: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {self.kind!r}; known: {', '.join(FAULT_KINDS)}")
        if self.at_s < 0:
            raise ValueError(f"fault {self.kind} at a negative time")


def parse_faults(spec: str | None) -> list[Fault]:
    """``"garbage@1.5:64,cable@4"`` -> Faults sorted by time; raises ValueError with the bad part named."""
    faults = []
    for part in (spec or "").split(","):
        part = part.strip()
        if not part:
            continue
        kind, at, rest = part.partition("@")
        if not at:
            raise ValueError(f"fault {part!r} needs a time: kind@seconds[:arg]")
        when, _, arg = rest.partition(":")
        try:
            faults.append(Fault(kind.strip(), float(when), float(arg) if arg else None))
        except ValueError as exc:
            raise ValueError(f"bad fault {part!r}: {exc}") from None
    return sorted(faults, key=lambda f: f.at_s)
