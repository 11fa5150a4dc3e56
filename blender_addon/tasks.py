"""The thesis's task scenes (4.2) in Blender: sphere grid (rand), five cylinders and a sphere (rot), raised
(highrot). Geometry comes from :func:`armnet.motion.task_scene` (torso rest frame data); this module only places
Blender objects and, during a live session, hides spheres the palm touches and moves a grasped cylinder."""

from __future__ import annotations

import bmesh
import bpy
import numpy as np
from mathutils import Matrix

COLLECTION = "ArmNet Task"
KIND = "armnet_kind"


def _mesh_sphere(name: str, radius: float):
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=8, radius=radius)
    bm.to_mesh(me)
    bm.free()
    return me


def _mesh_cylinder(name: str, radius: float, height: float):
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cone(bm, cap_ends=True, segments=16, radius1=radius, radius2=radius, depth=height)
    bm.to_mesh(me)
    bm.free()
    return me


class Placement:
    """Task-scene points (world of armnet.motion: Y up, subject facing +Z) -> Blender world, through the rig's
    rest torso frame: ``world = M_obj @ (origin_rest + K @ ((p - torso_rest_origin) * motion_scale))``."""

    def __init__(self, solver, arm_obj, torso_rest_origin):
        self.K = solver.K
        self.origin = solver.origin_rest
        self.ms = solver.motion_scale
        self.mw = np.array(arm_obj.matrix_world)
        self.o = np.asarray(torso_rest_origin, float)
        self.world_scale = float(np.cbrt(abs(np.linalg.det(self.mw[:3, :3]))))

    def point(self, p) -> np.ndarray:
        a = self.origin + self.K @ ((np.asarray(p, float) - self.o) * self.ms)
        return self.mw[:3, :3] @ a + self.mw[:3, 3]

    def length(self, d: float) -> float:
        return float(d * self.ms * self.world_scale)

    def rotation(self) -> np.ndarray:
        """World rotation of the rig's rest torso frame (X left, Y up, Z forward)."""
        r = self.mw[:3, :3] / self.world_scale
        return r @ self.K


def clear_scene() -> None:
    coll = bpy.data.collections.get(COLLECTION)
    if coll is None:
        return
    for ob in list(coll.objects):
        me = ob.data
        bpy.data.objects.remove(ob, do_unlink=True)
        if me is not None and me.users == 0:
            bpy.data.meshes.remove(me)
    bpy.data.collections.remove(coll)


def build_scene(context, task: str, measurements, solver, arm_obj) -> dict:
    """Create the objects of ``task`` in the collection 'ArmNet Task' (replacing an old one)."""
    from armnet.motion import task_scene

    clear_scene()
    data = task_scene(task, measurements)
    place = Placement(solver, arm_obj, data["torso_rest_origin"])
    coll = bpy.data.collections.new(COLLECTION)
    context.scene.collection.children.link(coll)
    made = []
    if "spheres" in data:
        r = place.length(data["spheres"]["radius"])
        for i, c in enumerate(data["spheres"]["centers"]):
            ob = bpy.data.objects.new(f"ArmNet Sphere {i:03d}", _mesh_sphere(f"ArmNet Sphere {i:03d}", r))
            ob.location = place.point(c).tolist()
            ob[KIND] = "sphere"
            ob["armnet_index"] = i
            ob["armnet_radius"] = r
            coll.objects.link(ob)
            made.append(ob)
    if "cylinders" in data:
        cyl = data["cylinders"]
        r, h = place.length(cyl["radius"]), place.length(cyl["height"])
        rot = place.rotation()
        for i, c in enumerate(cyl["centers"]):
            ob = bpy.data.objects.new(f"ArmNet Cylinder {i}", _mesh_cylinder(f"ArmNet Cylinder {i}", r, h))
            m = np.eye(4)
            m[:3, :3] = rot @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)  # cylinder axis (local Z) up
            m[:3, 3] = place.point(c)
            ob.matrix_world = Matrix(m.tolist())
            ob[KIND] = "cylinder"
            ob["armnet_index"] = i
            ob["armnet_radius"] = r
            ob["armnet_height"] = h
            coll.objects.link(ob)
            made.append(ob)
        ts = data["target_sphere"]
        rr = place.length(ts["radius"])
        ob = bpy.data.objects.new("ArmNet Target", _mesh_sphere("ArmNet Target", rr))
        ob.location = place.point(ts["center"]).tolist()
        ob[KIND] = "target"
        ob["armnet_radius"] = rr
        coll.objects.link(ob)
        made.append(ob)
    context.view_layer.update()  # matrix_world of the new objects
    return {"task": task, "objects": len(made), "scene": data}


def _visible(ob) -> bool:
    return not ob.hide_viewport


