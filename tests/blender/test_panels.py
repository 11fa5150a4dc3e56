"""Every panel's draw() against real RNA: each ``layout.prop(data, "name")`` must name a property that exists,
each operator must be registered. A typo in a panel fails here."""

from __future__ import annotations

import bpy
import pytest
from conftest import ext, mixamo_rig, tick_wait, wait_frames

PANELS = ("ARMNET_PT_device", "ARMNET_PT_calibration", "ARMNET_PT_rig", "ARMNET_PT_model", "ARMNET_PT_live",
          "ARMNET_PT_record", "ARMNET_PT_bake")


class CheckingLayout:
    """A stand-in for UILayout that records what a panel draws and checks it against RNA."""

    def __init__(self, log):
        self.log = log
        self.enabled = True
        self.alert = False
        self.active = True
        self.use_property_split = False
        self.use_property_decorate = False

    def _child(self, *a, **k):
        return CheckingLayout(self.log)

    row = column = box = split = column_flow = grid_flow = _child

    def label(self, text="", icon='NONE', **kw):
        assert isinstance(text, str)
        self.log.append(("label", text))

    def separator(self, **kw):
        pass

    def _check_prop(self, data, name):
        assert data is not None, f"prop {name!r} drawn on None"
        props = data.bl_rna.properties
        assert name in props, f"{type(data).__name__} has no property {name!r}"
        assert hasattr(data, name)

    def prop(self, data, name, **kw):
        self._check_prop(data, name)
        self.log.append(("prop", type(data).__name__, name))

    def prop_search(self, data, name, search_data, search_name, **kw):
        self._check_prop(data, name)
        self._check_prop(search_data, search_name)
        self.log.append(("prop_search", name, search_name))

    def operator(self, idname, text="", icon='NONE', **kw):
        mod, _, op = idname.partition(".")
        cls = getattr(bpy.types, f"{mod.upper()}_OT_{op}", None)
        assert cls is not None, f"operator {idname} is not registered"
        self.log.append(("operator", idname))
        return OperatorProps(cls, self.log)


class OperatorProps:
    """What ``layout.operator`` returns: setting a property the operator does not have is a typo."""

    def __init__(self, cls, log):
        object.__setattr__(self, "_names", set(getattr(cls, "__annotations__", {})))
        object.__setattr__(self, "_log", log)

    def __setattr__(self, name, value):
        assert name in self._names, f"operator has no property {name!r}"
        self._log.append(("operator property", name, value))


def draw_all(context) -> list:
    log = []
    for name in PANELS:
        cls = getattr(bpy.types, name)
        panel = type("PanelSelf", (), {"layout": CheckingLayout(log)})()  # draw() only uses self.layout
        cls.draw(panel, context)
    return log


def test_checking_layout_catches_a_typo(scene):
    layout = CheckingLayout([])
    with pytest.raises(AssertionError, match="no property 'shoulder_halfwidth'"):
        layout.prop(scene.armnet, "shoulder_halfwidth")
    with pytest.raises(AssertionError, match="not registered"):
        layout.operator("armnet.conect")


def test_panels_in_order_in_the_armnet_tab(addon):
    classes = [getattr(bpy.types, n) for n in PANELS]
    assert all(c.bl_category == "ArmNet" and c.bl_space_type == 'VIEW_3D' and c.bl_region_type == 'UI'
               for c in classes)
    assert [c.bl_order for c in classes] == sorted(c.bl_order for c in classes)
    assert [c.bl_label for c in classes] == ["Device", "Calibration", "Rig", "Model", "Live", "Record", "Bake"]


def test_every_panel_draws_in_every_state(scene, sess, tmp_path):
    ctx = bpy.context
    s = scene.armnet
    prefs = ctx.preferences.addons[ext.MODULE].preferences
    # nothing set up
    log = draw_all(ctx)
    assert ("operator", "armnet.connect") in log and ("operator", "armnet.record_start") in log
    # custom port, a broken model path, a rig with a camera
    prefs.serial_port = "CUSTOM"
    s.model_path = str(tmp_path / "missing.onnx")
    from armnet.body import THESIS_USERS

    rig = mixamo_rig(THESIS_USERS["B"])
    s.armature = rig
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    scene.collection.objects.link(cam)
    s.drive_camera = True
    s.head_camera = cam
    log = draw_all(ctx)
    assert ("prop", "ArmNetPreferences", "custom_port") in log
    assert any(e[0] == "prop_search" for e in log)
    assert any(e[0] == "label" and "no such file" in e[1] for e in log)
    # connected, live and recording
    prefs.serial_port = "EMULATOR"
    s.model_path = ""
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert wait_frames(sess, 2, live=False) >= 2
    assert bpy.ops.armnet.live_start() == {'FINISHED'}
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    assert wait_frames(sess, 5) == 5
    log = draw_all(ctx)
    assert ("operator", "armnet.disconnect") in log and ("operator", "armnet.live_stop") in log
    assert ("operator", "armnet.record_stop") in log
    assert any(e[0] == "label" and e[1].startswith("Rate ") for e in log)
    assert any(e[0] == "label" and "records" in e[1] for e in log)
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    tick_wait(sess)
    draw_all(ctx)
