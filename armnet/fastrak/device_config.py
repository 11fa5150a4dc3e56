"""The emulated FASTRAK's settings: per-station and global configuration with the device's defaults, and the
parsing of command fields (manual OPM00PI002-G section on each command; protocol notes 2.2 and 7.1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armnet.rotations import normalize

from .codec import DEFAULT_OUTPUT_LIST

VERSION = "1.1.7"
SYSTEM_ID = " Polhemus Fastrak 3"  # real unit's X string (protocol notes 2.2)
FILTER_MACROS = {2: (1.0, 1.0, 1.0, 1.0), 3: (0.2, 0.2, 0.8, 0.95), 4: (0.2, 0.2, 0.8, 0.95),
                 5: (0.05, 0.05, 0.8, 0.95)}  # [U] only "none" and "medium" values are documented


@dataclass
class StationConfig:
    active: bool = True
    items: tuple[int, ...] = DEFAULT_OUTPUT_LIST
    hemisphere: tuple[float, ...] = (1.0, 0.0, 0.0)
    hemisphere_tracking: bool = False
    # lengths are kept in inches and shown in the current units
    alignment: tuple[float, ...] = (0.0, 0.0, 0.0, 78.74, 0.0, 0.0, 0.0, 78.74, 0.0)  # origin, +X point, +Y point
    boresight_ref: tuple[float, ...] = (0.0, 0.0, 0.0)  # G: az, el, roll degrees
    boresight: tuple[float, ...] | None = None  # B: the attitude matrix (row-major) at the time of B
    increment: float = 0.0
    tip_offset: tuple[float, ...] = (0.0, 0.0, 0.0)
    angular_envelope: tuple[float, ...] = (180.0, 90.0, 180.0, -180.0, -90.0, -180.0)
    position_envelope: tuple[float, ...] = (78.74, 78.74, 78.74, -78.74, -78.74, -78.74)
    mounting: tuple[float, ...] = (0.0, 0.0, 0.0)  # r: az, el, roll degrees

    def modified(self) -> bool:
        """Whether any frame modifier (r, A, N, B) changes the reported pose."""
        return (self.mounting != (0.0, 0.0, 0.0) or self.alignment != StationConfig.alignment
                or self.tip_offset != (0.0, 0.0, 0.0) or self.boresight is not None)


@dataclass
class DeviceConfig:
    """What ``^K`` saves and ``^Y`` restores; ``W`` resets it to these factory values."""

    stations: dict[int, StationConfig] = field(default_factory=lambda: {s: StationConfig() for s in range(1, 5)})
    binary: bool = False
    centimetres: bool = False
    compensation: bool = False
    sync_mode: int = 0
    attitude_filter: tuple[float, ...] = (0.2, 0.2, 0.8, 0.95)
    position_filter: tuple[float, ...] = (0.2, 0.2, 0.8, 0.95)
    system_id: str = SYSTEM_ID
    button_mode: int = 1


class CommandError(Exception):
    """A command the device rejects: ``code`` as in the error record (-1 missing, -2 not a number, -3 out of
    range, -5 too long, -99 unknown), ``field_no`` counted after the command letter."""

    def __init__(self, code: int, field_no: int = 0) -> None:
        super().__init__(code)
        self.code, self.field_no = code, field_no


def parse_numbers(fields: list[str], count: int) -> list[float | None]:
    """Up to ``count`` float fields; ``None`` for omitted ones (keep the current value)."""
    out: list[float | None] = []
    for i in range(count):
        f = fields[i].replace(" ", "") if i < len(fields) else ""
        if f == "":
            out.append(None)
            continue
        try:
            out.append(float(f))
        except ValueError:
            raise CommandError(-2, i + 1) from None
    if len(fields) > count:
        raise CommandError(-3, count + 1)
    return out


def alignment_matrix(alignment: tuple[float, ...]) -> np.ndarray:
    """Columns: the alignment frame's axes in the transmitter frame, from its origin, a point on +X and a point
    near +Y (``A`` command, manual p.37)."""
    o, px, py = (np.asarray(alignment[k:k + 3], float) for k in (0, 3, 6))
    x = normalize(px - o)
    y = normalize((py - o) - np.dot(py - o, x) * x)
    if not np.any(x) or not np.any(y):
        raise CommandError(-3, 1)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def merge(current: tuple[float, ...], new: list[float | None]) -> tuple[float, ...]:
    return tuple(c if n is None else n for c, n in zip(current, new))
