"""One live frame from sensor poses to bones in plain Python floats: the row-wise twin of
:func:`armnet.rig_pose.solve_body` at N = 1.

At N = 1 numpy's per-call dispatch (a few microseconds per ufunc or matmul on a (1,3,3) array) costs more than
the arithmetic, and a frame makes hundreds of such calls. :class:`FrameSolver` precomputes what one rig and one
calibration fix (part axes and offsets, the chain's rest offsets, the rest factors of the local rotations) and,
per in-between bones' pose (``passive``), the chain transforms that do not depend on the frame; a frame is then
3x3 products on tuples: part poses, the torso frame, both arms (:mod:`armnet.small_arm`, one network call for
both: :meth:`armnet.model.OnnxPredictor.elbows_one`), the stage frame and the rig's chain. The result is the
same :class:`armnet.rig_pose.BodySolve` as the batch's row (same formulas, to rounding: tests/test_small_body.py).
Its bone quaternions and root location (what the rig is written from) are arrays at once; its other fields (part
poses, torso frame, arms, pose matrices, targets, anatomical frames) are built from the plain results on first
read, all in one numpy array (the live loop reads them only for a head camera, task contacts or an upper-arm
sensor check). Vectors are 3-tuples, matrices tuples of rows; the frames and units of :mod:`armnet.rig_pose`.
"""

from __future__ import annotations

import functools

import numpy as np

from armnet import small_arm
from armnet.arms import SAME_ARM_TOL_M, ArmPoses, arm_context
from armnet.body import SIDES, TRANSMITTER_UP
from armnet.poses import Poses
from armnet.rig_pose import LIVE_PARTS_REQUIRED, BodySolve, RigPose, stage_anchor
from armnet.rotations import _matrix_from_quaternion_row, _quaternion_from_rows


def rows(m) -> tuple:
    """A (3,3) array (or nested sequence) as a tuple of row tuples."""
    return tuple(tuple(float(v) for v in r) for r in np.asarray(m, float).reshape(3, 3).tolist())


def mm(a, b) -> tuple:
    """a @ b of 3x3 row tuples."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    return ((a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22),
            (a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22),
            (a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22))


def mtm(a, b) -> tuple:
    """a.T @ b of 3x3 row tuples."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    return ((a00 * b00 + a10 * b10 + a20 * b20, a00 * b01 + a10 * b11 + a20 * b21, a00 * b02 + a10 * b12 + a20 * b22),
            (a01 * b00 + a11 * b10 + a21 * b20, a01 * b01 + a11 * b11 + a21 * b21, a01 * b02 + a11 * b12 + a21 * b22),
            (a02 * b00 + a12 * b10 + a22 * b20, a02 * b01 + a12 * b11 + a22 * b21, a02 * b02 + a12 * b12 + a22 * b22))


def mv(a, v) -> tuple:
    """a @ v."""
    return (a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2], a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
            a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2])


def mtv(a, v) -> tuple:
    """a.T @ v."""
    return (a[0][0] * v[0] + a[1][0] * v[1] + a[2][0] * v[2], a[0][1] * v[0] + a[1][1] * v[1] + a[2][1] * v[2],
            a[0][2] * v[0] + a[1][2] * v[1] + a[2][2] * v[2])


def add(a, b) -> tuple:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def mirror_point(p) -> tuple:
    """:func:`armnet.ik.mirror_points` of one point."""
    return (-p[0], p[1], p[2])


def mirror_rotation(r) -> tuple:
    """:func:`armnet.ik.mirror_rotations` of one matrix (``m_i m_j R_ij``, m = (-1, 1, 1))."""
    return ((r[0][0], -r[0][1], -r[0][2]), (-r[1][0], r[1][1], r[1][2]), (-r[2][0], r[2][1], r[2][2]))


