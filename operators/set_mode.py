"""Operator: choose the optical model and renderer for the active Voxel Optics volume."""
import bpy
from bpy.props import EnumProperty

from ..addon.properties import ENGINE_ITEMS, MODE_ITEMS, QUALITY_ITEMS
from ..nodes import modes
from ._volume_object import cutting_planes, transfer_function


class VOXEL_OPTICS_OT_set_mode(bpy.types.Operator):
    """Set the optical model (and renderer) of the active volume and the render settings it needs"""

    bl_idname = "voxel_optics.set_mode"
    bl_label = "Set Mode"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(name="Mode", items=MODE_ITEMS, default="EMISSION_ABSORPTION")
    engine: EnumProperty(name="Engine", items=ENGINE_ITEMS, default="CYCLES")
    quality: EnumProperty(name="Quality", items=QUALITY_ITEMS, default="STANDARD")
    phase: EnumProperty(name="Phase Function", items=[(p, p.replace("_", " ").title(), "") for p in modes.PHASE_FUNCTIONS])
    anisotropy: bpy.props.FloatProperty(name="Anisotropy", default=0.0, min=-1.0, max=1.0)

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "VOLUME" and obj.data.voxel_optics.is_voxel_optics

    def execute(self, context):
        obj = context.active_object
        try:
            modes.build_material(obj, transfer_function(obj), self.mode, cutting_planes(context.scene),
                                 engine=self.engine, phase=self.phase, anisotropy=self.anisotropy)
            report = modes.apply_render_settings(context.scene, obj, self.mode, self.engine, self.quality)
        except modes.ModeError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        settings = obj.data.voxel_optics
        settings.mode, settings.engine, settings.quality = self.mode, self.engine, self.quality
        self.report({"INFO"}, ", ".join(f"{k}={v}" for k, v in report.items()))
        return {"FINISHED"}


_register, _unregister = bpy.utils.register_classes_factory((VOXEL_OPTICS_OT_set_mode,))


def register():
    _register()


def unregister():
    _unregister()
