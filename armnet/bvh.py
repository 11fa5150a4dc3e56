"""BVH files: a strict parser and vectorised forward kinematics.

A BVH file is kept in its own units (usually centimetres) and degrees exactly as read; :func:`forward_kinematics`
converts at the edge: it returns global joint positions scaled to metres (``unit_m`` per file unit) and global
rotation matrices. Conventions (the common reading, as in Blender's importer):

- a joint's local rotation is the product of its rotation channels in the order listed
  (``Zrotation Xrotation Yrotation`` -> ``Rz @ Rx @ Ry``), angles in degrees;
- a joint's local translation is its OFFSET, with each position channel *replacing* that axis of the offset;
- ``global_rot[j] = global_rot[parent] @ local_rot[j]``,
  ``global_pos[j] = global_pos[parent] + global_rot[parent] @ local_pos[j]``.

End Sites become joints without channels named ``<parent>_end`` (``is_end`` is True).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armnet.rotations import rot_x, rot_y, rot_z

_ROTATIONS = {"Xrotation": rot_x, "Yrotation": rot_y, "Zrotation": rot_z}
_POSITIONS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}

# Limits of what a motion-capture BVH file can hold; beyond them a file is refused with the reason.
MAX_FILE_BYTES = 1 << 30     # 1 GiB of text
MAX_DEPTH = 256              # joint nesting (a human skeleton is about 10 deep; a hand rig about 15)
MAX_JOINTS = 4096
FRAME_TIME_RANGE_S = (1e-4, 10.0)  # 10 kHz .. 0.1 Hz
MAX_POSITION = 1e5           # |OFFSET| and position channels, file units (100 m in mm, 1 km in cm)
MAX_ANGLE_DEG = 1e5          # rotation channels (unwrapped angles may exceed 360, not by this much)


class BvhError(ValueError):
    """A malformed BVH file; the message names the file, the line and the problem."""

    def __init__(self, path, line: int | None, problem: str) -> None:
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {problem}")
        self.path, self.line, self.problem = path, line, problem


@dataclass
class BvhMotion:
    """A parsed BVH file, in file units and degrees.

    ``names`` (J,), ``parents`` (J,) int (-1 for the root), ``offsets`` (J,3) file units, ``channels`` per joint
    (tuple of channel names), ``is_end`` (J,) bool, ``values`` (N, C) the motion data in file order with C the
    total channel count, ``frame_time_s`` seconds per frame.
    """

    path: str
    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    is_end: np.ndarray
    values: np.ndarray
    frame_time_s: float
    _columns: list[slice] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        if not self._columns:
            start = 0
            for ch in self.channels:
                self._columns.append(slice(start, start + len(ch)))
                start += len(ch)

    @property
    def n_frames(self) -> int:
        return len(self.values)

    @property
    def t(self) -> np.ndarray:
        """Frame times in seconds (N,), frame 0 at 0."""
        return np.arange(self.n_frames) * self.frame_time_s

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (KeyError naming the file when absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"{self.path}: no joint named {name!r}") from None

    def joint_values(self, j: int) -> np.ndarray:
        """The (N, k) channel values of joint ``j`` in its channel order."""
        return self.values[:, self._columns[j]]

    def local_rotations(self, joints=None) -> np.ndarray:
        """Local rotation matrices (N,J,3,3) from the rotation channels (identity for joints without); only
        ``joints`` (indices) are computed when given, the others stay identity."""
        n, nj = self.n_frames, len(self.names)
        rot = np.broadcast_to(np.eye(3), (n, nj, 3, 3)).copy()
        for j in range(nj) if joints is None else joints:
            chans, vals = self.channels[j], self.joint_values(j)
            m = None
            for k, ch in enumerate(chans):
                if ch in _ROTATIONS:
                    r = _ROTATIONS[ch](np.radians(vals[:, k]))
                    m = r if m is None else m @ r
            if m is not None:
                rot[:, j] = m
        return rot

    def local_positions(self) -> np.ndarray:
        """Local translations (N,J,3) in file units: offsets, with position channels replacing their axes."""
        pos = np.broadcast_to(self.offsets, (self.n_frames,) + self.offsets.shape).copy()
        for j, chans in enumerate(self.channels):
            vals = self.joint_values(j)
            for k, ch in enumerate(chans):
                if ch in _POSITIONS:
                    pos[:, j, _POSITIONS[ch]] = vals[:, k]
        return pos

    def ancestors(self, joints) -> list[int]:
        """``joints`` and all their ancestors, sorted (parents before children)."""
        keep = set()
        for j in joints:
            while j >= 0 and j not in keep:
                keep.add(j)
                j = int(self.parents[j])
        return sorted(keep)


def forward_kinematics(
    motion: BvhMotion, unit_m: float = 0.01, frames: slice | np.ndarray | None = None, joints=None
) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions (N,J,3) in metres and rotations (N,J,3,3) for the chosen frames (default all).

    With ``joints`` (indices) only those and their ancestors are computed; the other joints are NaN.
    """
    sub = motion if frames is None else _subset(motion, frames)
    todo = range(len(motion.names)) if joints is None else motion.ancestors(joints)
    local_rot = sub.local_rotations(todo)
    local_pos = sub.local_positions() * unit_m
    glob_rot = np.full_like(local_rot, np.nan)
    glob_pos = np.full_like(local_pos, np.nan)
    for j in todo:
        p = motion.parents[j]
        if p < 0:
            glob_rot[:, j] = local_rot[:, j]
            glob_pos[:, j] = local_pos[:, j]
        else:
            glob_rot[:, j] = glob_rot[:, p] @ local_rot[:, j]
            glob_pos[:, j] = glob_pos[:, p] + np.einsum("nij,nj->ni", glob_rot[:, p], local_pos[:, j])
    return glob_pos, glob_rot