class FrameSolver:
    """One rig (:class:`armnet.rig_pose.RigSolver`) and one calibration, precomputed for :meth:`solve`."""

    def __init__(self, solver, calibration):
        self.solver, self.calibration = solver, calibration
        m = calibration.measurements
        self.measurements = m
        self.shoulder = tuple(float(v) for v in m.shoulder.tolist())
        self.ua, self.fa = float(m.upper_arm_m), float(m.forearm_m)
        # station -> (part, part axes (sensor rot @ axes = part rot), offset in part axes)
        self.parts = {}
        for station, part in calibration.stations.items():
            off = calibration.offset(part)
            corr = calibration.torso_correction if part == "torso" else np.eye(3)
            self.parts[station] = (part, rows(corr @ off.axes), tuple(float(v) for v in off.offset_m.tolist()))
        s = solver
        self.K = rows(s.K)
        self.ms = float(s.motion_scale)
        self.origin_rest = tuple(float(v) for v in s.origin_rest.tolist())
        g = s.geometry
        rel = s.rel
        self.rel_t = [tuple(float(v) for v in r[:3, 3].tolist()) for r in rel]
        self.rel_R = [rows(r[:3, :3]) for r in rel]
        self.steps = [(pk, role, None if carry is None else rows(carry), bool(s.arm_chain[k]))
                      for k, (pk, role, carry) in enumerate(s.chain_steps)]
        self.chest_k = s.chain_pos[s.role_index["chest"]]
        self.origin_in_chest = tuple(float(v) for v in s.origin_in_chest[:3].tolist())
        self.upper = {side: (s.upper_k[side], s.chain_steps[s.upper_k[side]][0]) for side in SIDES}
        self.moves = [k for k in range(len(s.chain)) if s.moves_with_root[k]]
        self.driven = [(int(k), int(pk) if has else -1, rows(f))
                       for k, pk, has, f in zip(s.driven_k, s.driven_parent_k, s.driven_has_parent,
                                                s.driven_rest_factor)]
        root = s.role_index["root"]
        rp = g.parents[root]
        self.root_basis = (None, rows(g.rest[root, :3, :3])) if rp < 0 else (s.chain_pos[rp], self.rel_R[s.root_k])
        self.rig_m = {side: (float(rm.upper_arm_m), float(rm.forearm_m)) for side, rm in s.rig_measurements.items()}
        self._chain: tuple = (b"", [])   # (passive key, chain constants) of the last passive pose seen
        self._anchor: tuple = (None,)

    # ------------------------------------------------------------------------------------------------ chain
    def _chain_constants(self, passive) -> list:
        """Per chain bone: None when it is posed from its parent each frame, else what is fixed for this
        ``passive`` ((1,P,4,4) or None): ("L", rotation, translation) of ``rel @ passive`` for an in-between
        bone, ("C", rotation, position) for a bone whose whole ancestry is in-between bones (the root's)."""
        key = None if passive is None else passive.tobytes()
        if key == self._chain[0]:
            return self._chain[1]
        s = self.solver
        out: list = []
        for k, (pk, role, _, _) in enumerate(self.steps):
            if role is not None:
                out.append(None)
                continue
            local = s.rel[k]
            if passive is not None:
                basis = passive[0, s.passive_slot[k]]
                local = local @ (_no_translation(basis) if k == s.root_k else basis)  # the root's is ArmNet's
            lr, lt = rows(local[:3, :3]), tuple(float(v) for v in local[:3, 3].tolist())
            if pk < 0:
                out.append(("C", lr, lt))
            elif out[pk] is not None and out[pk][0] == "C":
                _, pr, pp = out[pk]
                out.append(("C", mm(pr, lr), add(pp, mv(pr, lt))))
            else:
                out.append(("L", lr, lt))
        self._chain = (key, out)   # one assignment: another thread never sees a key with the wrong constants
        return out

    def _place(self, R: list, P: list, fixed: list, targets: dict, arm: bool) -> None:
        rel_t = self.rel_t
        for k, (pk, role, carry, in_arm) in enumerate(self.steps):
            if in_arm != arm:
                continue
            f = fixed[k]
            if f is not None and f[0] == "C":
                R[k], P[k] = f[1], f[2]
            elif role is not None:
                R[k] = mm(targets[role], carry)
                P[k] = add(P[pk], mv(R[pk], rel_t[k])) if pk >= 0 else rel_t[k]
            else:
                rp = R[pk]
                R[k] = mm(rp, f[1])
                P[k] = add(P[pk], mv(rp, f[2]))

    # ------------------------------------------------------------------------------------------------- arms
    def _arms(self, tf: dict, predictor, t, torso_rot=None) -> dict:
        """:func:`armnet.arms.solve_arms` of one frame (torso-frame parts as (pos, rot rows); ``torso_rot`` the
        torso part's rotation rows in the transmitter frame, for a model with the ``"up"`` context input)."""
        present = [side for side in SIDES if f"{side}_hand" in tf]
        hands = []
        for side in present:
            p, r = tf[f"{side}_hand"]
            hands.append((side, p, r) if side == "right" else (side, mirror_point(p), mirror_rotation(r)))
        names = getattr(predictor, "context_names", None)
        contexts = None
        if names:
            up = mtv(torso_rot, tuple(TRANSMITTER_UP.tolist())) if torso_rot is not None and "up" in names else None
            contexts = [arm_context(names, tf, side, up, mirror_point) for side in present]
        elbows = predict_elbows_one(predictor, hands, self.measurements, t, contexts)
        arms = {}
        for (side, h, r), e_pred in zip(hands, elbows):
            e, hand, upper, fore, reach = small_arm.solve_arm(h, r, self.shoulder, self.ua, self.fa, e_pred)
            arm = (self.shoulder, e, hand, tuple(e_pred), upper, fore, r, reach)
            arms[side] = arm if side == "right" else _mirror_arm(arm)
        return arms

    def _rig_arms(self, arms: dict, shoulders: dict) -> tuple[dict, bool]:
        """:meth:`armnet.rig_pose.RigSolver.rig_arms` of one frame, and whether armnet's arms were reused (they
        already sit on the rig: only ``reachable`` is recomputed)."""
        out = {}
        for side in SIDES:
            sh, e, h = arms[side][0], arms[side][1], arms[side][2]
            want = shoulders[side]
            ua, fa = self.rig_m[side]
            if max(abs(sh[0] - want[0]), abs(sh[1] - want[1]), abs(sh[2] - want[2])) > SAME_ARM_TOL_M or \
                    abs(small_arm.norm(small_arm.sub(e, sh)) - ua) > SAME_ARM_TOL_M or \
                    abs(small_arm.norm(small_arm.sub(h, e)) - fa) > SAME_ARM_TOL_M:
                break
            reach = small_arm.norm(small_arm.sub(h, want))
            a = arms[side]
            out[side] = (a[0], a[1], a[2], a[1], a[4], a[5], a[6], reach <= ua + fa and reach >= abs(ua - fa))
        else:
            return out, True
        for side in SIDES:  # solve again on the rig (the left as a right arm, mirrored there and back)
            a = arms[side] if side == "right" else _mirror_arm(arms[side])
            sh = shoulders[side] if side == "right" else mirror_point(shoulders[side])
            ua, fa = self.rig_m[side]
            e, hand, upper, fore, reach = small_arm.solve_arm(a[2], a[6], sh, ua, fa, a[1])
            arm = (sh, e, hand, a[1], upper, fore, a[6], reach)
            out[side] = arm if side == "right" else _mirror_arm(arm)
        return out, False

    # ------------------------------------------------------------------------------------------------ solve
    def solve(self, sensors: dict, predictor, anchor: Poses | None, t: float | None, passive=None):
        """Sensor poses by station (pos 3-tuple metres, rot rows; transmitter frame) -> the
        :class:`armnet.rig_pose.BodySolve` of :func:`armnet.rig_pose.solve_body` for this one frame."""
        parts = {}
        for station, (pos, rot) in sensors.items():
            spec = self.parts.get(station)
            if spec is None:
                continue
            part, axes, off = spec
            r = mm(rot, axes)
            parts[part] = (add(pos, mv(r, off)), r)
        missing = [p for p in LIVE_PARTS_REQUIRED if p not in parts]
        if missing:
            raise ValueError(f"no {', '.join(missing)} sensor in the frame (stations {sorted(sensors)})")
        tp, tr = parts["torso"]
        if anchor is None:
            anchor = stage_anchor(Poses(np.array([tp]), np.array([tr])))
        tf = {name: (mtv(tr, small_arm.sub(p, tp)), mtm(tr, r)) for name, (p, r) in parts.items()}
        arms = self._arms(tf, predictor, t, tr)

        if anchor is not self._anchor[0]:
            self._anchor = (anchor, tuple(anchor.pos[0].tolist()), rows(anchor.rot[0]))
        _, ap, ar = self._anchor
        torso = (mtv(ar, small_arm.sub(tp, ap)), mtm(ar, tr))
        head = None
        if "head" in parts:
            hp, hr = parts["head"]
            head = (mtv(ar, small_arm.sub(hp, ap)), mtm(ar, hr))
        return self._result((parts, tf, arms, torso, head, anchor, t), passive)

    def with_passive(self, body, passive):
        """``body`` (a solve of this FrameSolver) with only its rig stage solved again, on the in-between bones'
        pose ``passive``: the arms (and so a temporal network's state) are not run again."""
        return self._result(body.__dict__["_inputs"], passive)

    def _result(self, inputs: tuple, passive):
        parts, tf, arms, torso, head, anchor, t = inputs
        res = self._rig(torso, head, arms, passive)
        rest = _Deferred(lambda: self._arrays(parts, tf, arms, torso, head, *res))
        quats, root_loc = res[3], res[4]
        rp = _LazyRigPose.made(rest, bones=self.solver.driven_names, quats=np.array([quats], dtype=float),
                               root_location=np.array([root_loc], dtype=float), chain=self.solver.chain_names,
                               scale=self.ms)
        return _LazyBodySolve.made(rest, anchor=anchor, rig=rp, t=None if t is None else np.array([t], dtype=float),
                                   _inputs=inputs, _frame_solver=self)

    def _arrays(self, parts, tf, arms, torso, head, rig_arms, reused, frames, quats, root_loc, R, P, want,
                targets) -> dict:
        """The rest of the results as the batch's N = 1 arrays (every float in ONE numpy array, the fields views
        of it): the BodySolve's fields and the RigPose's (``rig.``-prefixed) by name."""
        flat: list = []
        sizes: list = []

        def put(values: tuple, shape: tuple) -> None:
            flat.extend(values)
            sizes.append((len(values), shape))

        names = list(parts)
        for d in (parts, tf):
            for n in names:
                put(d[n][0], (1, 3))
                put(d[n][1][0] + d[n][1][1] + d[n][1][2], (1, 3, 3))
        for pose in (torso, head) if head is not None else (torso,):
            put(pose[0], (1, 3))
            put(pose[1][0] + pose[1][1] + pose[1][2], (1, 3, 3))
        arm_sets = (arms,) if reused else (arms, rig_arms)
        for a_set in arm_sets:
            for side in SIDES:
                a = a_set[side]
                for p in a[:4]:
                    put(tuple(p), (1, 3))
                for m in a[4:7]:
                    put(m[0] + m[1] + m[2], (1, 3, 3))
        frame_names = list(frames)
        for n in frame_names:
            m = frames[n]
            put(m[0] + m[1] + m[2], (1, 3, 3))
        put(want, (1, 3))
        for p in targets:
            put(p, (1, 3))
        pose_flat: list = []
        for r, p in zip(R, P):
            pose_flat += (r[0][0], r[0][1], r[0][2], p[0], r[1][0], r[1][1], r[1][2], p[1],
                          r[2][0], r[2][1], r[2][2], p[2], 0.0, 0.0, 0.0, 1.0)
        put(tuple(pose_flat), (1, len(R), 4, 4))
        arr = np.array(flat, dtype=float)
        views = []
        o = 0
        for size, shape in sizes:
            views.append(arr[o:o + size].reshape(shape))
            o += size
        v = iter(views)
        out_parts = {n: Poses.of(next(v), next(v)) for n in names}
        out_tf = {n: Poses.of(next(v), next(v)) for n in names}
        stage = Poses.of(next(v), next(v))
        stage_head = Poses.of(next(v), next(v)) if head is not None else None
        reach = np.array([arms[s][7] for s in SIDES] + [rig_arms[s][7] for s in SIDES], dtype=bool).reshape(4, 1)
        out_arms = {}
        for i, side in enumerate(SIDES):
            out_arms[side] = ArmPoses(next(v), next(v), next(v), next(v), next(v), next(v), next(v), reach[i])
        if reused:  # armnet's arrays, the elbow as the prediction (armnet.arms.arm_already_on)
            out_rig = {side: ArmPoses(a.shoulder, a.elbow, a.hand, a.elbow, a.upper_arm_rot, a.forearm_rot,
                                      a.hand_rot, reach[2 + i]) for i, (side, a) in enumerate(out_arms.items())}
        else:
            out_rig = {side: ArmPoses(next(v), next(v), next(v), next(v), next(v), next(v), next(v), reach[2 + i])
                       for i, side in enumerate(SIDES)}
        out_frames = {n: next(v) for n in frame_names}
        origin = next(v)
        out_targets = {k: next(v) for k in ("right_elbow", "right_hand", "left_elbow", "left_hand")}
        pose = next(v)
        shoulders = {side: pose[:, self.upper[side][0], :3, 3] for side in SIDES}
        return {"parts": out_parts, "torso_frame": out_tf, "arms": out_arms, "torso": stage, "head": stage_head,
                "rig.pose": pose, "rig.targets": out_targets, "rig.arms": out_rig, "rig.frames": out_frames,
                "rig.origin": origin, "rig.shoulders": shoulders}

    def _rig(self, torso, head, arms: dict, passive):
        """:meth:`armnet.rig_pose.RigSolver.solve` of one frame."""
        K, ms = self.K, self.ms
        a_torso = mm(K, torso[1])
        targets = {"chest": a_torso, "head": mm(K, head[1]) if head is not None else a_torso}
        fixed = self._chain_constants(None if passive is None else np.asarray(passive, float))
        n = len(self.steps)
        R: list = [None] * n
        P: list = [None] * n
        self._place(R, P, fixed, targets, False)
        ck = self.chest_k
        origin0 = add(mv(R[ck], self.origin_in_chest), P[ck])
        shoulders = {}
        for side in SIDES:
            k, pk = self.upper[side]
            head_k = add(P[pk], mv(R[pk], self.rel_t[k])) if pk >= 0 else self.rel_t[k]
            d = mtv(a_torso, small_arm.sub(head_k, origin0))
            shoulders[side] = (d[0] / ms, d[1] / ms, d[2] / ms)
        rig_arms, reused = self._rig_arms(arms, shoulders)
        for side in SIDES:
            a = rig_arms[side]
            targets[f"{side}_upper_arm"] = mm(a_torso, a[4])
            targets[f"{side}_forearm"] = mm(a_torso, a[5])
            targets[f"{side}_hand"] = mm(a_torso, a[6])
        self._place(R, P, fixed, targets, True)
        kp = mv(K, torso[0])
        o = self.origin_rest
        want = (o[0] + kp[0] * ms, o[1] + kp[1] * ms, o[2] + kp[2] * ms)
        delta = small_arm.sub(want, origin0)
        for k in self.moves:
            P[k] = add(P[k], delta)
        quats = [_quaternion_from_rows(mm(f, mtm(R[pk], R[k])) if pk >= 0 else mm(f, R[k]))
                 for k, pk, f in self.driven]
        bk, basis = self.root_basis
        root_loc = mtv(basis if bk is None else mm(R[bk], basis), delta)
        targets_pos = []
        for side in SIDES:
            a = rig_arms[side]
            for p in (a[1], a[2]):
                v = mv(a_torso, p)
                targets_pos.append((want[0] + ms * v[0], want[1] + ms * v[1], want[2] + ms * v[2]))
        return rig_arms, reused, targets, quats, root_loc, R, P, want, targets_pos


