"""Complete frames from a record stream (armnet.fastrak.frames): one record of every station per output cycle."""

from __future__ import annotations

from armnet.fastrak.codec import Record
from armnet.fastrak.frames import FrameAssembler, complete_frames


def _rec(station, t):
    return Record(station, " ", {2: (0.0, 0.0, float(t))}, float(t))


def test_cycles_with_a_lost_record_give_no_frame():
    seq = [1, 2, 3, 1, 3, 1, 2, 3, 2, 3, 1, 2]  # the 2nd cycle lost station 2, the 4th station 1; the last is open
    records = [_rec(s, i) for i, s in enumerate(seq)]
    frames = complete_frames(records, [3, 1, 2])
    assert [sorted(f) for f in frames] == [[1, 2, 3], [1, 2, 3]]
    assert [f[3].arrival_s for f in frames] == [2.0, 7.0]
    asm = FrameAssembler((1, 2, 3))
    out = [asm.add(r) for r in records]
    assert [i for i, f in enumerate(out) if f is not None] == [2, 7]
    assert sorted(asm.partial) == [1, 2]


def test_one_station():
    frames = complete_frames([_rec(1, i) for i in range(4)], [1])
    assert len(frames) == 4
