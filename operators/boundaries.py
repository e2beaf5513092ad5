"""2D transfer functions (core.transfer2d, adapter.transfer2d): show boundaries by value × gradient magnitude
(Levoy's iso contours), count the joint histogram, go back to the 1D function."""

import bpy

from ..adapter import transfer2d as two_d
from ..adapter.classification import rebuild_material
from ..adapter.volume_object import active_volume, transfer_function, values_volume
from ..nodes import modes
from ..nodes.osl_material import OSLBuildError
from ._base import OnVolume, refusing

BUILD_ERRORS = (ValueError, OSError, modes.ModeError, OSLBuildError)


class VOXEL_OPTICS_OT_apply_boundaries(OnVolume, bpy.types.Operator):
    """Show the surfaces at the Classify panel's iso values: opacity over value × gradient magnitude (Levoy's iso
    contours, a 2D transfer function), colours from the 1D function (the Voxel Optics engine and OSL render it)"""

    bl_idname = "voxel_optics.apply_boundaries"
    bl_label = "Show Boundaries (2D)"
    bl_options = {"REGISTER", "UNDO"}

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        classify = obj.data.voxel_optics_classify
        volume = values_volume(obj)
        iso = list(classify.boundary_values)[: classify.boundary_count]
        tf2d = two_d.store_boundaries(
            obj,
            transfer_function(obj),
            volume.data,
            volume.spacing,
            iso,
            classify.boundary_opacity,
            classify.boundary_thickness,
        )
        report = rebuild_material(context, obj) if obj.data.voxel_optics.engine in two_d.RENDERERS else None
        self.report({"INFO"}, f"{obj.name}: {tf2d.metadata['rule']}" + ("" if report else " (Apply Mode to render)"))
        return {"FINISHED"}


class VOXEL_OPTICS_OT_histogram_2d(OnVolume, bpy.types.Operator):
    """Count the volume's voxels over value × gradient magnitude (the 2D histogram boundaries show as arcs in)"""

    bl_idname = "voxel_optics.histogram_2d"
    bl_label = "2D Histogram"
    bl_options = {"REGISTER", "UNDO"}

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        volume = values_volume(obj)
        two_d.store_histogram2d(obj, volume.data, volume.spacing)
        classify = obj.data.voxel_optics_classify
        if not any(classify.boundary_values):
            classify.boundary_values[0] = two_d.default_iso(volume.data)
        return {"FINISHED"}


class VOXEL_OPTICS_OT_clear_2d(OnVolume, bpy.types.Operator):
    """Classify by value alone again (the 1D transfer function)"""

    bl_idname = "voxel_optics.clear_2d"
    bl_label = "Clear 2D"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = active_volume(context)
        return obj is not None and two_d.is_2d(obj)

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        two_d.clear(obj)
        rebuild_material(context, obj)
        return {"FINISHED"}


_register, _unregister = bpy.utils.register_classes_factory(
    (VOXEL_OPTICS_OT_apply_boundaries, VOXEL_OPTICS_OT_histogram_2d, VOXEL_OPTICS_OT_clear_2d)
)


def register():
    _register()


def unregister():
    _unregister()