class _Deferred:
    """Fields built once, on first use, by ``build`` (a dict by name); safe to race (the same values either way)."""

    def __init__(self, build):
        self.build, self.fields = build, None

    def get(self, name: str):
        if self.fields is None:
            self.fields = self.build()
        return self.fields[name]


def _lazy(base, prefix: str):
    """A subclass of the dataclass ``base`` whose instances hold some fields and take the others from a
    :class:`_Deferred` when first read (a cached property per field, shadowed by the fields given)."""

    class Lazy(base):
        @classmethod
        def made(cls, rest: _Deferred, **fields):
            out = cls.__new__(cls)
            out.__dict__.update(fields, _rest=rest)
            return out

    def deferred(key: str):
        return lambda self: self.__dict__["_rest"].get(key)

    for name in base.__dataclass_fields__:
        prop = functools.cached_property(deferred(prefix + name))
        prop.__set_name__(Lazy, name)
        setattr(Lazy, name, prop)
    Lazy.__name__ = Lazy.__qualname__ = f"Lazy{base.__name__}"
    return Lazy


def _no_translation(m: np.ndarray) -> np.ndarray:
    out = np.array(m, dtype=float, copy=True)
    out[:3, 3] = 0.0
    return out


def _mirror_arm(a: tuple) -> tuple:
    """:func:`armnet.arms.mirror_arm` of one plain arm (shoulder, elbow, hand, elbow_pred, upper, fore, hand_rot,
    reachable)."""
    return (mirror_point(a[0]), mirror_point(a[1]), mirror_point(a[2]), mirror_point(a[3]), mirror_rotation(a[4]),
            mirror_rotation(a[5]), mirror_rotation(a[6]), a[7])


