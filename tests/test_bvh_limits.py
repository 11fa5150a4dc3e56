"""BVH limits (issue row 7): deep nesting, absurd frame times and positions are refused with the file named,
never a RecursionError, a one-sample take or kilometre-sized elbows."""

from __future__ import annotations

from pathlib import Path

import pytest

from armnet.bvh import MAX_DEPTH, BvhError, read_bvh
from armnet.cli import main as cli_main

FIXTURES = Path(__file__).parent / "fixtures" / "synthetic"


def nested(depth: int) -> str:
    head = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    body = [f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 1 Zrotation" for i in range(1, depth)]
    tail = ["}"] * depth + ["MOTION", "Frames: 1", "Frame Time: 0.01", " ".join(["0"] * (depth + 2))]
    return "\n".join(head + body + tail) + "\n"


def test_deep_nesting_is_refused_without_recursion(tmp_path):
    p = tmp_path / "deep.bvh"
    p.write_text(nested(10_000))
    with pytest.raises(BvhError, match=rf"deep\.bvh:\d+: joints nested more than {MAX_DEPTH} deep"):
        read_bvh(p)
    p.write_text(nested(MAX_DEPTH))  # the limit itself parses, iteratively
    assert len(read_bvh(p).names) == MAX_DEPTH


def with_change(tmp_path, old: str, new: str, count: int = 1) -> Path:
    text = (FIXTURES / "daz_like.bvh").read_text()
    assert old in text
    p = tmp_path / "bad.bvh"
    p.write_text(text.replace(old, new, count))
    return p


@pytest.mark.parametrize("value", ["1e-300", "1e300", "0", "-0.01", "nan"])
def test_frame_time_outside_a_sane_range_names_the_file(tmp_path, value):
    text = (FIXTURES / "daz_like.bvh").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("Frame Time:"))
    p = with_change(tmp_path, line, f"Frame Time: {value}")
    with pytest.raises(BvhError, match=r"bad\.bvh:\d+: frame time .* must be positive and within"):
        read_bvh(p)


def test_absurd_positions_are_refused_and_predict_exits_non_zero(tmp_path, capsys):
    text = (FIXTURES / "daz_like.bvh").read_text()
    lines = text.splitlines()
    first = lines.index(next(ln for ln in lines if ln.startswith("Frame Time:"))) + 1
    values = lines[first].split()
    values[0] = "1e308"  # the root's X position
    lines[first] = " ".join(values)
    p = tmp_path / "far.bvh"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(BvhError, match=rf"far\.bvh:{first + 1}: frame 0: Xposition 1e\+308 is beyond"):
        read_bvh(p)
    code = cli_main(["predict", "--bvh", str(p), "--out", str(tmp_path / "out.csv"), "--model", "heuristic"])
    err = capsys.readouterr().err
    assert code == 2 and "far.bvh" in err and "Traceback" not in err
    assert not (tmp_path / "out.csv").exists()
    offset = with_change(tmp_path, "OFFSET 0 90 0", "OFFSET 0 9e99 0")
    with pytest.raises(BvhError, match=r"bad\.bvh:\d+: OFFSET of hip '9e99' is beyond"):
        read_bvh(offset)


def test_a_directory_is_not_a_bvh(tmp_path):
    (tmp_path / "x.bvh").mkdir()
    with pytest.raises(BvhError, match=r"x\.bvh: a directory"):
        read_bvh(tmp_path / "x.bvh")