def rest_positions(motion: BvhMotion, unit_m: float = 0.01) -> np.ndarray:
    """Global joint positions (J,3) in metres of the rest pose: offsets only, every rotation zero."""
    pos = np.zeros((len(motion.names), 3))
    for j, p in enumerate(motion.parents):
        pos[j] = motion.offsets[j] * unit_m + (pos[p] if p >= 0 else 0.0)
    return pos


def _subset(motion: BvhMotion, frames) -> BvhMotion:
    return BvhMotion(
        motion.path, motion.names, motion.parents, motion.offsets, motion.channels, motion.is_end,
        motion.values[frames], motion.frame_time_s, list(motion._columns),
    )


# ---------------------------------------------------------------------------------------------- parsing


def read_bvh(path: str | Path) -> BvhMotion:
    """Parse a BVH file strictly; raises :class:`BvhError` naming the file, line and problem."""
    path = str(path)
    try:
        size = Path(path).stat().st_size
        if size > MAX_FILE_BYTES:
            raise BvhError(path, None, f"{size} bytes, more than a BVH file may have ({MAX_FILE_BYTES})")
        with open(path, encoding="utf-8-sig", errors="strict") as f:
            text = f.read()
    except UnicodeDecodeError as exc:
        raise BvhError(path, None, f"not a text file ({exc.reason})") from None
    except IsADirectoryError:
        raise BvhError(path, None, "a directory, not a BVH file") from None
    return parse_bvh(text, path)


def parse_bvh(text: str, path: str = "<string>") -> BvhMotion:
    """Parse BVH text (see :func:`read_bvh`); ``path`` only names the source in errors."""
    lines = text.splitlines()
    hierarchy = _Hierarchy(lines, path)
    hierarchy.parse()
    values, frame_time = _parse_motion(lines, hierarchy.next_line, path, [c for cs in hierarchy.channels for c in cs])
    return BvhMotion(
        path=path,
        names=hierarchy.names,
        parents=np.array(hierarchy.parents, dtype=int),
        offsets=np.array(hierarchy.offsets, dtype=float).reshape(-1, 3),
        channels=hierarchy.channels,
        is_end=np.array(hierarchy.is_end, dtype=bool),
        values=values,
        frame_time_s=frame_time,
    )