def record_poses(frame: dict, units: str) -> dict:
    """One frame's records (station -> :class:`armnet.fastrak.codec.Record`) as sensor poses in plain floats,
    station -> (pos 3-tuple metres, rot rows): :func:`armnet.fastrak.sensor_poses.records_to_poses` of one
    record per station (the quaternion, else direction cosines, else Euler angles, else identity)."""
    from armnet.fastrak.sensor_poses import metres_per_unit, values_to_poses  # (not at import: armnet.fastrak)

    k = metres_per_unit(units)
    out = {}
    for station, r in frame.items():
        v = r.values
        p = v.get(2)
        pos = (p[0] * k, p[1] * k, p[2] * k) if p is not None else (0.0, 0.0, 0.0)
        q = v.get(11)
        if q is not None:
            out[station] = (pos, tuple(map(tuple, _matrix_from_quaternion_row(q))))
        elif 5 in v and 6 in v and 7 in v:
            out[station] = (pos, (tuple(map(float, v[5])), tuple(map(float, v[6])), tuple(map(float, v[7]))))
        else:
            poses = values_to_poses({c: np.array([v[c]], float) for c in (2, 4) if c in v}, units)
            out[station] = (pos, rows(poses.rot[0]))
    return out


def predict_elbows_one(predictor, hands: list, measurements, t: float | None, contexts: list | None = None) -> list:
    """Predicted elbows (3-tuples) of one frame's right-arm hands [(stream, pos, rot rows)]: a predictor's own
    ``elbows_one`` (one network call for all of them) where it has one, else its ``predict_elbow`` per stream;
    ``contexts`` per hand the context inputs (name -> 3 floats) of a model that has them."""
    one = getattr(predictor, "elbows_one", None)
    if one is not None:
        return one(hands, measurements, t, contexts) if contexts is not None else one(hands, measurements, t)
    tt = None if t is None else np.array([t], dtype=float)
    ctx = [{} if c is None else {"context": {k: np.array([v], float) for k, v in c.items()}}
           for c in (contexts or [None] * len(hands))]
    return [tuple(np.asarray(predictor.predict_elbow(np.array([p]), np.array([r]), measurements, stream=s, t=tt,
                                                     **c), float).reshape(3).tolist())
            for (s, p, r), c in zip(hands, ctx)]



_LazyBodySolve, _LazyRigPose = _lazy(BodySolve, ""), _lazy(RigPose, "rig.")
