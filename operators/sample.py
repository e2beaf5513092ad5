"""Operators: add a synthetic sample volume, and aim the scene camera at a volume."""

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty

from ..adapter.importing import add_sample
from ..adapter.staging import frame_camera
from ..adapter.volume_object import voxel_optics_volumes
from ._base import refusing

SAMPLE_ITEMS = [
    ("HEAD_PHANTOM", "Head Phantom", "3D Shepp–Logan head phantom"),
    ("MARSCHNER_LOBB", "Marschner–Lobb", "The Marschner–Lobb test signal"),
]


class VOXEL_OPTICS_OT_add_sample_volume(bpy.types.Operator):
    """Add a synthetic sample volume (generated, no download)"""

    bl_idname = "voxel_optics.add_sample_volume"
    bl_label = "Add Sample Volume"
    bl_options = {"REGISTER", "UNDO"}

    kind: EnumProperty(name="Sample", items=SAMPLE_ITEMS, default="HEAD_PHANTOM")
    resolution: IntProperty(name="Resolution", default=64, min=4, max=512)
    size_mm: FloatProperty(name="Size (mm)", default=200.0, min=1e-3)

    @refusing(ValueError, OSError, RuntimeError)
    def execute(self, context):
        obj = add_sample(context, self.kind, self.resolution, self.size_mm)
        if voxel_optics_volumes(context.scene) == [obj]:  # the first volume: F12 shows it, framed
            frame_camera(context.scene, obj)
        self.report({"INFO"}, f"Added {obj.name}")
        return {"FINISHED"}


class VOXEL_OPTICS_OT_frame_camera(bpy.types.Operator):
    """Aim the scene camera at the active volume (adds a camera if the scene has none)"""

    bl_idname = "voxel_optics.frame_camera"
    bl_label = "Camera to Volume"
    bl_options = {"REGISTER", "UNDO"}

    azimuth: FloatProperty(name="Azimuth", default=30.0, subtype="NONE")
    elevation: FloatProperty(name="Elevation", default=20.0, min=-90.0, max=90.0)
    orthographic: bpy.props.BoolProperty(name="Orthographic", default=False)

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == "VOLUME"

    def execute(self, context):
        frame_camera(context.scene, context.active_object, self.azimuth, self.elevation, orthographic=self.orthographic)
        return {"FINISHED"}


_register, _unregister = bpy.utils.register_classes_factory(
    (VOXEL_OPTICS_OT_add_sample_volume, VOXEL_OPTICS_OT_frame_camera)
)


def register():
    _register()


def unregister():
    _unregister()