class _Hierarchy:
    """Parser over the tokens of the HIERARCHY section, keeping line numbers; iterative (an explicit stack of
    open joints), with the nesting depth and the joint count limited (``MAX_DEPTH``, ``MAX_JOINTS``)."""

    def __init__(self, lines: list[str], path: str) -> None:
        self.path = path
        self.tokens: list[tuple[str, int]] = []
        self.next_line = len(lines)
        for i, line in enumerate(lines):
            if line.strip() == "MOTION":
                self.next_line = i
                break
            self.tokens.extend((tok, i + 1) for tok in line.split())
        else:
            raise BvhError(path, len(lines), "no MOTION section")
        self.pos = 0
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.is_end: list[bool] = []
        self._known: set[str] = set()

    def _take(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.tokens):
            line = self.tokens[-1][1] if self.tokens else 1
            raise BvhError(self.path, line, f"file ends inside HIERARCHY, expected {what}")
        tok = self.tokens[self.pos]
        self.pos += 1
        return tok

    def _expect(self, word: str) -> int:
        tok, line = self._take(repr(word))
        if tok != word:
            raise BvhError(self.path, line, f"expected {word!r}, found {tok!r}")
        return line

    def _number(self, what: str) -> float:
        tok, line = self._take(what)
        try:
            v = float(tok)
        except ValueError:
            raise BvhError(self.path, line, f"expected a number for {what}, found {tok!r}") from None
        if not np.isfinite(v):
            raise BvhError(self.path, line, f"non-finite {what} {tok!r}")
        if abs(v) > MAX_POSITION:
            raise BvhError(self.path, line, f"{what} {tok!r} is beyond +-{MAX_POSITION:g} file units")
        return v

    def parse(self) -> None:
        self._expect("HIERARCHY")
        tok, line = self._take("ROOT")
        if tok != "ROOT":
            raise BvhError(self.path, line, f"expected 'ROOT', found {tok!r}")
        self._joint(-1, line)
        if self.pos != len(self.tokens):
            tok, line = self.tokens[self.pos]
            raise BvhError(self.path, line, f"unexpected {tok!r} after the root joint (one ROOT per file)")

    def _joint(self, parent: int, line: int) -> None:
        """The joint whose name comes next and everything nested in it, without recursion."""
        stack = [self._open_joint(parent)]
        while stack:
            j = stack[-1]
            name = self.names[j]
            tok, tl = self._take(f"'JOINT', 'End' or '}}' in {name}")
            if tok == "}":
                stack.pop()
            elif tok == "JOINT":
                if len(stack) >= MAX_DEPTH:
                    raise BvhError(self.path, tl, f"joints nested more than {MAX_DEPTH} deep")
                stack.append(self._open_joint(j))
            elif tok == "End":
                self._end_site(j, tl)
            else:
                raise BvhError(self.path, tl, f"unexpected {tok!r} in joint {name}")

    def _open_joint(self, parent: int) -> int:
        """Name, ``{``, OFFSET and CHANNELS of a joint; returns its index."""
        name, name_line = self._take("a joint name")
        if name in ("{", "}"):
            raise BvhError(self.path, name_line, "joint without a name")
        if name in self._known:
            raise BvhError(self.path, name_line, f"duplicate joint name {name!r}")
        j = self._add(name, parent, False)
        self._expect("{")
        self._expect("OFFSET")
        self.offsets[j] = [self._number(f"OFFSET of {name}") for _ in range(3)]
        ch_line = self._expect("CHANNELS")
        count = self._number(f"CHANNELS count of {name}")
        if count != int(count) or not 0 <= count <= 6:
            raise BvhError(self.path, ch_line, f"bad channel count {count:g} for {name}")
        chans = []
        for _ in range(int(count)):
            ch, cl = self._take("a channel name")
            if ch not in _ROTATIONS and ch not in _POSITIONS:
                raise BvhError(self.path, cl, f"unknown channel {ch!r} in {name}")
            if ch in chans:
                raise BvhError(self.path, cl, f"channel {ch!r} repeated in {name}")
            chans.append(ch)
        self.channels[j] = tuple(chans)
        return j

    def _end_site(self, parent: int, line: int) -> None:
        self._expect("Site")
        name = f"{self.names[parent]}_end"
        while name in self._known:
            name += "_"
        j = self._add(name, parent, True)
        self._expect("{")
        self._expect("OFFSET")
        self.offsets[j] = [self._number(f"End Site OFFSET under {self.names[parent]}") for _ in range(3)]
        self._expect("}")

    def _add(self, name: str, parent: int, is_end: bool) -> int:
        if len(self.names) >= MAX_JOINTS:
            raise BvhError(self.path, self.tokens[self.pos - 1][1], f"more than {MAX_JOINTS} joints")
        self._known.add(name)
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append([0.0, 0.0, 0.0])
        self.channels.append(())
        self.is_end.append(is_end)
        return len(self.names) - 1


