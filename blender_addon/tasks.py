"""The thesis's task scenes (4.2) in Blender: sphere grid (rand), five cylinders and a sphere (rot), raised
(highrot). Geometry comes from :func:`armnet.motion.task_scene` (torso rest frame data); this module only places
Blender objects and, during a live session, applies the contacts :mod:`armnet.task_contacts` finds (hides spheres
the palm touches, moves a grasped cylinder)."""

from __future__ import annotations

import bmesh
import bpy
import numpy as np
from mathutils import Matrix

from armnet.task_contacts import ScenePlacement, TaskContacts, hands_in_scene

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
    place = ScenePlacement(solver, np.array(arm_obj.matrix_world), data["torso_rest_origin"])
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
        for i, c in enumerate(cyl["centers"]):
            ob = bpy.data.objects.new(f"ArmNet Cylinder {i}", _mesh_cylinder(f"ArmNet Cylinder {i}", r, h))
            ob.matrix_world = Matrix(place.cylinder_matrix(c).tolist())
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
    """Contacts during a live session (:class:`armnet.task_contacts.TaskContacts` decides; this applies): palms
    hide spheres; a grasped cylinder follows the hand; a cylinder top touching the target sphere hides it. Events
    go into the take being recorded (``events.jsonl``, :meth:`armnet.takes.TakeWriter.add_event`)."""

    def __init__(self, scene, session_state):
        self.scene = scene
        self.state = session_state
        coll = bpy.data.collections.get(COLLECTION)
        objs = list(coll.objects) if coll else []
        self.spheres = [o for o in objs if o.get(KIND) == "sphere"]
        self.cylinders = [o for o in objs if o.get(KIND) == "cylinder"]
        self.target = next((o for o in objs if o.get(KIND) == "target"), None)
        self.contacts = TaskContacts(
            spheres=np.array([o.matrix_world.translation[:] for o in self.spheres]).reshape(-1, 3),
            sphere_radii=np.array([o["armnet_radius"] for o in self.spheres], float),
            alive=np.array([_visible(o) for o in self.spheres], bool),
            cylinders=np.array([np.array(o.matrix_world) for o in self.cylinders]).reshape(-1, 4, 4),
            cylinder_radii=np.array([o["armnet_radius"] for o in self.cylinders], float),
            cylinder_heights=np.array([o["armnet_height"] for o in self.cylinders], float),
            target=None if self.target is None else np.array(self.target.matrix_world.translation[:]),
            target_radius=float(self.target["armnet_radius"]) if self.target is not None else 0.0,
            target_visible=self.target is None or _visible(self.target))
        self.events: list[dict] = []

    @property
    def held(self):
        """(cylinder index, hand, relative pose) while a cylinder is held, else None."""
        return self.contacts.held

    def _event(self, kind: str, obj, side: str, t: float) -> None:
        """``t``: the arrival time of the frame that decided it (the take's record clock)."""
        e = {"t": float(t), "kind": kind, "object": obj.name, "hand": side}
        self.events.append(e)
        rec = self.state.recording
        if rec is not None and rec.first_arrival_s is not None and t >= rec.first_arrival_s:
            rec.writer.add_event(e)  # a frame solved before the take's first record is not in the take

    def update(self, live, rp) -> None:
        """The newest frame of a RigPose: contacts decided by armnet, applied to the objects."""
        c = self.contacts
        if not c.alive.any() and not self.cylinders:
            return
        hands = hands_in_scene(rp, np.array(live.armature.matrix_world))
        grasp = bool(self.cylinders) and (bool(self.scene.armnet.grasp) or self._button())
        for e in c.step(hands, grasp):
            ob = self.spheres[e.index] if e.kind == "vanish" else self.cylinders[e.index]
            if e.kind == "vanish":
                ob.hide_viewport = ob.hide_render = True
            self._event(e.kind, ob, e.side, live.last["arrival_s"])
        if c.held is not None:
            self.cylinders[c.held[0]].matrix_world = Matrix(c.cylinders[c.held[0]].tolist())
        if self.target is not None and _visible(self.target) != c.target_visible:
            self.target.hide_viewport = self.target.hide_render = not c.target_visible

    def _button(self) -> bool:
        """Stylus switch (item 16) on station 1, when the device reports it."""
        dev = self.state.device
        frame = dev.reader.latest_frame() if dev is not None else None
        rec = frame.get(1) if frame else None
        v = rec.values.get(16) if rec is not None else None
        return bool(v and v[0] >= 0.5)
