"""Colour an intensity volume by the label map that segments it (core.labelled, adapter.labelled)."""

import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty

from ..adapter import labelled
from ..adapter.classification import rebuild_material
from ..adapter.volume_object import active_volume
from ..addon.properties import UNLABELLED_ITEMS
from ..nodes import modes
from ._base import OnVolume, finished, refusing

BUILD_ERRORS = (ValueError, OSError, modes.ModeError)


class VOXEL_OPTICS_OT_colour_by_labels(OnVolume, bpy.types.Operator):
    """Colour the volume by a label map on its voxels: each label's colour where it lies, hidden labels cut away;
    the volume's own transfer function keeps the opacity (and the shading)"""

    bl_idname = "voxel_optics.colour_by_labels"
    bl_label = "Colour by Labels"

    label_map: StringProperty(name="Label Map", description="The label map object (empty: the panel's)")
    strength: FloatProperty(name="Strength", min=0.0, max=1.0, default=1.0)
    unlabelled: EnumProperty(name="Unlabelled", items=UNLABELLED_ITEMS, default="SHOW")

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        classify = obj.data.voxel_optics_classify
        name = self.label_map or (classify.label_source.name if classify.label_source else "")
        if not self.properties.is_property_set("strength"):
            self.strength = classify.label_strength
        if not self.properties.is_property_set("unlabelled"):
            self.unlabelled = classify.label_unlabelled
        label_obj = bpy.data.objects.get(name) if name else None
        if name and label_obj is None:
            raise labelled.LabelColourError(f"expected a label map object, found no object named {name!r}")
        settings = obj.data.voxel_optics
        before = settings.label_colouring_json
        labelled.store(obj, label_obj, self.strength, self.unlabelled)  # checked: refused, nothing changed
        try:
            labelled.check(obj, settings.mode, settings.engine, settings.classification)
            rebuild_material(context, obj)
        except BaseException:
            settings.label_colouring_json = before
            raise
        note = f"; {label_obj.name} hidden" if labelled.adopt(obj, label_obj) else ""
        return finished(self, f"{obj.name}: {labelled.describe(obj)}{note}")


class VOXEL_OPTICS_OT_clear_label_colours(OnVolume, bpy.types.Operator):
    """Draw the volume in its own transfer function's colours again"""

    bl_idname = "voxel_optics.clear_label_colours"
    bl_label = "Clear Label Colours"

    @classmethod
    def poll(cls, context):
        obj = active_volume(context)
        return obj is not None and bool(obj.data.voxel_optics.label_colouring_json)

    @refusing(*BUILD_ERRORS)
    def execute(self, context):
        obj = active_volume(context)
        settings = obj.data.voxel_optics
        before = settings.label_colouring_json
        labelled.clear(obj)
        try:
            rebuild_material(context, obj)
        except BaseException:
            settings.label_colouring_json = before
            raise
        return finished(self, f"{obj.name}: its own colours")


_register, _unregister = bpy.utils.register_classes_factory(
    (VOXEL_OPTICS_OT_colour_by_labels, VOXEL_OPTICS_OT_clear_label_colours)
)


def register():
    _register()


def unregister():
    _unregister()