def _header_value(lines: list[str], i: int, key: str, path: str) -> str:
    if i >= len(lines):
        raise BvhError(path, len(lines), f"file ends before {key!r}")
    line = lines[i].strip()
    if not line.startswith(key):
        raise BvhError(path, i + 1, f"expected {key!r}, found {line[:40]!r}")
    return line[len(key):].strip()


def _parse_motion(lines: list[str], start: int, path: str, channel_names: list[str]) -> tuple[np.ndarray, float]:
    n_channels = len(channel_names)
    frames_txt = _header_value(lines, start + 1, "Frames:", path)
    try:
        n_frames = int(frames_txt)
    except ValueError:
        raise BvhError(path, start + 2, f"frame count {frames_txt!r} is not an integer") from None
    if n_frames < 1:
        raise BvhError(path, start + 2, f"frame count {n_frames} (need at least one frame)")
    ft_txt = _header_value(lines, start + 2, "Frame Time:", path)
    try:
        frame_time = float(ft_txt)
    except ValueError:
        raise BvhError(path, start + 3, f"frame time {ft_txt!r} is not a number") from None
    lo, hi = FRAME_TIME_RANGE_S
    if not (np.isfinite(frame_time) and lo <= frame_time <= hi):
        raise BvhError(path, start + 3, f"frame time {ft_txt!r} s must be positive and within "
                                        f"{lo:g}..{hi:g} s ({1 / hi:g}..{1 / lo:g} frames per second)")
    first = start + 3
    rows = lines[first:]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != n_frames:
        raise BvhError(path, first + min(len(rows), n_frames) + 1,
                       f"header says {n_frames} frames but the file has {len(rows)} frame lines")
    split = [r.split() for r in rows]
    for k, toks in enumerate(split):
        if len(toks) != n_channels:
            raise BvhError(path, first + k + 1, f"frame {k} has {len(toks)} values, the hierarchy needs {n_channels}")
    try:
        values = np.array(split, dtype=float).reshape(n_frames, n_channels)
    except ValueError:
        for k, toks in enumerate(split):
            for tok in toks:
                try:
                    float(tok)
                except ValueError:
                    raise BvhError(path, first + k + 1, f"frame {k}: {tok!r} is not a number") from None
        raise
    bad = ~np.isfinite(values)
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise BvhError(path, first + k + 1, f"frame {k} has a non-finite value")
    limits = np.array([MAX_POSITION if ch in _POSITIONS else MAX_ANGLE_DEG for ch in channel_names])
    bad = np.abs(values) > limits
    if bad.any():
        k, c = (int(i) for i in np.argwhere(bad)[0])
        unit = "file units" if channel_names[c] in _POSITIONS else "degrees"
        raise BvhError(path, first + k + 1, f"frame {k}: {channel_names[c]} {values[k, c]:g} is beyond "
                                            f"+-{limits[c]:g} ({unit})")
    return values, frame_time
