"""armnet.rig_pose without Blender: rigs it cannot drive are refused with a message that says why."""

from __future__ import annotations

import numpy as np
import pytest

from armnet.body import THESIS_USERS
from armnet.rig_names import detect
from armnet.rig_pose import RigError, RigGeometry, RigSolver


def _generated_rigify_like():
    """The shape of a generated Rigify rig's arms: the FK controls hang from MCH/ORG bones, not from the chest
    control (which moves them only through constraints)."""
    bones = [  # name, parent, head, tail (metres, Z up, facing -Y)
        ("root", None, (0, 0, 0), (0, 0.3, 0)), ("torso", "root", (0, 0, 1.0), (0, 0.2, 1.0)),
        ("chest", "torso", (0, 0, 1.3), (0, 0.2, 1.3)), ("ORG-spine.003", "root", (0, 0, 1.3), (0, 0, 1.45)),
        ("neck", "chest", (0, 0, 1.5), (0, 0, 1.6)), ("head", "neck", (0, 0, 1.6), (0, 0, 1.8))]
    for s, x in (("L", 1), ("R", -1)):
        bones += [(f"ORG-shoulder.{s}", "ORG-spine.003", (0, 0, 1.45), (x * 0.18, 0, 1.45)),
                  (f"MCH-upper_arm_parent.{s}", f"ORG-shoulder.{s}", (x * 0.18, 0, 1.45), (x * 0.2, 0, 1.45)),
                  (f"upper_arm_fk.{s}", f"MCH-upper_arm_parent.{s}", (x * 0.18, 0, 1.45), (x * 0.46, 0, 1.45)),
                  (f"forearm_fk.{s}", f"upper_arm_fk.{s}", (x * 0.46, 0, 1.45), (x * 0.72, 0, 1.45)),
                  (f"hand_fk.{s}", f"forearm_fk.{s}", (x * 0.72, 0, 1.45), (x * 0.8, 0, 1.45))]
    names = [b[0] for b in bones]
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    return RigGeometry.from_heads_tails(names, parents, [b[2] for b in bones], [b[3] for b in bones])


def test_generated_rigify_rig_is_refused_with_advice():
    geom = _generated_rigify_like()
    det = detect(geom.names)
    assert det.mapping["right_upper_arm"] == "upper_arm_fk.R" and det.mapping["chest"] == "chest"
    with pytest.raises(RigError, match="generated Rigify rig.*metarig"):
        RigSolver(geom, det.mapping, THESIS_USERS["B"])


def test_a_plain_rig_of_the_same_shape_is_accepted():
    geom = _generated_rigify_like()
    names = list(geom.names)
    parents = np.array(geom.parents).copy()
    for s in "LR":  # hang the arms from the chest control: no MCH/ORG in between
        parents[names.index(f"upper_arm_fk.{s}")] = names.index("chest")
    plain = RigGeometry(names, parents, geom.rest, geom.lengths)
    mapping = detect(plain.names).mapping
    RigSolver(plain, mapping, THESIS_USERS["B"])
