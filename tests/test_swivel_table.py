"""The shipped swivel table (people's elbow swivel, hand roll and wrist bend given the hand position) and the
built-in procedural subject that takes its elbows from it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armnet import armspec
from armnet import motion as M
from armnet.body import THESIS_USERS
from armnet.ik import mirror_points
from armnet.poses import Poses
from armnet.swivel_table import SwivelTable, default_table, read_table


def test_shipped_swivel_table_loads_and_is_smooth():
    t = default_table()
    assert t.meta["performers"] and t.meta["seconds"] > 600
    g = np.stack(np.meshgrid(*[np.linspace(a[0] - 0.2, a[-1] + 0.2, 25) for a in t.axes], indexing="ij"), -1)
    mean, spread = t.lookup(g)
    assert np.isfinite(mean).all() and (spread > 0).all() and (spread < np.pi).all()
    step = np.abs(np.angle(np.exp(1j * np.diff(mean, axis=0))))
    assert np.degrees(step).max() < 30.0  # neighbouring positions 0.1 arm lengths apart: no jumps
    roll, _ = t.lookup_roll(g)
    assert np.isfinite(roll).all() and np.isfinite(t.lookup_tilt(g)).all()


def test_bad_swivel_table_named_in_the_error(tmp_path):
    d = default_table().to_dict()
    d["vec"] = d["vec"][:-1]
    bad = tmp_path / "bad_table.json"
    bad.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="bad_table.json"):
        read_table(bad)
    with pytest.raises(ValueError, match="not an armnet-swivel-table"):
        SwivelTable.from_dict({"format": "other"}, "x.json")


def test_builtin_subject_swivels_like_the_table():
    """The procedural elbow follows people's mean swivel at each hand position (plus the user's offset, noise and
    the trunk push), both arms."""
    user = THESIS_USERS["C"]
    m = M.task_motion("rand", user, seed=2, duration_s=15.0, rate_hz=30.0)
    reach = user.upper_arm_m + user.forearm_m
    for side in M.SIDES:
        s, e, w = (Poses(x[side], m.hand[side].rot).relative_to(m.torso).pos for x in (m.shoulder, m.elbow, m.wrist))
        if side == "left":
            s, e, w = (mirror_points(x) for x in (s, e, w))
        sw = armspec.swivel_from_elbow(s, e, w)
        table, _ = default_table().lookup((w - s) / reach)
        dev = np.degrees(np.abs(np.angle(np.exp(1j * (sw - table)))))
        assert np.median(dev) < 15.0, side
