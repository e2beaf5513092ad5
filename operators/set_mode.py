"""Operator: choose the optical model and renderer for the active Voxel Optics volume (adapter/backends.py applies
them)."""

import json

import bpy
from bpy.app.handlers import persistent
from bpy.props import BoolProperty, EnumProperty, FloatProperty

from ..adapter.backends import apply_mode
from ..adapter.volume_object import active_volume, cutting_planes, voxel_optics_volumes
from ..addon.properties import CLASSIFICATION_ITEMS, ENGINE_ITEMS, MODE_ITEMS, PHASE_ITEMS, QUALITY_ITEMS
from ..nodes import modes, osl_material
from ._base import refusing, unset_from


class VOXEL_OPTICS_OT_set_mode(bpy.types.Operator):
    """Set the optical model (and renderer) of the active volume and the render settings it needs (what is not
    given: the volume's Mode panel settings)"""

    bl_idname = "voxel_optics.set_mode"
    bl_label = "Set Mode"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(name="Mode", items=MODE_ITEMS, default="EMISSION_ABSORPTION")
    engine: EnumProperty(name="Engine", items=ENGINE_ITEMS, default="CYCLES")
    quality: EnumProperty(name="Quality", items=QUALITY_ITEMS, default="STANDARD")
    classification: EnumProperty(name="Classification", items=CLASSIFICATION_ITEMS, default="POST")
    phase: EnumProperty(name="Phase Function", items=PHASE_ITEMS)
    anisotropy: FloatProperty(name="Anisotropy", default=0.0, min=-1.0, max=1.0)
    jitter: BoolProperty(name="Jitter", description="Random start per pixel against wood-grain (OSL)", default=True)
    eevee_shadows: BoolProperty(
        name="EEVEE Volumetric Shadows",
        default=False,
        description="Self-shadowing in EEVEE's lit mode (darkens dense volumes to a rim)",
    )

    @classmethod
    def poll(cls, context):
        return active_volume(context) is not None

    @refusing(modes.ModeError, osl_material.OSLBuildError, OSError)
    def execute(self, context):
        obj = active_volume(context)
        unset_from(self, obj.data.voxel_optics, ("mode", "engine", "quality", "classification", "jitter"))
        unset_from(self, obj.data.voxel_optics_classify, ("phase", "anisotropy"))
        report = apply_mode(
            context,
            obj,
            self.mode,
            self.engine,
            self.quality,
            self.classification,
            self.phase,
            self.anisotropy,
            self.jitter,
            self.eevee_shadows,
        )
        settings = obj.data.voxel_optics
        settings.mode, settings.engine, settings.quality = self.mode, self.engine, self.quality
        settings.classification, settings.jitter = self.classification, self.jitter
        if "device_note" in report and not osl_material.osl_supported(context.scene)[0]:
            self.report({"WARNING"}, report["device_note"])
        if "eevee_note" in report:
            self.report({"WARNING"}, report["eevee_note"])
        context.scene["voxel_optics_mode_report"] = json.dumps(report, default=str)  # every detail, for scripts
        print("Voxel Optics: set_mode", json.dumps(report, default=str))  # and the console
        self.report({"INFO"}, self.summary(report))
        return {"FINISHED"}

    def summary(self, report):
        """The line a person reads: mode, engine, quality and the transfer function (details: the console)."""

        def label(name):
            return bpy.types.UILayout.enum_item_name(self, name, getattr(self, name))

        return (
            f"{label('mode')} with {label('engine')}, {label('quality')} quality; transfer function "
            f"{report.get('transfer_function', '?')} (details in the system console)"
        )


@persistent
def follow_cutting_planes(scene, depsgraph=None):
    """Keep OSL plane inputs in step with their Empties (node-based modes follow them by themselves)."""
    updates = getattr(depsgraph, "updates", None)
    if updates is not None and not any(isinstance(u.id, bpy.types.Object) and u.is_updated_transform for u in updates):
        return
    planes = cutting_planes(scene)
    for obj in voxel_optics_volumes(scene):
        if bpy.data.materials.get(osl_material.material_name(obj.name)) is not None:
            osl_material.update_osl_planes(obj.name, planes)


_register, _unregister = bpy.utils.register_classes_factory((VOXEL_OPTICS_OT_set_mode,))


def register():
    _register()
    bpy.app.handlers.depsgraph_update_post.append(follow_cutting_planes)
    bpy.app.handlers.frame_change_post.append(follow_cutting_planes)


def unregister():
    bpy.app.handlers.frame_change_post.remove(follow_cutting_planes)
    bpy.app.handlers.depsgraph_update_post.remove(follow_cutting_planes)
    _unregister()