class TaskRuntime:
    """Contacts during a live session: palms hide spheres; a grasped cylinder follows the hand; a cylinder top
    touching the target sphere is logged. Events go to the recording (``session.STATE.recording.events``)."""

    def __init__(self, scene, session_state):
        from armnet.motion import CYLINDER_TOP, GRIP_CENTER, HAND_CONTACT_M, PALM_OFFSET, TOUCH_TOLERANCE_M

        self.scene = scene
        self.state = session_state
        self.palm = PALM_OFFSET
        self.grip = GRIP_CENTER
        self.top = CYLINDER_TOP
        self.contact = HAND_CONTACT_M
        # Live frames come at 30 Hz: twice the generator's tolerance so a brief touch is not missed between frames.
        self.touch_tol = 2.0 * TOUCH_TOLERANCE_M
        coll = bpy.data.collections.get(COLLECTION)
        objs = list(coll.objects) if coll else []
        self.spheres = [o for o in objs if o.get(KIND) == "sphere"]
        self.cylinders = [o for o in objs if o.get(KIND) == "cylinder"]
        self.target = next((o for o in objs if o.get(KIND) == "target"), None)
        self.centres = np.array([o.matrix_world.translation[:] for o in self.spheres]).reshape(-1, 3)
        self.radii = np.array([o["armnet_radius"] for o in self.spheres], float)
        self.alive = np.array([_visible(o) for o in self.spheres], bool)
        self.held = None            # (cylinder, hand side, rel matrix)
        self.events: list[dict] = []

    def _event(self, kind: str, obj, side: str) -> None:
        import time

        e = {"t": time.time(), "kind": kind, "object": obj.name, "hand": side}
        self.events.append(e)
        rec = self.state.recording
        if rec is not None:
            rec.events.append(e)

    def hand_points(self, live, rp, offset) -> dict[str, np.ndarray]:
        """World points fixed in each hand's anatomical frame (``offset`` in the user's metres, as
        armnet.motion.palm_points) for the newest frame of a RigPose (:meth:`armnet.rig_pose.RigPose.points`)."""
        mw = np.array(live.armature.matrix_world)
        return {side: mw[:3, :3] @ rp.points(f"{side}_hand", offset)[0] + mw[:3, 3] for side in ("right", "left")}

    def update(self, live, rp) -> None:
        if self.alive.any():
            palms = self.hand_points(live, rp, self.palm)
            reach = self.radii + self.contact * live.solver.motion_scale
            for side, p in palms.items():
                d = np.linalg.norm(self.centres - p, axis=1)
                hit = self.alive & (d <= reach)
                for i in np.flatnonzero(hit):
                    ob = self.spheres[i]
                    ob.hide_viewport = True
                    ob.hide_render = True
                    self.alive[i] = False
                    self._event("vanish", ob, side)
        if self.cylinders:
            self._cylinders(live, rp)

    def _cylinders(self, live, rp) -> None:
        grasp = bool(self.scene.armnet.grasp) or self._button()
        grips = self.hand_points(live, rp, self.grip)
        if self.held is None and grasp:
            best = None
            for ob in self.cylinders:
                c = np.array(ob.matrix_world.translation[:])
                for side, g in grips.items():
                    d = np.linalg.norm(c - g)
                    if d <= ob["armnet_height"] / 2 + ob["armnet_radius"] and (best is None or d < best[0]):
                        best = (d, ob, side)
            if best is not None:
                ob, side = best[1], best[2]
                hm = self._hand_matrix(live, rp, side)
                self.held = (ob, side, hm.inverted() @ ob.matrix_world)
                self._event("grasp", ob, side)
                if self.target is not None:  # a new turn: the target sphere is back
                    self.target.hide_viewport = self.target.hide_render = False
        elif self.held is not None and not grasp:
            self._event("release", self.held[0], self.held[1])
            self.held = None
        if self.held is not None:
            ob, side, rel = self.held
            ob.matrix_world = self._hand_matrix(live, rp, side) @ rel
            if self.target is not None and _visible(self.target):
                tops = self.hand_points(live, rp, self.top)
                d = np.linalg.norm(np.array(self.target.matrix_world.translation[:]) - tops[side])
                if d <= self.target["armnet_radius"] + self.touch_tol * live.solver.motion_scale:
                    self._event("touch", ob, side)
                    self.target.hide_viewport = self.target.hide_render = True  # touched: it vanishes

    def _hand_matrix(self, live, rp, side):
        """The hand bone's posed frame at the hand target, world space."""
        m = rp.matrix(live.solver.mapping[f"{side}_hand"])[0].copy()
        m[:3, 3] = rp.targets[f"{side}_hand"][0]
        return live.armature.matrix_world @ Matrix(m.tolist())

    def _button(self) -> bool:
        """Stylus switch (item 16) on station 1, when the device reports it."""
        dev = self.state.device
        frame = dev.reader.latest_frame() if dev is not None else None
        rec = frame.get(1) if frame else None
        v = rec.values.get(16) if rec is not None else None
        return bool(v and v[0] >= 0.5)
