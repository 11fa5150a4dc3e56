"""Names are data (issue rows 10, 12): user and take names cannot leave their folder or hide characters."""

from __future__ import annotations

import pytest

from armnet.names import InvalidName, check_name, path_in


@pytest.mark.parametrize("name", ["B", "Tester", "user_2", "Zoë", "B.rot", "José Luis"])
def test_ordinary_names_pass(name, tmp_path):
    assert check_name(name) == name
    assert path_in(tmp_path, name, ".json") == tmp_path / f"{name}.json"


@pytest.mark.parametrize("name", ["", "..", ".", "../../x", "a/b", "a\\b", "/etc/passwd", "C:x", "x\x00", "x\x1b[2J",
                                  "abc\u202ecba", "x\u200f", "a\u2029b", " lead", "trail ", "dot.", "x" * 101, 7])
def test_bad_names_are_refused_with_the_rule(name, tmp_path):
    with pytest.raises(InvalidName, match="user name"):
        check_name(name, "user name")
    with pytest.raises(ValueError):
        path_in(tmp_path, name, ".json", what="user name")


def test_a_symlinked_name_cannot_point_outside(tmp_path):
    folder = tmp_path / "users"
    folder.mkdir()
    (folder / "evil.json").symlink_to(tmp_path / "outside.json")
    with pytest.raises(InvalidName, match="outside"):
        path_in(folder, "evil", ".json")
